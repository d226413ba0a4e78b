// OpenCV StereoSGBM, the classic baseline dvanet_eval runs next to the model (--method sgbm).
#pragma once
#include <cstdint>
#include <vector>

#include "dvanet/dvanet.hpp"

namespace dvanet::eval {

// Fills invalid pixels (< 0) of each row of the w x h map `d` with the smaller of the nearest valid
// values on the left and the right (one side at the borders), as the KITTI devkit interpolates; a
// row without any valid pixel takes the image's smallest valid disparity. Returns the number of
// filled pixels.
uint64_t fill_holes(std::vector<float>* d, int w, int h);

// The left view's disparity (pixels, rows top to bottom) by StereoSGBM: numDisparities `ndisp`
// rounded up to a multiple of 16 (at least 16) and narrowed to fit the width, blockSize `block`
// (odd), P1 = 8*3*block^2, P2 = 32*3*block^2, disp12MaxDiff 1, preFilterCap 63, uniquenessRatio 10,
// speckleWindowSize 100, speckleRange 2, MODE_SGBM_3WAY; unmatched pixels filled by fill_holes().
// Adds the filled pixels to *filled and raises *used_ndisp to the numDisparities used. Throws
// InputError for images too narrow for a 16-disparity search.
std::vector<float> run_sgbm(const ImageRGB8& l, const ImageRGB8& r, int ndisp, int block, uint64_t* filled,
                            int* used_ndisp);

}  // namespace dvanet::eval
