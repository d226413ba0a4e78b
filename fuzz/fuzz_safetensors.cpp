// libFuzzer target: a .safetensors file (8-byte header length, JSON header, data). Acceptable
// failure: WeightsError. What loads must be self-consistent and survive a write/read round trip.
#include <cstdlib>

#include "fuzz_common.hpp"
#include "weights/weights_internal.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  dvanet::WeightMap w;
  try {
    w = dvanet::load_safetensors_from_memory(data, size, "fuzz.safetensors");
  } catch (const dvanet::WeightsError&) {
    return 0;
  }
  dvfuzz::check_weight_map(w);
  // A file we accepted, re-serialized (float as F32: exact), must load back to the same map.
  try {
    const auto bytes = dvanet::serialize_safetensors(w, false, "fuzz.safetensors");
    const dvanet::WeightMap back = dvanet::load_safetensors_from_memory(bytes, "roundtrip.safetensors");
    if (back.size() != w.size()) std::abort();
    for (const auto& kv : w) {
      auto it = back.find(kv.first);
      if (it == back.end() || it->second.shape != kv.second.shape || it->second.i64 != kv.second.i64 ||
          it->second.f32.size() != kv.second.f32.size())
        std::abort();
      for (size_t i = 0; i < kv.second.f32.size(); ++i) {
        const float a = kv.second.f32[i], b = it->second.f32[i];
        if (!(a == b) && !(a != a && b != b)) std::abort();  // NaN stays NaN
      }
    }
  } catch (const dvanet::WeightsError&) {
    // serialize_safetensors may refuse what it cannot write faithfully (documented); not a finding.
  }
  return 0;
}
