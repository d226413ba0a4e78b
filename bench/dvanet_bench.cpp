// End-to-end benchmark of dvanet-cl: per-pair time (median of N runs after warm-up) at given sizes,
// the split per stage and per layer (with profiling), peak device memory, and time to the first pair.
//
//   dvanet_bench --weights W [--device N] [--runs 5] [--size HxW:maxdisp ...] [--image pair.png]
//                [--profile] [--json out.json] [--ceiling GFLOPS | --sgemm-json sgemm.json]
//                [--precision fp32|fp16]
// The input is the bundled example pair resized to each size. With --profile the per-layer table is a
// roofline (include/dvanet/roofline.hpp): FLOPs, bytes, time, GFLOP/s and % of the SGEMM ceiling
// (--ceiling, or the "gflops" of tools/bench/sgemm_ceiling.py's JSON line), per layer and per class;
// and GB/s against the memory-bandwidth ceiling measured in the same run (bench/bandwidth.hpp: STREAM
// copy / triad through the same device, a plain C++ triad; the best of them), with the ceiling that
// bounds each layer at its FLOPs per byte and its share of that roof.
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <map>
#include <sstream>
#include <string>
#include <vector>

#include "bandwidth.hpp"
#include "cli_util.hpp"
#include "dvanet/dvanet.hpp"
#include "dvanet/roofline.hpp"

