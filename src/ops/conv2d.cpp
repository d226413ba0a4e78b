// 2D convolution: direct OpenCL kernels (cl/conv2d_dense.cl,
// cl/conv2d_pointwise.cl, cl/conv2d_depthwise.cl) and an im2col + CLBlast SGEMM path (cl/im2col2d.cl).
//
// Path selection, at upload (the layer's plan, ops/layer_plan.hpp: plan_conv2d below): OpSettings::conv2d_path
// (ModelOptions::conv2d_path, DVANET_CONV2D=auto|direct|clblast); Auto (default) takes the layer's entry of
// the per-layer table (conv_path()). Depthwise convolutions always use the direct kernel.
// Temporaries: the CLBlast path allocates an im2col buffer of at most 64 MB per call; the pointwise
// kernel on CPUs allocates a repacked copy of its input (input size, rounded up to the tile).
// Register tiles: OpSettings::conv2d_vw/xv (DVANET_CONV2D_VEC="VW,XV") override the pixels-per-vector
// and vectors-per-work-item of the direct kernels (VW 1, 4 or 8), e.g. to run the GPU variant (VW=1)
// on a CPU in tests. The output-channel tile (COUT_T) is fixed per kernel type because it defines
// the weight layout.
#include <clblast.h>

#include <algorithm>
#include <string>

#include "ops/op_util.hpp"

