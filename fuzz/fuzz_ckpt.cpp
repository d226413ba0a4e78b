// libFuzzer target: a whole .ckpt file (zip container, restricted pickle, storages, views) as
// load_weights() sees it after reading the file: dispatch by magic, the checkpoint reader and the
// NaN / Inf check. The only acceptable failure is WeightsError.
#include "fuzz_common.hpp"
#include "weights/weights_internal.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    const dvanet::WeightMap w = dvanet::load_checkpoint_from_memory(data, size, "fuzz.ckpt");
    dvfuzz::check_weight_map(w);
    dvanet::check_finite(w, "fuzz.ckpt");
  } catch (const dvanet::WeightsError&) {
  }
  return 0;
}