namespace {

using Clock = std::chrono::steady_clock;
using dvanet::cli::median;
double ms(Clock::time_point a, Clock::time_point b) { return std::chrono::duration<double, std::milli>(b - a).count(); }

dvanet::ImageRGB8 to_image(const cv::Mat& bgr) {
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  dvanet::ImageRGB8 im;
  im.width = rgb.cols;
  im.height = rgb.rows;
  im.data.assign(rgb.data, rgb.data + rgb.total() * 3);
  return im;
}

// Multiply-accumulates of the network at H x W (padded) and maxdisp, from the layer shapes (docs/design.md, "Cost").
double model_gmac(int H, int W, int maxdisp) {
  const double cells = double(maxdisp / 4) * (H / 4) * (W / 4);
  return (270e3 * double(H) * W + 519e3 * cells) * 1e-9;
}

const char* const kUsage =
    "usage: dvanet_bench --weights W [--device N] [--runs N] [--size HxW:maxdisp]... [--image F] [--profile]\n"
    "                    [--json F] [--ceiling GFLOPS | --sgemm-json F] [--precision fp32|fp16]\n"
    "  --size HxW:maxdisp   a size to time (repeatable; default 256x512:192)\n"
    "  --runs N             timed runs after one warm-up (median; default 5)\n"
    "  --profile            per-layer kernel times: the roofline table (FLOPs nominal and Winograd GEMM, bytes\n"
    "                       read / written, ms, GFLOP/s, % of the SGEMM ceiling; GB/s, % of the bandwidth\n"
    "                       ceiling measured first (STREAM copy / triad on the device, C++ triad on the host),\n"
    "                       the bounding ceiling, % of that roof) per layer and per layer class\n"
    "  --ceiling GFLOPS     the SGEMM ceiling for the % column\n"
    "  --sgemm-json F       ... or the \"gflops\" of tools/bench/sgemm_ceiling.py's output F\n"
    "  --precision P        fp32 (default) or fp16: storage of the cost volumes and 3D weights\n"
    "  --json F             everything (with --profile: \"roofline\" per size) as JSON\n";

// The "gflops" value of tools/bench/sgemm_ceiling.py's one-line JSON.
double read_ceiling(const std::string& path) {
  std::ifstream f(path);
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string s = ss.str();
  const auto k = s.find("\"gflops\":");
  double v = 0;
  if (!f || k == std::string::npos || std::sscanf(s.c_str() + k + 9, "%lf", &v) != 1 || !(v > 0))
    throw dvanet::InputError("--sgemm-json " + path + ": no positive \"gflops\" value (want sgemm_ceiling.py's output)");
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  std::string weights, image = "examples/motorcycle_pair.png", json, sgemm_json;
  double ceiling = 0;
  int device = 0, runs = 5;
  bool profile = false;
  dvanet::Precision precision = dvanet::Precision::FP32;
  std::vector<std::string> sizes;
  try {
    for (int i = 1; i < argc; ++i) {
      std::string a = argv[i];
      auto next = [&]() -> std::string {
        if (i + 1 >= argc) throw dvanet::cli::UsageError(a + " needs a value");
        return argv[++i];
      };
      if (a == "--weights") weights = next();
      else if (a == "--device") device = dvanet::cli::parse_int(a, next());
      else if (a == "--runs") runs = std::max(1, dvanet::cli::parse_int(a, next()));
      else if (a == "--size") sizes.push_back(next());
      else if (a == "--image") image = next();
      else if (a == "--json") json = next();
      else if (a == "--profile") profile = true;
      else if (a == "--precision") precision = dvanet::cli::parse_precision(a, next());
      else if (a == "--ceiling") ceiling = dvanet::cli::parse_double(a, next());
      else if (a == "--sgemm-json") sgemm_json = next();
      else if (a == "--help" || a == "-h") {
        std::fputs(kUsage, stdout);
        return 0;
      } else {
        std::fputs(kUsage, stderr);
        return 2;
      }
    }
  } catch (const dvanet::cli::UsageError& e) {
    return dvanet::cli::error_exit("dvanet_bench", e.what(), 2);
  }
  if (sizes.empty()) sizes = {"256x512:192"};
  try {
    if (!sgemm_json.empty()) ceiling = read_ceiling(sgemm_json);
    cv::Mat pair = cv::imread(image, cv::IMREAD_COLOR);
    if (pair.empty() || pair.cols % 2) throw dvanet::InputError("cannot read side-by-side pair " + image);
    const cv::Mat lsrc = pair(cv::Rect(0, 0, pair.cols / 2, pair.rows)), rsrc = pair(cv::Rect(pair.cols / 2, 0, pair.cols / 2, pair.rows));

    std::ostringstream js;
    js << "{\"device\": \"" << dvanet::list_devices().at(device).name << "\"";
    bench::Bandwidth bw;
    if (profile) {
      bw = bench::measure_bandwidth(device, int(std::max(1u, std::thread::hardware_concurrency())));
      std::printf("bandwidth: device copy %.1f GB/s, device triad %.1f GB/s, host C++ triad %.1f GB/s -> ceiling %.1f GB/s; SGEMM ceiling %.1f GFLOP/s\n",
                  bw.device_copy_gbs, bw.device_triad_gbs, bw.host_triad_gbs, bw.ceiling(), ceiling);
      js << ", \"bandwidth\": {\"device_copy_gbs\": " << bw.device_copy_gbs << ", \"device_triad_gbs\": "
         << bw.device_triad_gbs << ", \"host_triad_gbs\": " << bw.host_triad_gbs << ", \"ceiling_gbs\": " << bw.ceiling() << "}";
    }
    js << ", \"sizes\": [";
    std::map<int, std::unique_ptr<dvanet::Model>> models;
    for (size_t si = 0; si < sizes.size(); ++si) {
      int H = 0, W = 0, maxdisp = 0;
      if (std::sscanf(sizes[si].c_str(), "%dx%d:%d", &H, &W, &maxdisp) != 3)
        throw dvanet::InputError("bad --size " + sizes[si] + " (want HxW:maxdisp)");
      const auto t_load0 = Clock::now();
      if (!models[maxdisp]) {
        dvanet::ModelOptions mo{device, weights, maxdisp, profile};
        mo.precision = precision;
        models[maxdisp] = std::make_unique<dvanet::Model>(mo);
      }
      const double load_ms = ms(t_load0, Clock::now());
      auto& m = *models[maxdisp];
      cv::Mat l, r;
      cv::resize(lsrc, l, cv::Size(W, H), 0, 0, cv::INTER_AREA);
      cv::resize(rsrc, r, cv::Size(W, H), 0, 0, cv::INTER_AREA);
      const auto L = to_image(l), R = to_image(r);
      const auto t0 = Clock::now();
      auto first = m.run(L, R);  // warm-up (includes kernel builds on a cold cache)
      const double first_ms = ms(t0, Clock::now());
      std::vector<double> times;
      std::map<std::string, std::vector<double>> stage, layer;
      const auto macs = first.layer_macs;
      const auto costs = first.layer_cost;
      for (int k = 0; k < runs; ++k) {
        auto out = m.run(L, R);
        times.push_back(out.total_ms);
        for (auto& kv : out.stage_ms) stage[kv.first].push_back(kv.second);
        for (auto& kv : out.layer_ms) layer[kv.first].push_back(kv.second);
      }
      const double med = median(times), gmac = model_gmac((H + 31) / 32 * 32, (W + 31) / 32 * 32, maxdisp);
      std::printf("%dx%d maxdisp %d: median %.1f ms over %d runs (first run %.1f ms, model load %.1f ms), %.1f GMAC, %.2f GFLOP/s, peak device memory %.1f MiB\n",
                  H, W, maxdisp, med, runs, first_ms, load_ms, gmac, 2 * gmac / (med * 1e-3), double(m.peak_device_bytes()) / (1 << 20));
      for (auto& kv : stage) std::printf("  stage %-20s %9.1f ms\n", kv.first.c_str(), median(kv.second));
      std::map<std::string, double> layer_med;
      for (auto& kv : layer) layer_med[kv.first] = median(kv.second);
      const auto roof = dvanet::roofline(layer_med, costs, ceiling);
      if (profile) std::fputs(dvanet::roofline_text(roof, bw.ceiling()).c_str(), stdout);
      js << (si ? ", " : "") << "{\"height\": " << H << ", \"width\": " << W << ", \"maxdisp\": " << maxdisp
         << ", \"median_ms\": " << med << ", \"runs_ms\": [";
      for (size_t k = 0; k < times.size(); ++k) js << (k ? ", " : "") << times[k];
      js << "], \"first_ms\": " << first_ms << ", \"load_ms\": " << load_ms
         << ", \"gmac\": " << gmac << ", \"peak_bytes\": " << m.peak_device_bytes() << ", \"stages\": {";
      bool c = false;
      for (auto& kv : stage) { js << (c ? ", " : "") << "\"" << kv.first << "\": " << median(kv.second); c = true; }
      js << "}, \"layers\": {";
      c = false;
      for (auto& kv : layer) { js << (c ? ", " : "") << "\"" << kv.first << "\": " << median(kv.second); c = true; }
      js << "}, \"layer_macs\": {";
      c = false;
      for (auto& kv : macs) { js << (c ? ", " : "") << "\"" << kv.first << "\": " << kv.second; c = true; }
      js << "}";
      if (profile) js << ", \"roofline\": " << dvanet::roofline_json(roof, bw.ceiling());
      js << "}";
    }
    js << "]}\n";
    if (!json.empty()) std::ofstream(json) << js.str();
  } catch (const dvanet::InputError& e) {
    return dvanet::cli::error_exit("dvanet_bench", e.what(), 2);
  } catch (const std::exception& e) {
    return dvanet::cli::error_exit("dvanet_bench", e.what(), 3);
  }
  return 0;
}
