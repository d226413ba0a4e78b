// The memory-bandwidth ceiling of dvanet_bench --profile: a STREAM-like copy and triad through the
// OpenCL device the model runs on (the same runtime, its own buffers and work-group choice) and a
// plain C++ triad on the host's threads. Arrays of 16 Mi floats (64 MiB each, far beyond the caches),
// the best of 7 timed repetitions after one warm-up; bytes counted as STREAM does (copy 2, triad 3
// arrays per element, no write-allocate traffic).
#pragma once

#include <algorithm>
#include <chrono>
#include <string>
#include <thread>
#include <vector>

#include "runtime/context.hpp"
#include "runtime/settings.hpp"

namespace bench {

struct Bandwidth {
  double device_copy_gbs = 0, device_triad_gbs = 0, host_triad_gbs = 0;
  // The ceiling the roofline judges memory-bound layers by: the best the machine's memory gave.
  double ceiling() const { return std::max({device_copy_gbs, device_triad_gbs, host_triad_gbs}); }
};

namespace detail {

constexpr size_t kFloats = size_t(16) << 20;
constexpr int kReps = 7;

inline double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// The best time of kReps runs of f after one warm-up.
template <class F>
double best_seconds(F&& f) {
  f();
  double best = 1e30;
  for (int r = 0; r < kReps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    f();
    best = std::min(best, seconds_since(t0));
  }
  return best;
}

constexpr const char* kStreamSource = R"CL(
__kernel void stream_copy(__global float4* a, __global const float4* b, const int n4) {
  const int i = get_global_id(0);
  if (i < n4) a[i] = b[i];
}
__kernel void stream_triad(__global float4* a, __global const float4* b, __global const float4* c, const float s,
                           const int n4) {
  const int i = get_global_id(0);
  if (i < n4) a[i] = b[i] + s * c[i];
}
)CL";

}  // namespace detail

// Host triad a = b + s * c over `threads` threads, each on its own contiguous part (first touch there).
inline double host_triad_gbs(int threads) {
  using detail::kFloats;
  threads = std::max(1, threads);
  std::vector<float> a(kFloats), b(kFloats), c(kFloats);
  auto parallel = [&](auto body) {
    std::vector<std::thread> pool;
    for (int t = 0; t < threads; ++t)
      pool.emplace_back([&, t] { body(kFloats * t / threads, kFloats * (t + 1) / threads); });
    for (auto& th : pool) th.join();
  };
  parallel([&](size_t i0, size_t i1) {
    for (size_t i = i0; i < i1; ++i) b[i] = 1.0f + float(i % 7), c[i] = 2.0f;
  });
  const float s = 3.0f;
  const double sec = detail::best_seconds([&] {
    parallel([&](size_t i0, size_t i1) {
      float* __restrict pa = a.data();
      const float* __restrict pb = b.data();
      const float* __restrict pc = c.data();
      for (size_t i = i0; i < i1; ++i) pa[i] = pb[i] + s * pc[i];
    });
  });
  return 3.0 * kFloats * sizeof(float) / sec * 1e-9;
}

// Copy and triad through OpenCL device `device` (list_devices() numbering), timed around
// enqueue + clFinish. Throws what the runtime throws (ClError, DeviceLimitError) on failure.
inline Bandwidth measure_bandwidth(int device, int host_threads) {
  using detail::kFloats;
  dvanet::ModelOptions mo;
  mo.device = device;
  dvanet::rt::Context ctx(device, dvanet::rt::settings_for(mo));
  ctx.add_programs({{"bench_stream", detail::kStreamSource}});
  const size_t bytes = kFloats * sizeof(float);
  const auto a = ctx.alloc(bytes, "stream a"), b = ctx.alloc(bytes, "stream b"), c = ctx.alloc(bytes, "stream c");
  ctx.fill_zero(a, "stream a");
  ctx.fill_zero(b, "stream b");
  ctx.fill_zero(c, "stream c");
  // float4 per work-item: on PoCL 3x the rate of one float per work-item; Intel's CPU runtime reaches
  // a few GB/s either way (its kernels there are judged by the host triad, the higher ceiling).
  const int n4 = int(kFloats / 4);
  cl_kernel copy = ctx.kernel("bench_stream", "stream_copy");
  cl_kernel triad = ctx.kernel("bench_stream", "stream_triad");
  dvanet::rt::set_args(copy, "stream_copy", a, b, n4);
  dvanet::rt::set_args(triad, "stream_triad", a, b, c, 3.0f, n4);
  auto run = [&](cl_kernel k, const char* where) {
    return detail::best_seconds([&] {
      ctx.launch(k, {size_t(n4)}, {}, where);
      ctx.finish(where);
    });
  };
  Bandwidth bw;
  bw.device_copy_gbs = 2.0 * bytes / run(copy, "stream copy") * 1e-9;
  bw.device_triad_gbs = 3.0 * bytes / run(triad, "stream triad") * 1e-9;
  bw.host_triad_gbs = host_triad_gbs(host_threads);
  return bw;
}

}  // namespace bench
