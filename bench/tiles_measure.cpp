// Tiled inference (ModelOptions::max_device_memory, src/model/tiling.cpp) against the untiled run on
// one pair: planned and peak device memory, time, and the disparity difference (mean, 99th
// percentile, max, share of pixels off by more than 1 px). The figures of README "Tiles" and of the
// overlap choice in src/model/tiling.cpp come from it.
//
//   tiles_measure LEFT RIGHT [--maxdisp N] [--weights FILE] [--device N] --budget SIZE [--no-untiled]
//       one tiled run within SIZE (512M, 1G, ...) and, unless --no-untiled, the untiled run to compare
//   tiles_measure LEFT RIGHT [--maxdisp N] --sweep 0,16,32,64 [--tiles 2x2] [--blend B]
//       for each tile context (px): the largest budget (4 MiB steps) whose plan has at least the
//       given tiles per axis, and the difference of that tiled run to the untiled one
//   --scale X  upscale both views by X (bilinear) first: a larger test pair from a small real one
//   --resize WxH  resize both views to exactly that size (bilinear) instead of --scale
//   --crop X,Y,W,H  cut both views to that rectangle first (before --scale)
//   --passes N  passes of the SE means' pre-pass (tiling::Params::mean_passes; 0: each tile its own)
//   --context C  the tiles' context (px) of a --budget run instead of the default
//   --no-warmup  time the first tiled run (kernel builds included) instead of a second one
//   --tile-means  the pre-pass on the tiles' own layout (Params::means_layout off), not on its own
// Uses the bundled model unless --weights; default maxdisp: the model's own.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "cli_util.hpp"
#include "dvanet/dvanet.hpp"
#include "io/image.hpp"
#include "model/model_access.hpp"
#include "runtime/memory_size.hpp"

using namespace dvanet;

namespace {

struct Diff {
  double mean = 0, p99 = 0, max = 0, over1 = 0;
};

Diff diff(const std::vector<float>& a, const std::vector<float>& b) {
  std::vector<double> d(a.size());
  double s = 0;
  size_t over = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    d[i] = std::fabs(double(a[i]) - double(b[i]));
    s += d[i];
    over += d[i] > 1.0;
  }
  Diff r;
  if (d.empty()) return r;
  r.mean = s / double(d.size());
  r.over1 = 100.0 * double(over) / double(d.size());
  std::sort(d.begin(), d.end());
  r.p99 = d[std::min(d.size() - 1, size_t(0.99 * double(d.size())))];
  r.max = d.back();
  return r;
}

double mib(uint64_t b) { return double(b) / double(1 << 20); }

ImageRGB8 cut(const ImageRGB8& im, const std::vector<int>& c) {
  if (c.empty()) return im;
  if (c.size() != 4 || c[0] < 0 || c[1] < 0 || c[2] < 32 || c[3] < 32 || c[0] + c[2] > im.width ||
      c[1] + c[3] > im.height)
    throw cli::UsageError("--crop X,Y,W,H: a rectangle of at least 32x32 inside the image");
  ImageRGB8 out{c[2], c[3], std::vector<uint8_t>(size_t(c[2]) * c[3] * 3)};
  for (int y = 0; y < c[3]; ++y)
    std::copy_n(&im.data[(size_t(c[1] + y) * im.width + c[0]) * 3], size_t(c[2]) * 3, &out.data[size_t(y) * c[2] * 3]);
  return out;
}

ImageRGB8 upscale(const ImageRGB8& im, double f, int w = 0, int h = 0) {
  if (f == 1.0 && w == 0) return im;
  if (w == 0) w = int(std::lround(im.width * f)), h = int(std::lround(im.height * f));
  cv::Mat src(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.data.data()));
  ImageRGB8 out{w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
  cv::Mat dst(h, w, CV_8UC3, out.data.data());
  cv::resize(src, dst, cv::Size(w, h), 0, 0, cv::INTER_LINEAR);
  return out;
}

struct Timed {
  Outputs out;
  double s = 0;
};
Timed timed_run(Model& m, const ImageRGB8& l, const ImageRGB8& r) {
  const auto t0 = std::chrono::steady_clock::now();
  Timed t;
  t.out = m.run(l, r);
  t.s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  return t;
}

