// The DVANet network on the device: weights (BN folded at load) and the forward pass of docs/design.md, "Forward pass".
#pragma once
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "dvanet/weights.hpp"
#include "ops/ops.hpp"

namespace dvanet::net {

struct MBConvW {
  bool expand = false, residual = false;
  ops::ConvWeights exp, dw, proj;
  ops::SEWeights se;
};

struct HourglassW {
  ops::ConvWeights conv1, conv2, conv3, conv4, conv5, conv6, redir1, redir2;
  ops::AttentionWeights att;
};

struct NetWeights {
  ops::ConvWeights first[3];
  std::vector<MBConvW> l1, l2, l3, l4, depth_l1, depth_l2, depth_l3;
  ops::ConvWeights agg0, agg2, agg5, agg7, agg9;
  HourglassW agg4;
  ops::ConvWeights dres_att0, dres_att3, cls_att0, cls_att2;
  HourglassW dres_att2;
  ops::ConvWeights dres0[3], cls0[4];
  HourglassW dres1;
};

// The names and shapes of every weight the network reads (513 entries, docs/design.md, "Weight names").
ShapeList expected_weights();

// Checks names and shapes (one message listing every problem), folds BN, uploads to the device.
NetWeights load_network(rt::Context& ctx, const WeightMap& weights, const std::string& file);

// Called with (name, tensor) for each intermediate of the fixture README when tracing is on.
using TraceFn = std::function<void(const std::string&, const rt::Tensor&)>;

// The buffer plan of one input size: every slot the forward pass uses, with its shape and the phase
// in which it lives. Slots are shared by tensors whose lifetimes do not overlap (see forward()); the
// feature-extraction scratch (phase 1) is placed inside the memory of the 3D volumes (phase 2), which
// are dead until the features are done.
enum class Phase { Persistent, Features, Volumes };
struct Slot {
  std::string name;
  std::vector<int> shape;
  Phase phase;
  uint64_t bytes() const;
};
using Plan = std::vector<Slot>;
Plan plan(int height, int width, int maxdisp, bool want_probability, bool trace);

// Where each slot goes: its own buffer (parent == -1) or a region of the buffer of slot `parent`.
struct Placement {
  int parent = -1;
  uint64_t offset = 0;
};
std::vector<Placement> pack(const Plan& p, uint64_t align);
// Device bytes of the ops' own scratch (the attention blocks' qkv and head outputs) at this size.
uint64_t scratch_bytes(int height, int width, int maxdisp);
// Device bytes of the packed plan: every buffer allocated, with the features' scratch inside the volumes.
uint64_t plan_bytes(const Plan& p, uint64_t align = 256);

// Device buffers of one input size, allocated once from the plan and reused across calls.
class Workspace {
 public:
  explicit Workspace(rt::Context& ctx) : ctx_(ctx) {}
  // (Re)allocates every slot when the size or options differ from the current ones.
  void prepare(int height, int width, int maxdisp, bool want_probability, bool trace);
  rt::Tensor& at(const std::string& slot);
  void clear() { slots_.clear(); key_.clear(); }

 private:
  rt::Context& ctx_;
  std::string key_;
  std::map<std::string, rt::Tensor> slots_;
};

struct ForwardOutputs {
  rt::Tensor* disparity = nullptr;   // {H,W} of the padded input
  rt::Tensor* depth_norm = nullptr;  // {H,W}
  rt::Tensor* channel_attention = nullptr;  // {32,H/4,W/4}
  rt::Tensor* probability = nullptr;        // {maxdisp,H,W}, only when requested
};

// Per-stage wall times in ms, filled by forward().
using StageTimes = std::map<std::string, double>;

// left, right: normalized {3,H,W}, H and W multiples of 16 (32 in practice: the library pads).
// The workspace must be prepared for this size; its slots "left" and "right" hold the inputs.
ForwardOutputs forward(rt::Context& ctx, const NetWeights& w, Workspace& ws, int maxdisp, bool want_probability,
                       StageTimes* times, const TraceFn& trace = nullptr,
                       std::map<std::string, double>* layer_macs = nullptr);


}  // namespace dvanet::net
