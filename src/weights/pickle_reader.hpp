// Restricted unpickler for the data.pkl of a torch.save(state_dict) checkpoint. It never executes
// anything: it interprets an allow-list of opcodes (protocol 2, plus the protocol 4 FRAME /
// SHORT_BINUNICODE / MEMOIZE / STACK_GLOBAL) over a symbolic value model, and the only callables it
// "applies" are allow-listed globals that build tensor descriptors:
//   collections.OrderedDict, torch._utils._rebuild_tensor_v2, torch._utils._rebuild_parameter,
//   torch.{Float,Half,BFloat16,Long}Storage (persistent-id storage types).
// Any other global (os.system, builtins.eval, ...) is refused by name; unknown opcodes are refused
// with their byte and offset; memo misses, stack underflow, truncation and absurd nesting too.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "dvanet/weights.hpp"

namespace dvanet::detail {

// A tensor as the pickle describes it; the storage bytes live in the zip entry <root>/data/<key>.
struct PickledTensor {
  DType dtype = DType::F32;   // from the storage type
  std::string storage_key;    // persistent id key
  int64_t storage_numel = 0;  // elements the storage declares
  int64_t offset = 0;         // storage offset, in elements
  std::vector<int64_t> size, stride;
};

// Limits on hostile pickles (the DVANet state dict uses a few thousand objects, nesting depth 5).
constexpr size_t kMaxPickleBytes = size_t(64) << 20;
constexpr size_t kMaxPickleObjects = 4'000'000;
constexpr int kMaxPickleDepth = 64;
constexpr size_t kMaxTensorDims = 16;

// Unpickles `data[0, size)`; the top-level object must be a dict (OrderedDict) of str -> tensor.
// Returns the entries in pickle order. `entry` (e.g. "archive/data.pkl") and `file` name the
// source in error messages.
std::vector<std::pair<std::string, PickledTensor>> unpickle_state_dict(const uint8_t* data, size_t size,
                                                                       const std::string& entry,
                                                                       const std::string& file);

}  // namespace dvanet::detail
