// Microbenchmark of the conv3d paths on one layer shape: median kernel time of N runs after a
// warm-up, per path (direct, winograd, clblast), with GFLOP/s over the direct multiply-adds.
//
//   op_conv3d [--device N] [--runs 7] [--shape CIN:COUT:D:H:W] [--k 1|3] [--stride 1|2]
//             [--paths direct,winograd,clblast]
// Default shape: the network's full-resolution 3D layer at 256x512 / maxdisp 192 (32:32:48:64:128),
// k 3, stride 1 (the Winograd path only runs k 3 stride 1; elsewhere it falls back to direct). The
// direct kernel's mapping, tile and work-group come from the settings (DVANET_CONV3D_MAP,
// DVANET_CONV3D_TILE, DVANET_CONV3D_LOCAL, DVANET_CONV3D_STAGE).
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "cli_util.hpp"
#include "ops/ops.hpp"

int main(int argc, char** argv) {
  int device = 0, runs = 7, cin = 32, cout = 32, D = 48, H = 64, W = 128, k = 3, stride = 1;
  std::string paths = "direct,winograd,clblast";
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      if (i + 1 >= argc) throw dvanet::cli::UsageError(a + " needs a value");
      const std::string v = argv[++i];
      if (a == "--device") {
        device = dvanet::cli::parse_int(a, v);
      } else if (a == "--runs") {
        runs = std::max(1, dvanet::cli::parse_int(a, v));
      } else if (a == "--k") {
        k = dvanet::cli::parse_int(a, v);
        if (k != 1 && k != 3) throw dvanet::cli::UsageError("--k " + v + ": expected 1 or 3");
      } else if (a == "--stride") {
        stride = dvanet::cli::parse_int(a, v);
        if (stride != 1 && stride != 2) throw dvanet::cli::UsageError("--stride " + v + ": expected 1 or 2");
      } else if (a == "--paths") {
        paths = v;
      } else if (a == "--shape") {
        if (std::sscanf(v.c_str(), "%d:%d:%d:%d:%d", &cin, &cout, &D, &H, &W) != 5 || cin < 1 || cout < 1 || D < 1 ||
            H < 1 || W < 1)
          throw dvanet::cli::UsageError("--shape '" + v + "': expected CIN:COUT:D:H:W");
      } else {
        throw dvanet::cli::UsageError("unknown option " + a);
      }
    }
  } catch (const dvanet::cli::UsageError& e) {
    return dvanet::cli::error_exit("op_conv3d", e.what(), 2);
  }
  try {
    dvanet::rt::Context ctx(device, dvanet::cli::device_settings(device));
    std::mt19937 g(1);
    std::normal_distribution<float> n(0.0f, 1.0f);
    const int kkk = k * k * k;
    const int Do = dvanet::ops::conv_out(D, k, stride), Ho = dvanet::ops::conv_out(H, k, stride),
              Wo = dvanet::ops::conv_out(W, k, stride);
    std::vector<float> x(size_t(cin) * D * H * W), w(size_t(cout) * cin * kkk), b(static_cast<size_t>(cout));
    for (auto& v : x) v = n(g);
    for (auto& v : w) v = 0.1f * n(g);
    for (auto& v : b) v = n(g);
    auto tin = ctx.from_host(x, {cin, D, H, W}, "in");
    auto tout = ctx.tensor({cout, Do, Ho, Wo}, "out");
    const double gflop = 2.0 * kkk * cin * cout * double(Do) * Ho * Wo * 1e-9;
    std::printf("device: %s\nshape: cin %d cout %d D %d H %d W %d k %d stride %d (%.2f GFLOP direct)\n",
                ctx.info().name.c_str(), cin, cout, D, H, W, k, stride, gflop);
    std::stringstream ss(paths);
    std::string p;
    std::vector<float> ref;
    while (std::getline(ss, p, ',')) {
      auto ops = ctx.settings().ops;
      ops.conv3d_path = dvanet::rt::parse_conv3d_path(p, "--paths");
      ctx.set_op_settings(ops);
      // Uploaded per path: only the CLBlast path's weights carry the copy its GEMM reads.
      const auto cw = dvanet::ops::conv3d_weights(ctx, w, b, cout, cin, k, stride, "bench");
      std::vector<double> t;
      for (int r = 0; r <= runs; ++r) {
        ctx.finish("bench");
        const auto t0 = std::chrono::steady_clock::now();
        dvanet::ops::conv3d(ctx, tin, tout, cw, dvanet::ops::Act::ReLU);
        ctx.finish("bench");
        const auto t1 = std::chrono::steady_clock::now();
        if (r > 0) t.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
      }
      const auto out = ctx.to_host(tout);
      double maxd = 0;
      if (ref.empty()) ref = out;
      for (size_t i = 0; i < out.size(); ++i) maxd = std::max(maxd, double(std::fabs(out[i] - ref[i])));
      const double m = dvanet::cli::median(t);
      std::printf("%-9s median %9.2f ms  %7.2f GFLOP/s (direct-equivalent)  max |diff| vs first path %.2e  [%s]\n",
                  p.c_str(), m, gflop / (m * 1e-3), maxd, ctx.last_launch().c_str());
    }
  } catch (const std::exception& e) {
    return dvanet::cli::error_exit("op_conv3d", e.what(), 3);
  }
  return 0;
}
