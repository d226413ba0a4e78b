// CLBlast SGEMM throughput on an OpenCL device (square N x N, row-major), median of repeated runs
// after warm-up. With --tuned FILE.json (written by clblast_tuner_xgemm) the best parameters of that
// file are installed through clblast::OverrideParameters first.
//
//   clblast_sgemm [--device N] [--n 2048] [--runs 5] [--tuned clblast_xgemm_1_32.json]
#include <clblast.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <sstream>
#include <string>
#include <unordered_map>
#include <vector>

#include "cli_util.hpp"
#include "runtime/context.hpp"

int main(int argc, char** argv) {
  int device = 0, runs = 5;
  size_t n = 2048;
  std::string tuned;
  try {
    for (int i = 1; i + 1 < argc; i += 2) {
      std::string a = argv[i];
      if (a == "--device") device = dvanet::cli::parse_int(a, argv[i + 1]);
      else if (a == "--n") n = size_t(std::max(1, dvanet::cli::parse_int(a, argv[i + 1])));
      else if (a == "--runs") runs = std::max(1, dvanet::cli::parse_int(a, argv[i + 1]));
      else if (a == "--tuned") tuned = argv[i + 1];
    }
  } catch (const dvanet::cli::UsageError& e) {
    return dvanet::cli::error_exit("clblast_sgemm", e.what(), 2);
  }
  try {
    dvanet::rt::Context ctx(device, dvanet::cli::device_settings(device));
    if (!tuned.empty()) {
      std::ifstream f(tuned, std::ios::binary);
      if (!f) throw dvanet::InputError("cannot read tuner output " + tuned);
      std::stringstream ss;
      ss << f.rdbuf();
      auto p = dvanet::rt::clblast_tuner_best(ss.str(), tuned);
      auto st = clblast::OverrideParameters(ctx.device(), "Xgemm", clblast::Precision::kSingle, p);
      if (st != clblast::StatusCode::kSuccess) throw dvanet::ClError("clblast::OverrideParameters", int(st), tuned);
    }
    auto a = ctx.from_host(std::vector<float>(n * n, 0.5f), {int(n), int(n)}, "A");
    auto b = ctx.from_host(std::vector<float>(n * n, 0.25f), {int(n), int(n)}, "B");
    auto c = ctx.tensor({int(n), int(n)}, "C");
    auto gemm = [&] {
      auto st = clblast::Gemm<float>(clblast::Layout::kRowMajor, clblast::Transpose::kNo, clblast::Transpose::kNo, n, n,
                                     n, 1.0f, a.mem(), 0, n, b.mem(), 0, n, 0.0f, c.mem(), 0, n, ctx.queue_ptr());
      if (st != clblast::StatusCode::kSuccess) throw dvanet::ClError("clblast::Gemm", int(st), "SGEMM " + std::to_string(n));
      ctx.finish("SGEMM");
    };
    gemm();  // warm-up, includes the kernel build
    std::vector<double> t;
    for (int r = 0; r < runs; ++r) {
      auto t0 = std::chrono::steady_clock::now();
      gemm();
      t.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
    }
    const double med = dvanet::cli::median(t);
    std::printf("CLBlast SGEMM %zu^3 on %s (%s): median %.1f ms, %.2f GFLOP/s\n", n, ctx.info().name.c_str(),
                tuned.empty() ? "untuned" : "tuned", med * 1e3, 2.0 * double(n) * n * n / med * 1e-9);
  } catch (const std::exception& e) {
    return dvanet::cli::error_exit("clblast_sgemm", e.what(), 3);
  }
  return 0;
}
