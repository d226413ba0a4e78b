// dvanet_cl: --confidence, --min-confidence, --lr-check and --scale (README "Confidence, left-right
// check and scale"): their parsing, the library options they become, and the confidence files.
// Invalid pixels reach every disparity-derived output through the +inf the library writes into
// Outputs::disparity (io/outputs.hpp: PNG16 0, colour black, depth +inf, no PLY point).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include <opencv2/imgcodecs.hpp>

#include "cli_util.hpp"
#include "dvanet_cl/dvanet_cl.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"

namespace dvanet::cl_app {

using cli::parse_double;
using cli::UsageError;

bool parse_stereo_option(Args& a, const std::string& opt, const std::function<std::string()>& value,
                         const std::function<void(bool&)>& flag) {
  if (opt == "--confidence") {
    flag(a.confidence);
  } else if (opt == "--min-confidence") {
    const std::string v = value();
    a.min_confidence = parse_double(opt, v);
    if (!(a.min_confidence >= 0.0 && a.min_confidence <= 1.0))
      throw UsageError("--min-confidence " + v + ": must be in [0, 1]");
  } else if (opt == "--lr-check") {
    const std::string v = value();
    a.lr_check = parse_double(opt, v);
    if (!(a.lr_check > 0.0) || std::isinf(a.lr_check))
      throw UsageError("--lr-check " + v + ": must be a positive number of pixels");
  } else if (opt == "--scale") {
    const std::string v = value();
    a.scale = parse_double(opt, v);
    if (!(a.scale > 0.0 && a.scale <= 1.0)) throw UsageError("--scale " + v + ": must be in (0, 1]");
  } else {
    return false;
  }
  return true;
}

ModelOptions model_options(const Args& a, const std::string& weights) {
  ModelOptions mo{a.device, weights, a.maxdisp, a.profile};
  mo.scale = a.scale;
  mo.precision = a.precision;  // --precision (precision.cpp)
  mo.max_device_memory = a.max_memory;  // --max-memory (tiles.cpp)
  return mo;
}

RunOptions run_options(const Args& a) {
  RunOptions ro;
  ro.confidence = a.confidence;
  ro.min_confidence = float(a.min_confidence);
  ro.lr_check = float(a.lr_check);
  return ro;
}

std::vector<std::string> stereo_output_names(const Args& a, const std::string& stem) {
  if (!a.confidence) return {};
  return {stem + "_conf.pfm", stem + "_conf.png"};
}

std::vector<uint8_t> encode_confidence_png(const std::vector<float>& c, int W, int H) {
  cv::Mat m(H, W, CV_8UC1);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const float v = c[size_t(y) * W + x];
      m.at<uint8_t>(y, x) = uint8_t(std::lround(255.0 * std::min(1.0f, std::max(0.0f, v))));
    }
  std::vector<uint8_t> out;
  if (!cv::imencode(".png", m, out)) throw io::OutputError("confidence PNG: encoding failed");
  return out;
}

void add_stereo_outputs(const Args& a, const Outputs& out, const std::function<std::string(const std::string&)>& path,
                        io::StagedFiles& files) {
  const int W = out.width, H = out.height;
  if (a.confidence) {
    if (out.confidence.size() != size_t(W) * H)
      throw DeviceError("the network returned " + std::to_string(out.confidence.size()) + " confidences for a " +
                        std::to_string(W) + "x" + std::to_string(H) + " pair");
    files.add(path("_conf.pfm"), io::encode_pfm(out.confidence, W, H));
    files.add(path("_conf.png"), encode_confidence_png(out.confidence, W, H));
  }
}

void print_validity(const Args& a, const Outputs& out, const std::string& label) {
  if (a.quiet || out.valid.empty()) return;
  size_t bad = 0;
  for (uint8_t v : out.valid) bad += v ? 0 : 1;
  std::printf("%s: %zu of %zu pixels invalid (%.1f %%: %s)\n", label.c_str(), bad, out.valid.size(),
              100.0 * double(bad) / double(out.valid.size()),
              a.min_confidence > 0 && a.lr_check > 0 ? "--min-confidence, --lr-check"
              : a.lr_check > 0                       ? "--lr-check"
                                                     : "--min-confidence");
}

}  // namespace dvanet::cl_app