std::vector<int> int_list(const std::string& s, const char* opt = "--sweep") {
  std::vector<int> v;
  size_t i = 0;
  while (i <= s.size()) {
    const size_t j = std::min(s.find(',', i), s.size());
    v.push_back(cli::parse_int(opt, s.substr(i, j - i)));
    i = j + 1;
  }
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    std::vector<std::string> inputs;
    ModelOptions o;
    std::string budget_s, sweep_s, tiles_s = "2x2", crop_s, resize_s;
    bool untiled = true, own_layout = true, warmup = true;
    double scale = 1.0;
    int blend = -1, passes = -1, context = -1;
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      auto val = [&]() -> std::string {
        if (i + 1 >= argc) throw cli::UsageError(a + " needs a value");
        return argv[++i];
      };
      if (a == "--maxdisp") o.maxdisp = cli::parse_int(a, val());
      else if (a == "--weights") o.weights = val();
      else if (a == "--device") o.device = cli::parse_int(a, val());
      else if (a == "--budget") budget_s = val();
      else if (a == "--sweep") sweep_s = val();
      else if (a == "--tiles") tiles_s = val();
      else if (a == "--blend") blend = cli::parse_int(a, val());
      else if (a == "--scale") scale = cli::parse_double(a, val());
      else if (a == "--crop") crop_s = val();
      else if (a == "--resize") resize_s = val();
      else if (a == "--passes") passes = cli::parse_int(a, val());
      else if (a == "--no-untiled") untiled = false;
      else if (a == "--tile-means") own_layout = false;
      else if (a == "--no-warmup") warmup = false;
      else if (a == "--context") context = cli::parse_int(a, val());
      else if (!a.empty() && a[0] == '-') throw cli::UsageError("unknown option " + a);
      else inputs.push_back(a);
    }
    if (inputs.size() != 2 || (budget_s.empty() == sweep_s.empty()))
      throw cli::UsageError("usage: tiles_measure LEFT RIGHT (--budget SIZE | --sweep C1,C2,...) [options]");
    if (o.weights.empty()) o.weights = cli::resolve_weights("");
    const std::vector<int> crop = crop_s.empty() ? std::vector<int>{} : int_list(crop_s, "--crop");
    int rw = 0, rh = 0;
    if (!resize_s.empty() && (std::sscanf(resize_s.c_str(), "%dx%d", &rw, &rh) != 2 || rw < 32 || rh < 32))
      throw cli::UsageError("--resize " + resize_s + ": WxH, at least 32x32");
    const ImageRGB8 l = upscale(cut(io::load_image_rgb8(inputs[0]), crop), scale, rw, rh);
    const ImageRGB8 r = upscale(cut(io::load_image_rgb8(inputs[1]), crop), scale, rw, rh);
    std::printf("pair %s: %dx%d%s\n", inputs[0].c_str(), l.width, l.height,
                scale != 1.0 ? (" (upscaled " + std::to_string(scale) + "x)").c_str() : "");

    if (!budget_s.empty()) {
      o.max_device_memory = rt::parse_memory_size(budget_s, "--budget");
      Model tiled(o);
      if (passes >= 0 || !own_layout) ModelAccess::set_mean_passes(tiled, passes >= 0 ? passes : 3, own_layout);
      if (blend >= 0 || context >= 0) {
        int c = 0, b = 0;
        ModelAccess::tile_params(tiled, &c, &b);
        ModelAccess::set_tile_params(tiled, context >= 0 ? context : c, blend >= 0 ? blend : b);
      }
      const TilePlan p = tiled.tile_plan(l.width, l.height);
      std::printf("maxdisp %d, budget %.0f MiB: %dx%d tiles of %dx%d (context %d px), planned %.0f MiB a tile, "
                  "%.0f MiB whole\n",
                  tiled.maxdisp(), mib(p.budget), p.tiles_x, p.tiles_y, p.tile_width, p.tile_height, p.context,
                  mib(p.tile_bytes), mib(p.untiled_bytes));
      const ModelAccess::MeansPlan mp = ModelAccess::means_plan(tiled, l.width, l.height);
      std::printf("SE means' pre-pass: %dx%d tiles, %d passes, %.0f MiB planned\n", mp.tiles_x, mp.tiles_y, mp.passes,
                  mib(mp.bytes));
      std::fflush(stdout);
      if (warmup) timed_run(tiled, l, r);  // warm-up (kernel builds)
      const Timed t = timed_run(tiled, l, r);
      std::printf("tiled:   %.1f s, peak device memory %.0f MiB (library accounting)\n", t.s, mib(tiled.peak_device_bytes()));
      for (const auto& [stage, ms] : t.out.stage_ms) std::printf("  %s: %.1f s\n", stage.c_str(), ms / 1000.0);
      if (untiled) {
        o.max_device_memory = 0;
        Model whole(o);
        const Timed u = timed_run(whole, l, r);
        const Diff d = diff(t.out.disparity, u.out.disparity);
        const Diff dz = diff(t.out.depth_norm, u.out.depth_norm);
        std::printf("untiled: %.1f s, peak device memory %.0f MiB\n", u.s, mib(whole.peak_device_bytes()));
        std::printf("disparity |tiled - untiled|: mean %.4f px, p99 %.4f px, max %.3f px, %.3f %% of pixels > 1 px\n",
                    d.mean, d.p99, d.max, d.over1);
        std::printf("depth_norm |tiled - untiled|: mean %.2e, p99 %.2e, max %.2e\n", dz.mean, dz.p99, dz.max);
      }
      return 0;
    }

    // --sweep: contexts.
    int want_x = 2, want_y = 2;
    if (std::sscanf(tiles_s.c_str(), "%dx%d", &want_x, &want_y) != 2) throw cli::UsageError("--tiles " + tiles_s + ": XxY");
    Model whole(o);
    if (passes >= 0 || !own_layout) ModelAccess::set_mean_passes(whole, passes >= 0 ? passes : 3, own_layout);
    timed_run(whole, l, r);  // warm-up
    const Timed u = timed_run(whole, l, r);
    std::printf("maxdisp %d, untiled %.1f s, %.0f MiB planned\n", whole.maxdisp(), u.s, mib(whole.memory_needed(l.width, l.height)));
    std::printf("%8s %6s %10s %12s %8s %10s %10s %9s %9s\n", "context", "tiles", "tile", "MiB a tile", "time s",
                "mean px", "p99 px", "max px", "% > 1px");
    int c0 = 0, b0 = 0;
    ModelAccess::tile_params(whole, &c0, &b0);
    for (int c : int_list(sweep_s)) {
      // The largest budget (4 MiB steps below the untiled need) whose plan has the wanted tiles.
      Model& t = whole;
      ModelAccess::set_tile_params(t, c, blend >= 0 ? blend : b0);
      uint64_t b = whole.memory_needed(l.width, l.height);
      TilePlan p;
      bool ok = false;
      while (b > (uint64_t(8) << 20)) {
        b -= uint64_t(4) << 20;
        ModelAccess::set_max_device_memory(t, b);
        try {
          p = t.tile_plan(l.width, l.height);
        } catch (const DeviceLimitError&) {
          break;
        }
        if (p.tiles_x >= want_x && p.tiles_y >= want_y) {
          ok = true;
          break;
        }
      }
      if (!ok) {
        std::printf("%8d  no layout with %dx%d tiles\n", c, want_x, want_y);
        continue;
      }
      const Timed tr = timed_run(t, l, r);
      const Diff d = diff(tr.out.disparity, u.out.disparity);
      std::printf("%8d %3dx%-2d %5dx%-4d %12.0f %8.1f %10.4f %10.4f %9.3f %9.3f\n", c, p.tiles_x, p.tiles_y, p.tile_width,
                  p.tile_height, mib(p.tile_bytes), tr.s, d.mean, d.p99, d.max, d.over1);
      std::fflush(stdout);
    }
    return 0;
  } catch (const cli::UsageError& e) {
    return cli::error_exit("tiles_measure", e.what(), 2);
  } catch (const InputError& e) {
    return cli::error_exit("tiles_measure", e.what(), 2);
  } catch (const std::exception& e) {
    return cli::error_exit("tiles_measure", e.what(), 3);
  }
}
