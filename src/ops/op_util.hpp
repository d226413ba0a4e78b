// Helpers shared by the op launchers of src/ops/ (private to the library).
#pragma once
#include <algorithm>
#include <initializer_list>
#include <string>
#include <tuple>
#include <vector>

#include "ops/ops.hpp"
#include "runtime/device_class.hpp"

namespace dvanet::ops {

// The device-class defaults of ctx's device (runtime/device_class.hpp): every default a launcher
// takes where the settings and the tuning leave it open.
inline const rt::ClassDefaults& defaults(const rt::Context& ctx) { return rt::class_defaults(ctx.limits()); }

// `want` fitted to the device: each dimension at most CL_DEVICE_MAX_WORK_ITEM_SIZES, and the largest
// dimension halved until the product is at most CL_DEVICE_MAX_WORK_GROUP_SIZE (kernels guard their
// rounded-up ranges, so any shape is correct; the launch would refuse one that does not fit).
inline std::vector<size_t> fit_local(const rt::Context& ctx, std::vector<size_t> want) {
  const auto& lim = ctx.limits();
  for (size_t i = 0; i < want.size(); ++i)
    if (i < lim.max_work_item_sizes.size()) want[i] = std::max<size_t>(1, std::min(want[i], lim.max_work_item_sizes[i]));
  for (;;) {
    size_t n = 1;
    for (size_t v : want) n *= v;
    if (n <= std::max<size_t>(1, lim.max_work_group)) break;
    *std::max_element(want.begin(), want.end()) /= 2;
  }
  return want;
}

// Work-group size: where the device class takes fixed shapes (CPUs: PoCL compiles one work-group
// function per local size, so a size chosen per global shape would recompile for every layer
// shape), `want` clipped to the device limits; else the driver chooses (empty).
inline std::vector<size_t> local_size(const rt::Context& ctx, std::vector<size_t> want) {
  if (!defaults(ctx).fixed_local) return {};
  return fit_local(ctx, std::move(want));
}
// The work-group of a launch with a shape of its own per class: `fixed` where the class takes fixed
// shapes (as local_size), else `fitted` fitted to the device (x axis first: a warp or wavefront reads
// neighbouring pixels of one row).
inline std::vector<size_t> class_local(const rt::Context& ctx, std::vector<size_t> fixed, std::vector<size_t> fitted) {
  return defaults(ctx).fixed_local ? fit_local(ctx, std::move(fixed)) : fit_local(ctx, std::move(fitted));
}

// The activation's code in cl/common.cl (apply_act, ACT_SWITCH): the kernels' -DACT option or `act`
// argument.
inline int act_code(Act a) {
  switch (a) {
    case Act::None: return 0;
    case Act::ReLU: return 1;
    case Act::LeakyReLU: return 2;
    case Act::SiLU: return 3;
    case Act::Sigmoid: return 4;
  }
  return 0;
}

// The build option of the half-storage kernel variants (cl/common.cl, DV_HALF); "" for float32, so the
// float32 programs keep their options (and their cache entries) unchanged.
inline const char* half_opt(bool half) { return half ? " -DDV_HALF=1" : ""; }
// Whether the weights uploaded now are stored as half (Settings::precision).
inline bool weights_half(const rt::Context& ctx) { return ctx.settings().precision == Precision::FP16; }
// InputError unless every tensor given (null entries skipped) has the storage `half` of the layer.
inline void check_precision(const std::string& where, bool half, std::initializer_list<const rt::Tensor*> ts) {
  for (const rt::Tensor* t : ts)
    if (t && t->half() != half)
      throw InputError(where + ": tensor " + t->shape_str() + " is " + (t->half() ? "fp16" : "fp32") +
                       " but the layer runs " + (half ? "fp16" : "fp32") + " (precision mismatch)");
}

// A device buffer holding `v`.
inline rt::Buffer upload_floats(rt::Context& ctx, const std::vector<float>& v, const std::string& what) {
  rt::Buffer b = ctx.alloc(v.size() * sizeof(float), what);
  ctx.upload(b, v.data(), v.size() * sizeof(float), what);
  return b;
}

// InputError naming `where` unless the weight buffer holds `expect` bytes (or `also`, when not 0):
// weights packed for another plan than the one being run (conv2d, conv3d, deconv3d launchers).
inline void check_weight_bytes(const std::string& where, const rt::Buffer& b, size_t expect, size_t also = 0) {
  if (b.bytes() != expect && (also == 0 || b.bytes() != also))
    throw InputError(where + ": weight buffer has " + std::to_string(b.bytes()) + " bytes, expected " +
                     std::to_string(expect) + " (weights packed for another plan?)");
}

// Sets the geometry and the name of a convolution's weights (conv2d_weights, the 3D upload).
inline void set_geometry(ConvWeights& w, int cin, int cout, int k, int stride, int groups, const std::string& name) {
  std::tie(w.cin, w.cout, w.k, w.stride, w.groups, w.name) = std::tie(cin, cout, k, stride, groups, name);
}

// The 3D convolution machinery of conv3d.cpp, also used by deconv3d.cpp and attention.cpp.
// PyTorch's align_corners=True scale of an upsampling from n_in to n_out samples, computed in float.
inline float ac_scale(int n_in, int n_out) { return n_out > 1 ? float(n_in - 1) / float(n_out - 1) : 0.0f; }

// One axis of an align-corners upsampling from n_in to n_out samples inside a Frame (ops.hpp): the
// frame's scale, the run's output origin in the frame and its first source sample.
struct FrameAxis {
  float scale = 0;
  int origin = 0, first = 0;
};
// frame_len / origin: the frame's length and the run's origin along the axis (frame_len 0: the run's
// own frame). Throws InputError (naming `where`) unless the run lies inside the frame on whole
// source samples.
inline FrameAxis frame_axis(int n_in, int n_out, int frame_len, int origin, const std::string& where) {
  if (frame_len == 0) return {ac_scale(n_in, n_out), 0, 0};
  const int64_t f_in = int64_t(frame_len) * n_in, o_in = int64_t(origin) * n_in;
  if (origin < 0 || origin + n_out > frame_len || f_in % n_out != 0 || o_in % n_out != 0)
    throw InputError(where + ": a run of " + std::to_string(n_out) + " samples at " + std::to_string(origin) +
                     " does not lie on whole source samples of a frame of " + std::to_string(frame_len));
  return {ac_scale(int(f_in / n_out), frame_len), origin, int(o_in / n_out)};
}

namespace detail3d {
struct Conv3dTile {
  int cob = 8;  // output channels per work-item (vector width)
  int xb = 4;   // output x positions per work-item
};
// The direct kernel's tile of a layer with `cout` output channels: the settings' override, else the
// tile of the layer's entry in the per-layer table (`key` = rt::layer_key(); "" = none: the
// attention block's 1x1 convolutions), else the tuning file's global tile, else the device default.
// k3s1: the layer is a 3x3x3 stride-1 convolution (the CPU default is 5 x positions wide there).
Conv3dTile conv3d_tile(const rt::Context& ctx, int cout, bool even_xb, const std::string& key = "", bool k3s1 = false);
// The per-layer table's entry for `key` (rt::find_layer on the context's tuning and device type);
// nullptr when the global path setting is not Auto (it forces its path) or the table has none.
const rt::LayerChoice* layer_choice(const rt::Context& ctx, bool auto_path, const std::string& key);
std::vector<float> conv3d_pack(const std::vector<float>& w, int cout, int cin, int kkk, int cob, bool transposed);
std::vector<float> bias_or_zeros(const std::vector<float>& bias, int cout, const std::string& name);
// Uploads a 3D layer's device weights `dev` (its kernel's layout) and `bias` into `cw` under `name`
// and sets the shape fields (groups 1); returns cw.
ConvWeights upload_weights(rt::Context& ctx, ConvWeights cw, const std::vector<float>& dev, const std::vector<float>& bias,
                           int cin, int cout, int k, int stride, const std::string& name);
// The start of conv3d and deconv3d (`op`): tags the launches that follow with the layer's name and
// checks that `in` is {w.cin,D,H,W}; returns the `where` of the layer's messages ("NAME (OP IN -> OUT)").
std::string begin_layer(rt::Context& ctx, const rt::Tensor& in, const rt::Tensor& out, const ConvWeights& w,
                        const char* op);
// The output checks of conv3d and deconv3d (`op`): out and residual of shape `oshape`, out not `in`.
void check_output(const rt::Tensor& in, const rt::Tensor& out, const rt::Tensor* residual,
                  const std::vector<int>& oshape, const char* op, const std::string& where);
void check_int_range(const rt::Tensor& t, const std::string& where);
std::vector<size_t> conv3d_local(const rt::Context& ctx, size_t nxt, size_t rows);

// The plans of ops/layer_plan.hpp (conv3d_plan.cpp): a conv3d layer's, the direct kernel of a
// layer with `cout` output channels (`key` as for conv3d_tile; the attention's 1x1x1 convolutions
// have none), and deconv3d's.
Conv3dPlan plan_conv3d(const rt::Context& ctx, int cin, int cout, int k, int stride);
DirectPlan plan_direct3d(const rt::Context& ctx, int cout, int k, int stride, const std::string& key);
DirectPlan plan_deconv3d(const rt::Context& ctx, int cin, int cout);
// The direct kernel's build options of plan `p` (-DK -DSTRIDE -DCOB -DXB and the mapping's own).
std::string direct_options(const DirectPlan& p, int k, int stride, bool half);
// Launches the direct kernel of plan `p` (half: in, out, residual and wbuf are half storage).
void conv3d_run(rt::Context& ctx, cl_mem in, int cin, int D, int H, int W, cl_mem out, int cout, int Do, int Ho,
                int Wo, const rt::Buffer& wbuf, const rt::Buffer& bbuf, int k, int stride, Act act, cl_mem residual,
                const std::string& where, const DirectPlan& p, bool half);
// Winograd F(m^3, 3^3) for 3x3x3 stride 1 (conv3d_winograd.cpp). wino_plan: the tile `want` (2 or
// 4) when its work-group block fits the device's local memory, else F(2) whole or, where that does
// not fit either or `chunked` asks for it, F(2) chunked; m 0 when nothing fits (the direct kernel).
WinoPlan wino_plan(const rt::Context& ctx, int cin, int cout, int want, bool chunked);
std::vector<float> wino_transform(const std::vector<float>& w, int cout, int cin, int cob, int m);
// Runs w.plan.wino; false when the compiled kernel allows fewer than 16 work-items (then the
// direct kernel runs the layer).
bool conv3d_wino_run(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
                     const rt::Tensor* residual, const std::string& where);
}  // namespace detail3d

}  // namespace dvanet::ops
