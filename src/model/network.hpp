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

// Every tensor of one forward pass at one input size, one field each (planned once per size by
// Workspace::prepare). Shapes for batch 1: H, W are the padded input size, h = H/4, w = W/4,
// D = maxdisp/4. Lifetimes (the Phase of plan()): [P] persistent, [F] feature-extraction scratch,
// placed inside the memory of the [V] 3D volumes, which are dead until the features are done. Names
// ending in a number give the channel count where several sizes of the same role exist.
struct Activations {
  // [P] inputs and results
  rt::Tensor left, right;   // {3,H,W} the normalized views (Model uploads them)
  rt::Tensor feat_l;        // {128,h,w} features of the left view (l4 output)
  rt::Tensor feat_r;        // {128,h,w} features of the right view
  rt::Tensor fatt;          // {32,h,w} F_att: the depth branch's output (left view)
  rt::Tensor chatt;         // {32,h,w} channel attention A = sigmoid(F_att)
  rt::Tensor disp;          // {H,W} disparity
  rt::Tensor depth;         // {H,W} normalized depth regressed from F_att
  rt::Tensor conf;          // {H,W} confidence of the disparity (written only when requested)
  rt::Tensor prob;          // {maxdisp,H,W} disparity probabilities (planned only when requested)
  rt::Tensor trace_volume_diff;  // {32,D,h,w} the volume before the attention (planned only when tracing)
  // {kSEChannels} the means of every squeeze-excitation block of a run, in the order the blocks run
  // (left view's features, depth branch, right view's features), for tiled inference (TileRun):
  // se_given the whole frame's (Model uploads them), se_share a tile's share of them
  rt::Tensor se_given, se_share;

  // [F] feature extractor, full resolution (first_conv ping-pong)
  rt::Tensor full_a, full_b;  // {32,H,W}
  // [F] half resolution (l1 and l2's expansion)
  rt::Tensor half_a, half_b;  // {32,H/2,W/2} outputs of l1.0, l1.1
  rt::Tensor half_dw;         // {32,H/2,W/2} l1's depthwise-conv output (no expansion, e = 1)
  rt::Tensor half_e192;       // {192,H/2,W/2} l2.0's expansion, before its stride-2 depthwise conv
  // [F] squeeze-excitation scales {C} of an MBConv with C expanded channels: se32 l1; se192 l2 and
  // depth_l3; se384 l3.0, depth_l1 and depth_l2; se768 l3.1 and l4
  rt::Tensor se32, se192, se384, se768;
  // [F] quarter resolution: MBConv expansion (q_e) and depthwise (q_dw) outputs, by channel count,
  // shared by the blocks of that width (as the se* above)
  rt::Tensor q_e192, q_dw192;  // {192,h,w} (q_dw192 is also l2.0's stride-2 depthwise output)
  rt::Tensor q_e384, q_dw384;  // {384,h,w}
  rt::Tensor q_e768, q_dw768;  // {768,h,w}
  rt::Tensor fe_l2;            // {64,h,w} l2 output (input of l3 and of the depth branch)
  rt::Tensor q_a, q_b;         // {128,h,w} l3 / l4 ping-pong
  rt::Tensor d_a, d_b;         // {64,h,w} depth branch: depth_l1.0, depth_l1.1 outputs
  rt::Tensor d_c, d_d;         // {32,h,w} depth branch: depth_l2.0, depth_l3.0 outputs
  // [F] the 1x1 convolutions' packed input (CPUs, src/ops/conv2d.cpp), lent to the context as its
  // scratch "conv2d.packed_input": {768, h*w rounded up to 64} floats (or {32, (H/2)*(W/2) rounded})
  rt::Tensor pack;

  // [V] 3D part: three full-size volumes serve it all
  rt::Tensor vA, vB;  // {32,D,h,w} ping-pong volumes (first vA = the attended difference volume)
  rt::Tensor cagg;    // {32,D,h,w} C_agg (volume_agg output), then in place C_tda
  // [V] hourglass scratch (every hourglass uses the same)
  rt::Tensor hg_c1;   // {64,D/2,h/2,w/2} conv1, later redir2(conv2)
  rt::Tensor hg_c2;   // {64,D/2,h/2,w/2} conv2
  rt::Tensor hg_c5;   // {64,D/2,h/2,w/2} ReLU(conv5(attention) + redir2(conv2))
  rt::Tensor hg_c3;   // {128,D/4,h/4,w/4} conv3
  rt::Tensor hg_c4;   // {128,D/4,h/4,w/4} conv4
  rt::Tensor hg_a;    // {128,D/4,h/4,w/4} attention block output (replaces conv4)
  // [V] logits
  rt::Tensor att;     // {1,D,h,w} disparity attention logits (classif_att_dis)
  rt::Tensor logits;  // {1,D,h,w} cost logits (classif0)
};

