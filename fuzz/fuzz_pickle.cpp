// libFuzzer target: the restricted unpickler alone (a data.pkl), so the fuzzer does not spend its
// time rebuilding zip structure. Acceptable failure: WeightsError. The descriptors it returns must be
// self-consistent (sizes and strides of the same rank, no negative sizes).
#include <cstdio>
#include <cstdlib>

#include "fuzz_common.hpp"
#include "weights/pickle_reader.hpp"
#include "weights/weights_internal.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const auto entries = dvanet::detail::unpickle_state_dict(data, size, "archive/data.pkl", "fuzz.ckpt");
    for (const auto& e : entries) {
      const auto& t = e.second;
      if (t.size.size() != t.stride.size() || t.size.size() > dvanet::detail::kMaxTensorDims) {
        std::fprintf(stderr, "'%s': rank %zu with %zu strides\n", e.first.c_str(), t.size.size(), t.stride.size());
        std::abort();
      }
      for (int64_t s : t.size)
        if (s < 0) {
          std::fprintf(stderr, "'%s': negative size\n", e.first.c_str());
          std::abort();
        }
    }
  } catch (const dvanet::WeightsError&) {
  }
  return 0;
}
