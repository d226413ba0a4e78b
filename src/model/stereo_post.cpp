// Scale resampling, flips and the validity criteria (stereo_post.hpp).
#include "model/stereo_post.hpp"

#include <cmath>
#include <limits>
#include <opencv2/imgproc.hpp>

namespace dvanet::post {

int scaled_size(int n, double scale) { return std::max(32, int(std::lround(double(n) * scale))); }

ImageRGB8 resize_area(const ImageRGB8& im, int w, int h) {
  const cv::Mat src(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.data.data()));
  ImageRGB8 out{w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
  cv::Mat dst(h, w, CV_8UC3, out.data.data());
  cv::resize(src, dst, cv::Size(w, h), 0, 0, cv::INTER_AREA);
  return out;
}

std::vector<float> resize_linear(const std::vector<float>& v, int w, int h, int W, int H, float factor) {
  const cv::Mat src(h, w, CV_32F, const_cast<float*>(v.data()));
  std::vector<float> out(size_t(W) * H);
  cv::Mat dst(H, W, CV_32F, out.data());
  cv::resize(src, dst, cv::Size(W, H), 0, 0, cv::INTER_LINEAR);
  if (factor != 1.0f)
    for (float& x : out) x *= factor;
  return out;
}

ImageRGB8 flip_x(const ImageRGB8& im) {
  ImageRGB8 out{im.width, im.height, std::vector<uint8_t>(im.data.size())};
  for (int y = 0; y < im.height; ++y)
    for (int x = 0; x < im.width; ++x)
      for (int c = 0; c < 3; ++c)
        out.data[(size_t(y) * im.width + x) * 3 + c] = im.data[(size_t(y) * im.width + (im.width - 1 - x)) * 3 + c];
  return out;
}

std::vector<float> flip_x(const std::vector<float>& v, int w, int h) {
  std::vector<float> out(v.size());
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) out[size_t(y) * w + x] = v[size_t(y) * w + (w - 1 - x)];
  return out;
}

void lr_check(const std::vector<float>& dl, const std::vector<float>& dr, int W, int H, float threshold,
              std::vector<uint8_t>& valid) {
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const size_t i = size_t(y) * W + x;
      const float d = dl[i];
      const long xr = std::lround(double(x) - double(d));
      if (!std::isfinite(d) || xr < 0 || xr >= W || !(std::fabs(d - dr[size_t(y) * W + size_t(xr)]) <= threshold))
        valid[i] = 0;
    }
}

void confidence_check(const std::vector<float>& conf, float min_conf, std::vector<uint8_t>& valid) {
  for (size_t i = 0; i < conf.size(); ++i)
    if (!(conf[i] >= min_conf)) valid[i] = 0;
}

void mark_invalid(std::vector<float>& disp, const std::vector<uint8_t>& valid) {
  for (size_t i = 0; i < disp.size(); ++i)
    if (!valid[i]) disp[i] = std::numeric_limits<float>::infinity();
}

}  // namespace dvanet::post
