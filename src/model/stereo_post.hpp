// Host-side steps around the network for ModelOptions::scale and RunOptions::{min_confidence,
// lr_check} (docs/stereo_options.md): resampling, flipping, the left-right check.
#pragma once
#include <cstdint>
#include <vector>

#include "dvanet/dvanet.hpp"

namespace dvanet::post {

// The size the network runs at for an input side n: max(32, round(n * scale)).
int scaled_size(int n, double scale);
// Area down-sampling of an RGB image to w x h (cv::INTER_AREA).
ImageRGB8 resize_area(const ImageRGB8& im, int w, int h);
// Bilinear resampling of a float map w x h to W x H (cv::INTER_LINEAR, pixel centres aligned), each
// value multiplied by `factor`.
std::vector<float> resize_linear(const std::vector<float>& v, int w, int h, int W, int H, float factor);
// Mirrors an image left to right.
ImageRGB8 flip_x(const ImageRGB8& im);
std::vector<float> flip_x(const std::vector<float>& v, int w, int h);
// Left-right check: clears valid[y*W + x] where xr = round(x - dl) is outside [0, W) or
// |dl - dr[y*W + xr]| > threshold (dl = disp_left at that pixel).
void lr_check(const std::vector<float>& disp_left, const std::vector<float>& disp_right, int W, int H, float threshold,
              std::vector<uint8_t>& valid);
// Clears valid where conf < min_conf.
void confidence_check(const std::vector<float>& conf, float min_conf, std::vector<uint8_t>& valid);
// Sets disp to +infinity where valid is 0.
void mark_invalid(std::vector<float>& disp, const std::vector<uint8_t>& valid);

}  // namespace dvanet::post
