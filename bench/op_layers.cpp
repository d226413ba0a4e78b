// Microbenchmark of one deconv3d, conv2d or squeeze-excitation layer shape: median and minimum wall
// time of N runs after a warm-up (the minimum is the steadier figure on a machine whose speed
// drifts), and the process CPU seconds of those runs (getrusage: every runtime thread counts), with
// GFLOP/s over the layer's useful multiply-adds (deconv3d: 3.375 taps per output on average).
//
//   op_layers [--device N] [--runs 7] --deconv3d CIN:COUT:D:H:W      (input shape; output 2D x 2H x 2W)
//   op_layers [--device N] [--runs 7] --conv2d CIN:COUT:K:S:H:W[:G]  (groups G, default 1; SiLU)
//   op_layers [--device N] [--runs 7] --se C:H:W[:SQ]                 (squeeze-excitation, SQ default C/24)
// Several --deconv3d / --conv2d / --se options run one after the other. Defaults: the network's layers at
// 256x512 / maxdisp 192: deconv3d 64:32:24:32:64 and 128:64:12:16:32, conv2d 32:32:7:1:256:512 and
// 32:32:5:1:256:512 and 3:32:9:1:256:512.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "cli_util.hpp"
#include "ops/ops.hpp"

namespace {

using dvanet::cli::cpu_seconds;
using dvanet::cli::randn;

template <class F>
void time_runs(const char* what, double gflop, int runs, dvanet::rt::Context& ctx, F&& f) {
  std::vector<double> t;
  f();  // warm-up (compiles)
  ctx.finish("bench");
  const double c0 = cpu_seconds();
  for (int r = 0; r < runs; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    ctx.finish("bench");
    t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
  }
  const double cpu = (cpu_seconds() - c0) / runs;
  const double m = dvanet::cli::median(t);
  std::printf("%-40s %7.2f GFLOP  median %8.2f ms  %7.1f GFLOP/s  min %8.2f ms  cpu %7.3f s/run  %7.1f GFLOP/cpu-s\n",
              what, gflop, m, gflop / (m * 1e-3), *std::min_element(t.begin(), t.end()), cpu, gflop / cpu);
}

}  // namespace

int main(int argc, char** argv) {
  int device = 0, runs = 7;
  std::vector<std::string> dec, c2, se;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      if (i + 1 >= argc) throw dvanet::cli::UsageError(a + " needs a value");
      const std::string v = argv[++i];
      if (a == "--device")
        device = dvanet::cli::parse_int(a, v);
      else if (a == "--runs")
        runs = std::max(1, dvanet::cli::parse_int(a, v));
      else if (a == "--deconv3d")
        dec.push_back(v);
      else if (a == "--conv2d")
        c2.push_back(v);
      else if (a == "--se")
        se.push_back(v);
      else
        throw dvanet::cli::UsageError("unknown option " + a);
    }
  } catch (const dvanet::cli::UsageError& e) {
    return dvanet::cli::error_exit("op_layers", e.what(), 2);
  }
  if (dec.empty() && c2.empty() && se.empty()) {
    dec = {"64:32:24:32:64", "128:64:12:16:32"};
    c2 = {"32:32:7:1:256:512", "32:32:5:1:256:512", "3:32:9:1:256:512"};
  }
  try {
    dvanet::rt::Context ctx(device, dvanet::cli::device_settings(device));
    std::printf("device: %s\n", ctx.info().name.c_str());
    for (const auto& s : dec) {
      int cin, cout, D, H, W;
      if (std::sscanf(s.c_str(), "%d:%d:%d:%d:%d", &cin, &cout, &D, &H, &W) != 5)
        throw dvanet::cli::UsageError("--deconv3d '" + s + "': expected CIN:COUT:D:H:W");
      const auto cw = dvanet::ops::deconv3d_weights(ctx, randn(size_t(cin) * cout * 27, 2, 0.1f),
                                                    randn(size_t(cout), 3, 1.0f), cin, cout, "bench.deconv3d");
      auto tin = ctx.from_host(randn(size_t(cin) * D * H * W, 1, 1.0f), {cin, D, H, W}, "in");
      auto tout = ctx.tensor({cout, 2 * D, 2 * H, 2 * W}, "out");
      auto tres = ctx.from_host(randn(size_t(cout) * 8 * D * H * W, 4, 1.0f), {cout, 2 * D, 2 * H, 2 * W}, "res");
      const double gflop = 2.0 * 3.375 * cin * cout * 8.0 * D * H * W * 1e-9;
      time_runs(("deconv3d " + s + " +res ReLU").c_str(), gflop, runs, ctx,
                [&] { dvanet::ops::deconv3d(ctx, tin, tout, cw, dvanet::ops::Act::ReLU, &tres); });
    }
    for (const auto& s : c2) {
      int cin, cout, k, st, H, W, g = 1;
      const int nf = std::sscanf(s.c_str(), "%d:%d:%d:%d:%d:%d:%d", &cin, &cout, &k, &st, &H, &W, &g);
      if (nf != 6 && nf != 7) throw dvanet::cli::UsageError("--conv2d '" + s + "': expected CIN:COUT:K:S:H:W[:G]");
      const auto cw = dvanet::ops::conv2d_weights(ctx, randn(size_t(cin / g) * cout * k * k, 2, 0.1f),
                                                  randn(size_t(cout), 3, 1.0f), cout, cin, k, st, g, "bench.conv2d");
      const int Ho = dvanet::ops::conv_out(H, k, st), Wo = dvanet::ops::conv_out(W, k, st);
      auto tin = ctx.from_host(randn(size_t(cin) * H * W, 1, 1.0f), {cin, H, W}, "in");
      auto tout = ctx.tensor({cout, Ho, Wo}, "out");
      const double gflop = 2.0 * (cin / g) * cout * k * k * double(Ho) * Wo * 1e-9;
      time_runs(("conv2d " + s + " SiLU").c_str(), gflop, runs, ctx,
                [&] { dvanet::ops::conv2d(ctx, tin, tout, cw, dvanet::ops::Act::SiLU); });
    }
    for (const auto& s : se) {
      int c, H, W, sq = 0;
      const int nf = std::sscanf(s.c_str(), "%d:%d:%d:%d", &c, &H, &W, &sq);
      if (nf != 3 && nf != 4) throw dvanet::cli::UsageError("--se '" + s + "': expected C:H:W[:SQ]");
      if (nf == 3) sq = std::max(1, c / 24);
      const auto sw = dvanet::ops::se_weights(ctx, randn(size_t(c) * sq, 2, 0.1f), randn(size_t(sq), 3, 0.1f),
                                              randn(size_t(c) * sq, 4, 0.1f), randn(size_t(c), 5, 0.1f), c, sq,
                                              "bench.se");
      auto tin = ctx.from_host(randn(size_t(c) * H * W, 1, 1.0f), {c, H, W}, "in");
      auto tsc = ctx.tensor({c}, "scale");
      time_runs(("se " + s).c_str(), double(c) * H * W * 1e-9, runs, ctx,
                [&] { dvanet::ops::squeeze_excite(ctx, tin, tsc, sw); });
    }
  } catch (const std::exception& e) {
    return dvanet::cli::error_exit("op_layers", e.what(), 3);
  }
  return 0;
}
