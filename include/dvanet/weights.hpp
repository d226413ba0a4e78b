// Weights files: PyTorch checkpoints of the original code (.ckpt zip + restricted pickle reader) and
// .safetensors. Every byte of a file is treated as hostile: all errors are WeightsError naming the file
// and the offending entry / key / offset; nothing is ever executed.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "dvanet/export.hpp"

namespace dvanet {

enum class DType { F32, F16, BF16, I64 };

struct DVANET_API HostTensor {
  DType source_dtype = DType::F32;  // dtype in the file
  std::vector<int64_t> shape;       // empty for a scalar
  std::vector<float> f32;           // float tensors, converted to float32 (contiguous, C order)
  std::vector<int64_t> i64;         // int64 tensors (num_batches_tracked)
  int64_t numel() const;
};

using WeightMap = std::map<std::string, HostTensor>;

// What a weights file says about itself: the string pairs of a safetensors file's "__metadata__"
// (dvanet-cl writes "format", and for its own models "maxdisp", "trained_on", "input", "note");
// empty for a PyTorch checkpoint, which carries none.
using WeightMetadata = std::map<std::string, std::string>;

// The disparity range a model was made for: its metadata's "maxdisp" (a positive multiple of 64,
// at most 1024; anything else is an error naming the file), else 192, the paper's range (original
// checkpoints). Used when ModelOptions::maxdisp is 0.
constexpr int kPaperMaxdisp = 192;
DVANET_API int model_maxdisp(const WeightMetadata& meta, const std::string& file);

// Reads a torch.save(state_dict) zip (docs/design.md, "Checkpoint files (.ckpt)").
DVANET_API WeightMap load_checkpoint(const std::string& path);
// Reads a .safetensors file (F32, F16, BF16, I64).
DVANET_API WeightMap load_safetensors(const std::string& path);
// Picks the reader by the file's magic bytes ("PK\x03\x04" = checkpoint, else safetensors).
// Refuses NaN or Inf in float tensors, naming the tensor. `metadata`, when given, receives the
// file's metadata (cleared first).
DVANET_API WeightMap load_weights(const std::string& path, WeightMetadata* metadata = nullptr);
// Writes a .safetensors file (float tensors as F32, or F16 when fp16 is set; int64 as I64), atomically;
// `metadata` goes into "__metadata__" after "format": "pt".
DVANET_API void save_safetensors(const std::string& path, const WeightMap& weights, bool fp16 = false,
                      const WeightMetadata& metadata = {});

// Expected names and shapes ("" -> scalar) of a network; compares and throws one WeightsError that lists
// every missing, unexpected and mis-shaped key.
using ShapeList = std::vector<std::pair<std::string, std::vector<int64_t>>>;
DVANET_API void check_weight_names(const WeightMap& weights, const ShapeList& expected, const std::string& file);

}  // namespace dvanet