// The buffer plan of one input size: every tensor of Activations the forward pass uses, with its
// shape and phase. The feature-extraction scratch (Phase::Features) is placed inside the memory of
// the 3D volumes (Phase::Volumes). With `half` (Precision::FP16) the volumes, the logits and the
// traced difference volume are half tensors; the rest stays float32.
enum class Phase { Persistent, Features, Volumes };
struct Slot {
  std::string name;  // the field's name
  std::vector<int> shape;
  Phase phase;
  rt::Tensor Activations::*field;
  rt::DType dtype = rt::DType::F32;
  // Features only: slots of the same overlay group (> 0) are never live at the same time (the
  // MBConv expansion outputs: group 1; the depthwise outputs: group 2; first_conv's ping-pong belongs
  // to one each) and share one region, as large as the group's largest slot.
  int overlay = 0;
  uint64_t bytes() const;
};
using Plan = std::vector<Slot>;
// features_only: the slots of a TileRun::features_only run alone (no volumes, no 3D outputs).
Plan plan(int height, int width, int maxdisp, bool want_probability, bool trace, bool half = false,
          bool features_only = false);

// Where each slot goes: its own buffer (parent == -1) or a region of the buffer of slot `parent`.
struct Placement {
  int parent = -1;
  uint64_t offset = 0;
};
std::vector<Placement> pack(const Plan& p, uint64_t align);
// Device bytes of the ops' own scratch (the attention blocks' qkv and head outputs) at this size.
uint64_t scratch_bytes(int height, int width, int maxdisp, bool half = false);
// Device bytes of the packed plan: every buffer allocated, with the features' scratch inside the volumes.
uint64_t plan_bytes(const Plan& p, uint64_t align = 256);

// The device buffers of one input size, allocated once from the plan and reused across calls.
class Workspace {
 public:
  explicit Workspace(rt::Context& ctx) : ctx_(ctx) {}
  ~Workspace() { clear(); }
  Workspace(const Workspace&) = delete;
  Workspace& operator=(const Workspace&) = delete;
  // (Re)allocates every slot when the size or options differ from the current ones.
  void prepare(int height, int width, int maxdisp, bool want_probability, bool trace, bool features_only = false);
  Activations& acts() { return acts_; }
  // A planned tensor by its field name ("left", "disp"); throws DeviceError when it is not planned.
  rt::Tensor& at(const std::string& slot);
  void clear();

 private:
  rt::Context& ctx_;
  std::string key_;
  Plan plan_;
  Activations acts_;
};

struct ForwardOutputs {
  rt::Tensor* disparity = nullptr;   // {H,W} of the padded input
  rt::Tensor* depth_norm = nullptr;  // {H,W}
  rt::Tensor* channel_attention = nullptr;  // {32,H/4,W/4}
  rt::Tensor* probability = nullptr;        // {maxdisp,H,W}, only when requested
  rt::Tensor* confidence = nullptr;         // {H,W}, only when requested
};

// The channels of all squeeze-excitation blocks of one run (Activations::se_given): the features
// of each view 32 + 32 + 192 + 384 + 3 x 768, the depth branch 3 x 384 + 2 x 192.
constexpr int kSEChannels = 2 * 2944 + 1536;

// How a run that is one tile of tiled inference differs from a whole-frame run (src/model/tiling.cpp,
// "Exact tiles"); the default is a whole-frame run.
struct TileRun {
  ops::Frame frame;           // the tile's place in the whole padded frame (the regressions sample there)
  bool given_means = false;   // the SE blocks take the whole frame's means from se_given
  bool share = false;         // the SE blocks write the tile's share of the means to se_share ...
  int y0 = 0, y1 = 0, x0 = 0, x1 = 0;  // ... over this window of the tile (padded pixels, multiples of 16)
  bool features_only = false;  // stop after the feature extraction (the means' pre-pass)
};

// Per-stage wall times in ms, filled by forward().
using StageTimes = std::map<std::string, double>;

// left, right: normalized {3,H,W}, H and W multiples of 16 (32 in practice: the library pads).
// The workspace must be prepared for this size; its tensors left and right hold the inputs.
ForwardOutputs forward(rt::Context& ctx, const NetWeights& w, Workspace& ws, int maxdisp, bool want_probability,
                       StageTimes* times, const TraceFn& trace = nullptr,
                       std::map<std::string, double>* layer_macs = nullptr, bool want_confidence = false,
                       std::map<std::string, LayerCost>* layer_cost = nullptr, const TileRun* tile = nullptr);

// One hourglass of the network alone, for its fixture test: `which` is "volume_agg.4",
// "dres_att_dis.2" or "dres1"; x is {32, maxdisp/4, H/4, W/4} of a workspace prepared for H x W at
// maxdisp. The input goes into the volume slot vA, the output is vB (returned); `trace` receives
// the attention block's output as "attention".
rt::Tensor& hourglass_forward(rt::Context& ctx, const NetWeights& w, Workspace& ws, const std::string& which,
                              const TraceFn& trace = nullptr);

}  // namespace dvanet::net
