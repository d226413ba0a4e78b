// OpenCV StereoSGBM, dvanet_eval's classic baseline (see sgbm.hpp).
#include "eval/sgbm.hpp"

#include <algorithm>
#include <cmath>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "dvanet/errors.hpp"

namespace dvanet::eval {

uint64_t fill_holes(std::vector<float>* d, int w, int h) {
  uint64_t filled = 0;
  float global_min = INFINITY;
  for (float v : *d)
    if (v >= 0) global_min = std::min(global_min, v);
  if (!std::isfinite(global_min)) global_min = 0;
  std::vector<float> right(static_cast<size_t>(w));
  for (int y = 0; y < h; ++y) {
    float* r = d->data() + size_t(y) * w;
    float next = -1;
    for (int x = w - 1; x >= 0; --x) {
      if (r[x] >= 0) next = r[x];
      right[size_t(x)] = next;
    }
    float prev = -1;
    for (int x = 0; x < w; ++x) {
      if (r[x] >= 0) {
        prev = r[x];
        continue;
      }
      const float a = prev, b = right[size_t(x)];
      r[x] = (a >= 0 && b >= 0) ? std::min(a, b) : (a >= 0 ? a : (b >= 0 ? b : global_min));
      ++filled;
    }
  }
  return filled;
}

std::vector<float> run_sgbm(const ImageRGB8& l, const ImageRGB8& r, int ndisp, int block,
                            uint64_t* filled, int* used_ndisp) {
  ndisp = std::max(16, (ndisp + 15) / 16 * 16);
  // OpenCV 4.6's SGBM fails (an assertion in a destructor, which aborts) when numDisparities is not
  // below the width: narrow images get the largest multiple of 16 that fits.
  const int fit = (l.width - block) / 16 * 16;
  if (fit < 16)
    throw InputError("StereoSGBM needs images wider than " + std::to_string(16 + block) + " pixels, this one is " +
                             std::to_string(l.width));
  ndisp = std::min(ndisp, fit);
  *used_ndisp = std::max(*used_ndisp, ndisp);
  const int cn = 3;
  auto sgbm = cv::StereoSGBM::create(0, ndisp, block, 8 * cn * block * block, 32 * cn * block * block, 1, 63, 10, 100,
                                     2, cv::StereoSGBM::MODE_SGBM_3WAY);
  cv::Mat ml(l.height, l.width, CV_8UC3, const_cast<uint8_t*>(l.data.data()));
  cv::Mat mr(r.height, r.width, CV_8UC3, const_cast<uint8_t*>(r.data.data()));
  cv::Mat disp16;
  sgbm->compute(ml, mr, disp16);
  std::vector<float> d(size_t(l.width) * l.height);
  for (int y = 0; y < l.height; ++y)
    for (int x = 0; x < l.width; ++x) {
      const int16_t v = disp16.at<int16_t>(y, x);
      d[size_t(y) * l.width + x] = v < 0 ? -1.0f : float(v) / 16.0f;
    }
  *filled += fill_holes(&d, l.width, l.height);
  return d;
}

}  // namespace dvanet::eval
