// Shared by the libFuzzer targets: what a parser may legitimately do with hostile bytes is return a
// result or throw its documented error type. Anything else (another exception, a crash, a sanitizer
// report, a hang, an allocation above libFuzzer's -malloc_limit_mb) is a finding.
#pragma once
#include <cstdint>
#include <cstdlib>
#include <cstdio>
#include <vector>

#include "dvanet/weights.hpp"

namespace dvfuzz {

// Every float tensor's element count must match its shape; int64 tensors likewise.
inline void check_weight_map(const dvanet::WeightMap& w) {
  for (const auto& kv : w) {
    const dvanet::HostTensor& t = kv.second;
    int64_t n = 1;
    for (int64_t d : t.shape) {
      if (d < 0) {
        std::fprintf(stderr, "negative dim in '%s'\n", kv.first.c_str());
        std::abort();
      }
      n *= d;
    }
    const size_t have = t.source_dtype == dvanet::DType::I64 ? t.i64.size() : t.f32.size();
    if (int64_t(have) != n || t.numel() != n) {
      std::fprintf(stderr, "tensor '%s': %zu values for %lld elements\n", kv.first.c_str(), have, (long long)n);
      std::abort();
    }
  }
}

}  // namespace dvfuzz