namespace dvanet::ops {
namespace {

constexpr int kDenseCoutTile = 8;      // conv2d_dense: output channels per work-item
constexpr int kPointwiseCoutTile = 6;  // conv2d_pointwise
constexpr size_t kIm2colMaxBytes = size_t(64) << 20;

int ceil_div(int a, int b) { return (a + b - 1) / b; }

bool is_depthwise(int cin, int cout, int groups) { return groups != 1 && groups == cin && groups == cout; }
bool is_pointwise(int k, int stride, int groups) { return k == 1 && stride == 1 && groups == 1; }
int cout_tile(int k, int stride, int groups) {
  return is_pointwise(k, stride, groups) ? kPointwiseCoutTile : kDenseCoutTile;
}

struct VecTile {
  int vw, xv;
};

// Pixels per vector (VW) and vectors per work-item (XV). CPUs: explicit 8-wide vectors; GPUs: scalar
// lanes, several pixels per work-item. Depthwise on Intel's CPU runtime: 4 vectors per work-item
// (op_layers --conv2d 768:768:3:1:64:128:768, AMD EPYC, 2 cores, 3 alternated rounds: 5.2-9.8 ms
// against 9.8-13.8 with one; 192:192:3:2:128:256:192 2.7-3.5 vs 4.3-6.7); PoCL keeps one (8.1-12.7 vs
// 9.0-15.8 ms with 4, within its drift).
VecTile vec_tile(const rt::Context& ctx, bool pointwise, bool depthwise) {
  const rt::ClassDefaults& d = defaults(ctx);
  VecTile t = depthwise ? VecTile{d.dw_vw, d.dw_xv} : pointwise ? VecTile{d.pw_vw, d.pw_xv} : VecTile{d.dense_vw, d.dense_xv};
  // Autotuned for this device (apps/dvanet_tune); depthwise keeps its default.
  const auto& tu = ctx.tuning();
  if (pointwise && tu.conv2d_pw_vw) t = {tu.conv2d_pw_vw, tu.conv2d_pw_xv};
  if (!pointwise && !depthwise && tu.conv2d_dense_vw) t = {tu.conv2d_dense_vw, tu.conv2d_dense_xv};
  const auto& ops = ctx.settings().ops;
  if (ops.conv2d_vw) t = {ops.conv2d_vw, ops.conv2d_xv};  // the settings' override
  return t;
}

// The dense kernel's channel-vector variant (cl/conv2d_dense.cl, -DCHV=1): OpSettings::conv2d_dense_map
// (DVANET_CONV2D_DENSE), by default on CPUs unless the settings or a tuning file set the dense
// kernel's (VW, XV), which select the pixel-vector variant.
// kChvPixels output pixels per work-item: 8 accumulators (AVX2 has 16 registers; 12 pixels spill the
// broadcast inputs the compiler keeps across taps: PoCL, AMD EPYC, 32->32 k7 36 vs 62 GFLOP/CPU-s).
constexpr int kChvPixels = 8;
bool dense_chv(const rt::Context& ctx) {
  const rt::DenseMap m = ctx.settings().ops.conv2d_dense_map;
  if (m != rt::DenseMap::Auto) return m == rt::DenseMap::Channels;
  return defaults(ctx).conv2d_dense_channels && !ctx.tuning().conv2d_dense_vw && !ctx.settings().ops.conv2d_vw;
}

// Work-group of a launch: on CPUs the fixed shape `cpu` (see local_size); on GPUs `gpu`, fitted to the
// device's limits (fit_local), with the x axis (adjacent pixels or pixel tiles) first, so that a warp
// or wavefront reads neighbouring pixels of one row.
std::vector<size_t> conv_local(const rt::Context& ctx, std::vector<size_t> cpu, std::vector<size_t> gpu) {
  return class_local(ctx, std::move(cpu), std::move(gpu));
}

// Measured on PoCL 3.1 (AMD EPYC Zen 1, 2 cores, shared), GFLOP per CPU-second, direct vs im2col +
// CLBlast 1.5.3 (untuned for PoCL): 32->32 k7 at 128x256 31 vs 2.7; 128->768 1x1 at 32x64 32 vs 3.6;
// 768->128 1x1 at 32x64 28 vs 3.9. Direct is the default everywhere (Conv2dPath's default); on GPUs
// CLBlast has not been measured against the VW=1 direct kernels.
// Auto (the default setting): the layer's entry in the device's per-layer table (tuning file of
// dvanet_tune, else the built-in table of the device type, runtime/tuning.cpp), direct without one.
Conv2dPath conv_path(const rt::Context& ctx, int cin, int cout, int k, int stride) {
  const Conv2dPath p = ctx.settings().ops.conv2d_path;
  if (p != Conv2dPath::Auto) return p;
  const rt::LayerChoice* c =
      rt::find_layer(ctx.tuning(), defaults(ctx).cpu_layer_table, rt::layer_key("conv2d", cin, cout, k, stride));
  return c && c->path == rt::LayerPath::CLBlast ? Conv2dPath::CLBlast : Conv2dPath::Direct;
}

// The plan of a conv2d layer (ops/layer_plan.hpp), resolved once at upload.
Conv2dPlan plan_conv2d(const rt::Context& ctx, int cin, int cout, int k, int stride, int groups) {
  Conv2dPlan p;
  const bool dw = is_depthwise(cin, cout, groups), pw = is_pointwise(k, stride, groups);
  p.kernel = dw ? Conv2dKernel::Depthwise : pw ? Conv2dKernel::Pointwise : Conv2dKernel::Dense;
  if (!dw && conv_path(ctx, cin, cout, k, stride) == Conv2dPath::CLBlast) {
    p.kernel = Conv2dKernel::CLBlast;
    p.gemm_copy = true;
  }
  p.cout_tile = cout_tile(k, stride, groups);
  const VecTile vt = vec_tile(ctx, pw, dw);
  p.vw = vt.vw;
  p.xv = vt.xv;
  p.chv = p.kernel == Conv2dKernel::Dense && dense_chv(ctx);
  return p;
}

// Offset (in floats) of the [cout][cin/groups*k*k] GEMM copy of the weights inside the weight buffer.
size_t gemm_offset(const ConvWeights& w) {
  const int ct = w.plan2d.cout_tile;
  return size_t(ceil_div(w.cout, ct)) * ct * w.cin * w.k * w.k;
}

std::string layer_where(const ConvWeights& w, const rt::Tensor& in, const rt::Tensor& out) {
  return "conv2d '" + w.name + "' (" + std::to_string(w.cin) + "->" + std::to_string(w.cout) + " k" +
         std::to_string(w.k) + " s" + std::to_string(w.stride) + " g" + std::to_string(w.groups) + ", in " +
         in.shape_str() + ", out " + out.shape_str() + ")";
}

void conv2d_clblast(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
                    const rt::Tensor* residual, const rt::Tensor* in_scale, const std::string& where) {
  const int H = in.dim(1), W = in.dim(2), Ho = out.dim(1), Wo = out.dim(2);
  const int P = Ho * Wo;
  const int rows = w.cin * w.k * w.k;  // GEMM K
  const size_t a_off = gemm_offset(w);
  check_weight_bytes(where, w.weight, (a_off + size_t(w.cout) * rows) * sizeof(float));

  // One build holds both helper kernels of this layer configuration.
  const std::string opts = "-DK=" + std::to_string(w.k) + " -DSTRIDE=" + std::to_string(w.stride) +
                           " -DHAS_SCALE=" + std::to_string(in_scale ? 1 : 0) + " -DACT=" + std::to_string(act_code(act)) +
                           " -DHAS_RESIDUAL=" + std::to_string(residual ? 1 : 0);
  auto gemm = [&](cl_mem b, size_t b_off, size_t ldb, size_t n, size_t c_off) {
    const std::string mnk = "M=" + std::to_string(w.cout) + " N=" + std::to_string(n) + " K=" + std::to_string(rows);
    if (!ctx.external_launch("clblast", "Gemm", mnk, where + " gemm")) return;
    cl_event ev = nullptr;
    const auto st = clblast::Gemm<float>(clblast::Layout::kRowMajor, clblast::Transpose::kNo, clblast::Transpose::kNo,
                                         size_t(w.cout), n, size_t(rows), 1.0f, w.weight.get(), a_off, size_t(rows),
                                         b, b_off, ldb, 0.0f, out.mem(), c_off, size_t(P), ctx.queue_ptr(),
                                         ctx.profiling() ? &ev : nullptr);
    if (st != clblast::StatusCode::kSuccess)
      throw ClError("clblast::Gemm", int(st),
                    where + " [M=" + std::to_string(w.cout) + " N=" + std::to_string(n) + " K=" + std::to_string(rows) +
                        "]");
    if (ev) ctx.record_event(ev);
  };

  if (w.k == 1 && w.stride == 1 && !in_scale) {
    gemm(in.mem(), 0, size_t(P), size_t(P), 0);  // the input already is the [cin][P] matrix
  } else {
    // im2col in chunks of output pixels (whole output rows when one fits) so that the column
    // buffer never exceeds 64 MB (nor the device's max allocation).
    const size_t max_bytes = std::min<size_t>(kIm2colMaxBytes, ctx.limits().max_alloc);
    const size_t col_bytes_per_px = size_t(rows) * sizeof(float);
    size_t chunk = std::max<size_t>(1, max_bytes / col_bytes_per_px);
    if (chunk >= size_t(P))
      chunk = size_t(P);
    else if (chunk >= size_t(Wo))
      chunk = chunk / size_t(Wo) * size_t(Wo);
    const rt::Buffer& col = ctx.scratch("conv2d.im2col", chunk * col_bytes_per_px);  // allocated once
    cl_kernel k = ctx.kernel("im2col2d", "im2col", opts);
    for (size_t q0 = 0; q0 < size_t(P); q0 += chunk) {
      const int n = int(std::min(chunk, size_t(P) - q0));
      rt::set_args(k, where.c_str(), in, in_scale ? in_scale->buf : w.bias, col, w.cin, H, W, Wo, int(q0), n);
      ctx.launch(k, {size_t(n), size_t(rows)}, conv_local(ctx, {16, 4}, {64, 1}), where + " im2col");
      gemm(col.get(), 0, size_t(n), size_t(n), q0);
    }
  }
  cl_kernel k = ctx.kernel("im2col2d", "bias_act", opts);
  rt::set_args(k, where.c_str(), out, w.bias, residual ? residual->buf : w.bias, P, w.cout);
  ctx.launch(k, {size_t(P), size_t(w.cout)}, conv_local(ctx, {16, 4}, {64, 1}), where + " bias_act");
}

}  // namespace

ConvWeights conv2d_weights(rt::Context& ctx, const std::vector<float>& w, const std::vector<float>& bias, int cout,
                           int cin, int k, int stride, int groups, const std::string& name) {
  const std::string where = "conv2d weights '" + name + "'";
  if (cout <= 0 || cin <= 0 || k <= 0 || k % 2 == 0 || (stride != 1 && stride != 2) || groups <= 0)
    throw InputError(where + ": unsupported geometry cout " + std::to_string(cout) + ", cin " + std::to_string(cin) +
                     ", k " + std::to_string(k) + " (odd), stride " + std::to_string(stride) + " (1 or 2), groups " +
                     std::to_string(groups));
  if (groups != 1 && !is_depthwise(cin, cout, groups))
    throw InputError(where + ": groups " + std::to_string(groups) + " with cin " + std::to_string(cin) + ", cout " +
                     std::to_string(cout) + " (only dense or depthwise convolutions are supported)");
  const int cig = cin / groups;
  const size_t kk = size_t(k) * k;
  if (w.size() != size_t(cout) * cig * kk)
    throw InputError(where + ": " + std::to_string(w.size()) + " weights, expected " + std::to_string(cout) + "x" +
                     std::to_string(cig) + "x" + std::to_string(k) + "x" + std::to_string(k));
  if (!bias.empty() && bias.size() != size_t(cout))
    throw InputError(where + ": " + std::to_string(bias.size()) + " biases, expected " + std::to_string(cout));

  ConvWeights cw;
  set_geometry(cw, cin, cout, k, stride, groups, name);
  cw.plan2d = plan_conv2d(ctx, cin, cout, k, stride, groups);
  std::vector<float> dev, b;
  if (cw.plan2d.kernel == Conv2dKernel::Depthwise) {
    dev = w;  // [C][k][k]
    b.assign(size_t(cout), 0.0f);
  } else {
    const int ct = cw.plan2d.cout_tile;
    const int nblk = ceil_div(cout, ct);
    // [nblk][cin][k][k][ct], followed on the CLBlast path by the PyTorch [cout][cin*k*k] copy.
    const size_t packed = size_t(nblk) * ct * cin * kk;
    dev.assign(packed + (cw.plan2d.gemm_copy ? w.size() : 0), 0.0f);
    for (int co = 0; co < cout; ++co)
      for (int ci = 0; ci < cin; ++ci)
        for (size_t t = 0; t < kk; ++t)
          dev[((size_t(co / ct) * cin + ci) * kk + t) * ct + co % ct] = w[(size_t(co) * cin + ci) * kk + t];
    if (cw.plan2d.gemm_copy) std::copy(w.begin(), w.end(), dev.begin() + packed);
    b.assign(size_t(nblk) * ct, 0.0f);
  }
  if (!bias.empty()) std::copy(bias.begin(), bias.end(), b.begin());
  cw.weight = upload_floats(ctx, dev, where);
  cw.bias = upload_floats(ctx, b, where + " bias");
  return cw;
}

void conv2d(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
            const rt::Tensor* residual, const rt::Tensor* in_scale) {
  ctx.set_tag(w.name);
  const std::string where = layer_where(w, in, out);
  if (in.shape.size() != 3 || in.dim(0) != w.cin)
    throw InputError(where + ": input must be {" + std::to_string(w.cin) + ",H,W}");
  const int H = in.dim(1), W = in.dim(2);
  const int Ho = conv_out(H, w.k, w.stride), Wo = conv_out(W, w.k, w.stride);
  if (Ho <= 0 || Wo <= 0) throw InputError(where + ": input too small");
  if (out.shape != std::vector<int>{w.cout, Ho, Wo})
    throw InputError(where + ": output must be " + rt::shape_str({w.cout, Ho, Wo}));
  if (residual && residual->shape != out.shape)
    throw InputError(where + ": residual " + residual->shape_str() + " must have the output's shape");
  if (in_scale && in_scale->numel() != size_t(w.cin))
    throw InputError(where + ": in_scale " + in_scale->shape_str() + " must hold " + std::to_string(w.cin) + " values");
  if (!w.weight || !w.bias) throw InputError(where + ": weights not uploaded");
  if (out.mem() == in.mem() || (residual && residual->mem() == out.mem()))
    throw InputError(where + ": the output must not alias the input or the residual");
  if (in.numel() > size_t(0x7fffffff) || out.numel() > size_t(0x7fffffff))
    throw InputError(where + ": tensor too large for 32-bit indexing");

  const Conv2dPlan& p = w.plan2d;
  if (p.kernel == Conv2dKernel::CLBlast) {
    conv2d_clblast(ctx, in, out, w, act, residual, in_scale, where);
    return;
  }
  const bool dw = p.kernel == Conv2dKernel::Depthwise, pw = p.kernel == Conv2dKernel::Pointwise;
  const int tile = p.vw * p.xv;
  std::string opts = "-DK=" + std::to_string(w.k) + " -DSTRIDE=" + std::to_string(w.stride) +
                     " -DVW=" + std::to_string(p.vw) + " -DXV=" + std::to_string(p.xv) +
                     " -DACT=" + std::to_string(act_code(act)) + " -DHAS_RESIDUAL=" + std::to_string(residual ? 1 : 0) +
                     " -DHAS_SCALE=" + std::to_string(in_scale ? 1 : 0) +
                     (dw ? std::string() : " -DCOUT_T=" + std::to_string(p.cout_tile));
  // Unused buffer arguments get a valid buffer the kernel never reads.
  const rt::Buffer& res_buf = residual ? residual->buf : w.bias;
  const rt::Buffer& scale_buf = in_scale ? in_scale->buf : w.bias;
  if (dw) {
    cl_kernel k = ctx.kernel("conv2d_depthwise", "conv2d_depthwise", opts);
    rt::set_args(k, where.c_str(), in, w.weight, w.bias, res_buf, scale_buf, out, w.cin, H, W, Ho, Wo);
    ctx.launch(k, {size_t(ceil_div(Wo, tile)), size_t(Ho), size_t(w.cout)}, conv_local(ctx, {4, 4, 1}, {32, 2, 1}),
               where);
  } else if (pw) {
    // Vector (CPU) tiles read a repacked copy of the input (see cl/conv2d_pointwise.cl); scalar (GPU) tiles
    // read the tensor directly.
    const bool packed = p.vw > 1;
    opts += packed ? " -DPACKED=1" : " -DPACKED=0";
    const int P = H * W;
    const rt::Buffer* pk = nullptr;
    if (packed) {
      const size_t ntiles = size_t(ceil_div(P, tile));
      // The context's scratch: allocated on the first call, reused by every 1x1 layer after it.
      pk = &ctx.scratch("conv2d.packed_input", ntiles * tile * w.cin * sizeof(float));
      cl_kernel kp = ctx.kernel("conv2d_pointwise", "pack_pixels", opts);
      rt::set_args(kp, where.c_str(), in, scale_buf, *pk, w.cin, P);
      ctx.launch(kp, {ntiles * tile, size_t(w.cin)}, conv_local(ctx, {16, 4}, {64, 1}), where + " pack");
    }
    cl_kernel k = ctx.kernel("conv2d_pointwise", "conv2d_pointwise", opts);
    if (packed)
      rt::set_args(k, where.c_str(), *pk, w.weight, w.bias, res_buf, scale_buf, out, w.cin, P, w.cout);
    else
      rt::set_args(k, where.c_str(), in, w.weight, w.bias, res_buf, scale_buf, out, w.cin, P, w.cout);
    ctx.launch(k, {size_t(ceil_div(P, tile)), size_t(ceil_div(w.cout, p.cout_tile))},
               conv_local(ctx, {4, 4}, {64, 1}), where);
  } else {
    // CPUs: the channel-vector variant (its own tile; VW/XV unused). GPUs (VW 1): 4 adjacent pixels
    // per work-item, 32 work-items along the row x 2 rows.
    const bool chv = p.chv;
    const int px = chv ? kChvPixels : tile;
    if (chv) opts += " -DCHV=1 -DXB=" + std::to_string(kChvPixels);
    cl_kernel k = ctx.kernel("conv2d_dense", "conv2d_dense", opts);
    rt::set_args(k, where.c_str(), in, w.weight, w.bias, res_buf, scale_buf, out, w.cin, H, W, w.cout, Ho, Wo);
    ctx.launch(k, {size_t(ceil_div(Wo, px)), size_t(Ho), size_t(ceil_div(w.cout, p.cout_tile))},
               conv_local(ctx, {4, 4, 1}, {32, 2, 1}), where);
  }
}

}  // namespace dvanet::ops
