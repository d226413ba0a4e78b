// Weights files: PyTorch checkpoints of the original code (.ckpt zip + restricted pickle reader) and
// .safetensors. Every byte of a file is treated as hostile: all errors are WeightsError naming the file
// and the offending entry / key / offset; nothing is ever executed.
#pragma once
#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

namespace dvanet {

enum class DType { F32, F16, BF16, I64 };

struct HostTensor {
  DType source_dtype = DType::F32;  // dtype in the file
  std::vector<int64_t> shape;       // empty for a scalar
  std::vector<float> f32;           // float tensors, converted to float32 (contiguous, C order)
  std::vector<int64_t> i64;         // int64 tensors (num_batches_tracked)
  int64_t numel() const;
};

using WeightMap = std::map<std::string, HostTensor>;

// Reads a torch.save(state_dict) zip (docs/design.md, "Checkpoint files (.ckpt)").
WeightMap load_checkpoint(const std::string& path);
// Reads a .safetensors file (F32, F16, BF16, I64).
WeightMap load_safetensors(const std::string& path);
// Picks the reader by the file's magic bytes ("PK\x03\x04" = checkpoint, else safetensors).
// Refuses NaN or Inf in float tensors, naming the tensor.
WeightMap load_weights(const std::string& path);
// Writes a .safetensors file (float tensors as F32, or F16 when fp16 is set; int64 as I64), atomically.
void save_safetensors(const std::string& path, const WeightMap& weights, bool fp16 = false);

// Expected names and shapes ("" -> scalar) of a network; compares and throws one WeightsError that lists
// every missing, unexpected and mis-shaped key.
using ShapeList = std::vector<std::pair<std::string, std::vector<int64_t>>>;
void check_weight_names(const WeightMap& weights, const ShapeList& expected, const std::string& file);

}  // namespace dvanet
