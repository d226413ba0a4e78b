// Host launchers of the network's operators. One op = one cl/<op>.cl + one src/ops/<op>.cpp.
// Tensors are float32, batch 1, C order: 2D {C,H,W}, 3D {C,D,H,W}. Callers allocate outputs with the
// right shape (so buffers can be planned and reused); launchers check shapes and throw InputError
// naming the layer and the shapes on a mismatch. Launchers only enqueue; they never call finish.
// Each launcher sets the context's profiling tag (rt::Context::set_tag) to its layer name: the
// weights' name, the `name` argument, or the op's name for the weightless ops without one
// (depth_regression, diff_volume), so kernel times are recorded per layer.
#pragma once
#include <string>
#include <vector>

#include "ops/layer_plan.hpp"
#include "runtime/context.hpp"

namespace dvanet::ops {

enum class Act { None, ReLU, LeakyReLU, SiLU, Sigmoid };  // LeakyReLU slope 0.01

// Output size of a convolution with padding (k-1)/2.
inline int conv_out(int n, int k, int stride) { return (n + 2 * ((k - 1) / 2) - k) / stride + 1; }

// Convolution weights on the device with BatchNorm already folded in. Uploaded from PyTorch layouts:
// conv2d [cout, cin/groups, k, k]; conv3d [cout, cin, k, k, k]; deconv3d [cin, cout, 3, 3, 3].
// The device layout is private to each op.
struct ConvWeights {
  rt::Buffer weight;
  rt::Buffer bias;  // cout floats (zeros when the layer has none)
  int cin = 0, cout = 0, k = 1, stride = 1, groups = 1;
  std::string name;  // layer name, for errors and profiling
  // conv3d k3 s1 on the Winograd route only: U = G g G^T of F(m^3, 3^3), m = plan.wino.m (2 or 4),
  // [(m+2)^3][cout/plan.wino.cob][cin][plan.wino.cob] (src/ops/conv3d_winograd.cpp); else empty.
  rt::Buffer wino;
  // The plan the weights were packed for and the launchers execute (ops/layer_plan.hpp): plan for
  // the 3D layers, plan2d for conv2d.
  Conv3dPlan plan;
  Conv2dPlan plan2d;
  // 3D layers: weight and wino stored as half (uploaded while Settings::precision was FP16; the bias
  // stays float); such a layer takes half tensors only, and a float32 layer float32 ones.
  bool half = false;
};

// Folds eval-mode BatchNorm (eps 1e-5) into conv weights (PyTorch layout, output channel = dim
// `out_axis`, 0 for conv, 1 for deconv) and a bias. Computed in double, rounded once to float.
void fold_batchnorm(std::vector<float>& w, std::vector<float>& bias, int out_axis, const std::vector<int64_t>& wshape,
                    const std::vector<float>& gamma, const std::vector<float>& beta, const std::vector<float>& mean,
                    const std::vector<float>& var);

// ---- 2D ----
ConvWeights conv2d_weights(rt::Context& ctx, const std::vector<float>& w, const std::vector<float>& bias, int cout,
                           int cin, int k, int stride, int groups, const std::string& name);
// out = act(conv(in * in_scale) + bias + residual): the residual is added BEFORE the activation (the 3D
// hourglass needs act(conv + bias + residual); MBConv's project conv uses Act::None, where both orders
// agree). in_scale: {cin} per-input-channel factors (SE), residual: same shape as out; both optional.
// Dense, depthwise (groups == cin == cout) and 1x1; odd k, stride 1 or 2. Runs w.plan2d, resolved at
// upload: path ctx.settings().ops.conv2d_path (Auto: the per-layer table's entry, else direct) or
// CLBlast (im2col + CLBlast SGEMM; depthwise stays direct), the register tile and dense variant.
void conv2d(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
            const rt::Tensor* residual = nullptr, const rt::Tensor* in_scale = nullptr);

struct SEWeights {
  rt::Buffer w1, b1, w2, b2;  // fc1 [sq, c], fc2 [c, sq]
  int c = 0, sq = 0;
  std::string name;
};
SEWeights se_weights(rt::Context& ctx, const std::vector<float>& w1, const std::vector<float>& b1,
                     const std::vector<float>& w2, const std::vector<float>& b2, int c, int sq, const std::string& name);
// Squeeze-excitation inside a tile of tiled inference (src/model/tiling.cpp, "Exact tiles"): the
// means of the whole frame instead of the tile's own, and the tile's share of them. `given` (when not
// null): the means are given[offset, offset + C) (the whole frame's), not computed from `in`. `share`
// (when not null): share[offset + c] = sum of in(c, .) over rows [y0, y1) and columns [x0, x1) of
// the plane, divided by `count` (the whole frame's pixels at in's resolution), so that the shares of
// tiles whose windows partition the frame add up to its means. Both buffers hold floats.
struct SEFrame {
  const rt::Tensor* given = nullptr;
  rt::Tensor* share = nullptr;
  int offset = 0, y0 = 0, y1 = 0, x0 = 0, x1 = 0;
  double count = 1;
};
// scale{C} = sigmoid(fc2(SiLU(fc1(mean_hw(in))))); `frame` as above (null: a whole-frame run).
void squeeze_excite(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& scale, const SEWeights& w,
                    const SEFrame* frame = nullptr);

// Where a run's output lies in a larger frame (a tile of tiled inference): the frame's size and the
// run's origin in it, in output pixels, each a multiple of output / input size of the upsampling.
// The regressions' align-corners upsampling then samples where the frame's own does (its scale,
// its positions), so a tile reproduces the frame's values away from its margin. The default (height
// 0): the run is its own frame.
struct Frame {
  int height = 0, width = 0, y0 = 0, x0 = 0;
};

// out = act(in), elementwise (same shape).
void activation(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, Act act, const std::string& name);
// Bilinear, align_corners=True: {C,h,w} -> {C,H,W}. Not called by the network, which runs the fused
// depth_regression below; kept as the op that checks the shared interpolation code of
// cl/upsample2d.cl (tap/sample) alone against PyTorch's upsample (tests/test_upsample2d.cpp).
void upsample_bilinear(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const std::string& name);
// Normalized depth: Z(y,x) = sum_c softmax_c(up(F))(c,y,x) * c/(C-1), up = bilinear align_corners
// {C,h,w} -> {H,W}; out shape {H,W}.
void depth_regression(rt::Context& ctx, const rt::Tensor& fatt, rt::Tensor& out, const Frame& frame = {});

// Group-wise difference volume: V(g,d,y,x) = mean_{c in g}(FL(c,y,x) - FR(c,y,x-d)) for x >= d, 0
// otherwise; then V *= att(g,y,x) when att is given ({G,h,w}). FL, FR {C,h,w}; out {G,D,h,w}.
void diff_volume(rt::Context& ctx, const rt::Tensor& fl, const rt::Tensor& fr, const rt::Tensor* att,
                 rt::Tensor& out);

// ---- 3D ----
// Uploads a conv3d layer packed for its plan (ops/layer_plan.hpp), resolved here from the context's
// settings, tuning and device class: the route (ctx.settings().ops.conv3d_path; Auto: the per-layer
// table's entry, else Winograd F(m^3, 3^3) for k3 stride 1 with at least 16 output channels where the
// device's local memory holds a tile block, else the register-tiled direct kernel; Direct, Winograd
// (k3 s1 layers; others direct) or CLBlast (im2col3d + CLBlast SGEMM) force one), the direct tile and
// mapping, the Winograd tile and chunks.
ConvWeights conv3d_weights(rt::Context& ctx, const std::vector<float>& w, const std::vector<float>& bias, int cout,
                           int cin, int k, int stride, const std::string& name);
// out = act(conv3d(in) + bias [+ residual]); k 1 (pad 0) or 3 (pad 1), stride 1 or 2; runs w.plan.
// Returns the Winograd tile m the layer ran with, 0 for the direct and CLBlast routes (the cost
// report reads it).
int conv3d(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
            const rt::Tensor* residual = nullptr);
// deconv3d's plan: its one kernel (rows mapping), the tile of plan_deconv3d (conv3d_plan.cpp).
ConvWeights deconv3d_weights(rt::Context& ctx, const std::vector<float>& w, const std::vector<float>& bias, int cin,
                             int cout, const std::string& name);
// ConvTranspose3d k3 s2 p1 output_padding 1: {cin,D,H,W} -> {cout,2D,2H,2W};
// out = act(deconv(in) + bias [+ residual]); residual may be `out` itself (in-place accumulate).
void deconv3d(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
              const rt::Tensor* residual = nullptr);

struct AttentionWeights {
  rt::Buffer qkv_w, qkv_b;      // [3C, C], [3C]
  rt::Buffer final_w, final_b;  // [C, C], [C]
  int c = 128, heads = 16;
  std::string name;
  bool half = false;  // qkv_w, final_w stored as half (as ConvWeights::half)
  DirectPlan qkv_plan, final_plan;  // the two 1x1x1 convolutions' direct kernels (ops/layer_plan.hpp)
};
AttentionWeights attention_weights(rt::Context& ctx, const std::vector<float>& qkv_w, const std::vector<float>& qkv_b,
                                   const std::vector<float>& final_w, const std::vector<float>& final_b, int c,
                                   const std::string& name);
// Windowed (4x4x4) multi-head attention of docs/design.md, "Windowed attention" (mask rules included), then final1x1.
// in, out {C,D,H,W}; D divisible by 4.
void attention_block(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const AttentionWeights& w);

// out(c,d,y,x) = in(c,d,y,x) * softmax_d(att)(d,y,x); in {C,D,h,w}, att {1,D,h,w}.
void softmax_d_multiply(rt::Context& ctx, const rt::Tensor& in, const rt::Tensor& att, rt::Tensor& out,
                        const std::string& name);
// Trilinear, align_corners=True: {C,d,h,w} -> {C,D,H,W}. Not called by the network, which runs the
// fused disparity_regression below; kept as the op that checks the interpolation rule of
// cl/regression.cl alone against PyTorch's upsample (tests/test_regression.cpp).
void upsample_trilinear(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const std::string& name);
// Disparity regression: logits {1,D,h,w} -> trilinear (align_corners) to {maxdisp,H,W} -> softmax over
// disparity -> disp{H,W} = sum_d d * P(d). prob {maxdisp,H,W} is written when given; conf {H,W},
// when given, gets the confidence sum of P(d) over the integer d with |d - disp| <= 2, in [0,1].
void disparity_regression(rt::Context& ctx, const rt::Tensor& logits, int maxdisp, rt::Tensor& disp,
                          rt::Tensor* prob = nullptr, const std::string& name = "regression",
                          rt::Tensor* conf = nullptr, const Frame& frame = {});

}  // namespace dvanet::ops
