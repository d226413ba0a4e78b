// dvanet_cl, one pair: calibration for the metric outputs, reading the images, running the network
// and writing every output of the pair atomically.
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <future>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core/version.hpp>

#include "cli_util.hpp"
#include "dvanet_cl/dvanet_cl.hpp"
#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"
#include "io/calib.hpp"
#include "io/image.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"


namespace dvanet::cl_app {

Metric make_metric(const Args& a) {
  if (!a.rectify.empty()) return rectified_metric(a);  // rectify.cpp
  Metric m;
  if (!a.calib.empty()) {
    static_cast<io::Calib&>(m) = io::read_calib(a.calib);
    m.on = true;
    m.calib_path = a.calib;
  }
  if (a.focal) m.focal = *a.focal;
  if (a.baseline) m.baseline = *a.baseline;
  if (a.doffs) m.doffs = *a.doffs;
  if (a.calib.empty()) {
    if (a.focal.has_value() != a.baseline.has_value())
      throw UsageError(std::string(a.focal ? "--focal" : "--baseline") + " needs " + (a.focal ? "--baseline" : "--focal") +
                       " too (or --calib FILE)");
    if (a.doffs && !a.focal) throw UsageError("--doffs needs --focal and --baseline (or --calib FILE)");
    m.on = a.focal.has_value();
  }
  if (a.ply && !m.on) throw UsageError("--ply needs calibration: --calib FILE, or --focal F --baseline B");
  return m;
}

// --------------------------------------------------------------------------- one pair

fs::path check_out_dir(const std::string& dir) {
  std::error_code ec;
  const fs::path p(dir.empty() ? "." : dir);
  if (fs::exists(p, ec) && !fs::is_directory(p, ec)) throw UsageError("--out " + dir + ": exists and is not a directory");
  return p;
}

void ensure_out_dir(const fs::path& p) {
  std::error_code ec;
  if (fs::is_directory(p, ec)) return;
  fs::create_directories(p, ec);
  if (ec) throw InputError("--out " + p.string() + ": cannot create the directory: " + ec.message());
}



void check_size(const ImageRGB8& im, const std::string& path, const char* what) {
  if (im.width < 32 || im.height < 32)
    throw InputError(path + ": " + what + " is " + std::to_string(im.width) + "x" + std::to_string(im.height) +
                     ", below the minimum of 32x32");
}

Loaded load_pair(const Pair& p) {
  Loaded l;
  if (p.right.empty()) {
    const ImageRGB8 pair = io::load_image_rgb8(p.left);
    io::split_side_by_side(pair, p.left, &l.left, &l.right);
    check_size(l.left, p.left, "each view of the side-by-side image");
  } else {
    l.left = io::load_image_rgb8(p.left);
    l.right = io::load_image_rgb8(p.right);
    if (l.left.width != l.right.width || l.left.height != l.right.height)
      throw InputError(p.left + " is " + std::to_string(l.left.width) + "x" + std::to_string(l.left.height) + " but " + p.right +
                       " is " + std::to_string(l.right.width) + "x" + std::to_string(l.right.height) +
                       ": the left and right images must have the same size");
    check_size(l.left, p.left, "the image");
  }
  return l;
}


std::vector<std::string> output_names(const Options& o, const std::string& stem) {
  std::vector<std::string> v = {stem + "_disp.pfm", stem + "_disp.png", stem + "_depthnorm.pfm"};
  if (!o.args.no_color) v.push_back(stem + "_disp_color.png");
  if (o.metric.on) v.push_back(stem + "_depth.pfm");
  if (o.metric.on && o.args.ply) v.push_back(stem + ".ply");
  for (auto& n : stereo_output_names(o.args, stem)) v.push_back(n);
  if (o.rectify) v.insert(v.end(), {stem + "_rect_left.png", stem + "_rect_right.png"});
  return v;
}

void print_profile(const Outputs& out, const std::string& stem) {
  std::printf("profile of %s (%dx%d):\n  stages (ms):\n", stem.c_str(), out.width, out.height);
  double sum = 0;
  for (const auto& [name, ms] : out.stage_ms) {
    std::printf("    %-28s %10.3f\n", name.c_str(), ms);
    sum += ms;
  }
  std::printf("    %-28s %10.3f\n", "(sum of stages)", sum);
  std::printf("    %-28s %10.3f\n", "total run", out.total_ms);
  if (out.layer_ms.empty()) {
    std::printf("  no per-layer times (the device reported none)\n");
  } else {
    std::vector<std::pair<std::string, double>> layers(out.layer_ms.begin(), out.layer_ms.end());
    std::sort(layers.begin(), layers.end(), [](const auto& a, const auto& b) { return a.second > b.second; });
    double total = 0;
    for (const auto& l : layers) total += l.second;
    const size_t n = std::min<size_t>(20, layers.size());
    std::printf("  top %zu of %zu layers by kernel time (ms, %% of %.3f ms):\n", n, layers.size(), total);
    for (size_t i = 0; i < n; ++i)
      std::printf("    %-40s %10.3f %6.1f%%\n", layers[i].first.c_str(), layers[i].second,
                  total > 0 ? 100.0 * layers[i].second / total : 0.0);
  }
  std::fflush(stdout);
}

double process_pair(Model& model, const Options& o, const Pair& p, const Loaded& input, std::vector<std::string>* written) {
  Metric metric = o.metric;
  Loaded rectified;  // --rectify: the views and the camera of the rectified frame
  const Loaded& im = o.rectify ? (rectified = rectify_pair(*o.rectify, input, &metric)) : input;
  // --max-memory: how the pair runs (tiles.cpp), once per image size; a budget below the smallest
  // tile's need is refused here, before any kernel.
  const std::string tiles = tile_plan_line(model, im.left.width, im.left.height, run_options(o.args));
  static std::pair<int, int> told{0, 0};
  if (!tiles.empty() && (!o.args.quiet || o.args.profile) && told != std::make_pair(im.left.width, im.left.height)) {
    std::printf("%s: %s\n", p.stem.c_str(), tiles.c_str());
    told = {im.left.width, im.left.height};
  }
  const Outputs out = model.run(im.left, im.right, run_options(o.args));
  const int W = out.width, H = out.height;
  if (out.disparity.size() != size_t(W) * H || out.depth_norm.size() != size_t(W) * H)
    throw DeviceError("the network returned " + std::to_string(out.disparity.size()) + " disparities for a " + std::to_string(W) +
                      "x" + std::to_string(H) + " pair");
  if (o.args.profile) print_profile(out, p.stem);

  ensure_out_dir(o.out_dir);
  io::StagedFiles files;
  auto path = [&](const std::string& suffix) { return (o.out_dir / (p.stem + suffix)).string(); };
  files.add(path("_disp.pfm"), io::encode_pfm(out.disparity, W, H));
  files.add(path("_disp.png"), io::encode_png16(io::disparity_to_u16(out.disparity), W, H));
  if (!o.args.no_color) files.add(path("_disp_color.png"), io::encode_disparity_color_png(out.disparity, W, H));
  files.add(path("_depthnorm.pfm"), io::encode_pfm(out.depth_norm, W, H));
  add_stereo_outputs(o.args, out, path, files);
  if (o.rectify) {
    files.add(path("_rect_left.png"), io::encode_rgb_png(im.left));
    files.add(path("_rect_right.png"), io::encode_rgb_png(im.right));
  }
  if (metric.on) {
    const Metric& m = metric;
    if (!o.args.quiet && m.width > 0 && m.height > 0 && (m.width != W || m.height != H))
      std::fprintf(stderr, "dvanet_cl: warning: %s is for %dx%d images but %s is %dx%d; the metric outputs assume it fits\n",
                   m.calib_path.c_str(), m.width, m.height, p.stem.c_str(), W, H);
    const auto depth = io::metric_depth(out.disparity, m.focal, m.baseline, m.doffs);
    files.add(path("_depth.pfm"), io::encode_pfm(depth, W, H));
    if (o.args.ply) {
      const double cx = m.has_principal_point ? m.cx : (W - 1) / 2.0, cy = m.has_principal_point ? m.cy : (H - 1) / 2.0;
      files.add(path(".ply"), io::encode_ply(io::point_cloud(depth, im.left, m.focal, cx, cy)));
    }
  }
  files.commit();
  print_validity(o.args, out, p.stem);
  if (written) *written = files.paths();
  return out.total_ms;
}

}  // namespace dvanet::cl_app
