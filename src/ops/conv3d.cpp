// conv3d: direct, register-tiled 3D convolution (cl/conv3d_rows.cl, cl/conv3d_interleaved.cl,
// cl/conv3d_head.cl; their shared window loop in cl/conv3d_direct_common.cl).
//
// Each work-item computes `cob` consecutive output channels (one OpenCL vector) times `xb`
// consecutive output x positions of one output row. The weights are packed at upload as
// [cout/cob][cin][k][k][k][cob] so the kernel reads one contiguous vector per tap. Route, tile,
// mapping and work-group are the layer's plan (ops/layer_plan.hpp, resolved at upload by
// conv3d_plan.cpp from the settings, the tuning file, the per-layer table and the device class;
// measured on PoCL / AVX2: cob 16 x xb 4 runs at about 85% of the FMA peak); a launch with weights
// packed for another tile is refused.
//
// Second route: im2col3d (cl/im2col3d.cl) + CLBlast SGEMM. Its weights hold the packed layout
// followed by the plain PyTorch [cout][cin*k^3] copy the GEMM reads (offset = packed size, see
// gemm_offset()); the others hold the packed layout only. The column buffer is the context's scratch
// "conv3d.im2col", at most 64 MB (chunks of whole output rows). Third: Winograd
// (conv3d_winograd.cpp).
#include <clblast.h>

#include <algorithm>
#include <string>

#include "ops/op_util.hpp"

namespace dvanet::ops {
namespace detail3d {

// Packs PyTorch weights into [cout/cob][cin][kkk][cob]. conv3d: w[cout][cin][kkk];
// deconv3d (transposed): w[cin][cout][kkk]. Missing channels of the last block are zeros.
std::vector<float> conv3d_pack(const std::vector<float>& w, int cout, int cin, int kkk, int cob, bool transposed) {
  const int ncb = (cout + cob - 1) / cob;
  std::vector<float> p(size_t(ncb) * cob * cin * kkk, 0.0f);
  for (int co = 0; co < cout; ++co)
    for (int ci = 0; ci < cin; ++ci)
      for (int t = 0; t < kkk; ++t) {
        const size_t src = transposed ? (size_t(ci) * cout + co) * kkk + t : (size_t(co) * cin + ci) * kkk + t;
        p[((size_t(co / cob) * cin + ci) * kkk + t) * cob + co % cob] = w[src];
      }
  return p;
}

std::vector<float> bias_or_zeros(const std::vector<float>& bias, int cout, const std::string& name) {
  if (bias.empty()) return std::vector<float>(size_t(cout), 0.0f);
  if (bias.size() != size_t(cout))
    throw InputError(name + ": bias has " + std::to_string(bias.size()) + " values, expected " + std::to_string(cout));
  return bias;
}

ConvWeights upload_weights(rt::Context& ctx, ConvWeights cw, const std::vector<float>& dev, const std::vector<float>& bias,
                           int cin, int cout, int k, int stride, const std::string& name) {
  cw.half = weights_half(ctx);
  cw.weight = ctx.upload_values(dev, cw.half, name + ".weight");
  cw.bias = upload_floats(ctx, bias, name + ".bias");
  set_geometry(cw, cin, cout, k, stride, 1, name);
  return cw;
}

std::string begin_layer(rt::Context& ctx, const rt::Tensor& in, const rt::Tensor& out, const ConvWeights& w,
                        const char* op) {
  ctx.set_tag(w.name);
  const std::string where = w.name + " (" + op + " " + in.shape_str() + " -> " + out.shape_str() + ")";
  if (in.shape.size() != 4 || in.dim(0) != w.cin)
    throw InputError(where + ": input must be {" + std::to_string(w.cin) + ",D,H,W}");
  return where;
}

void check_output(const rt::Tensor& in, const rt::Tensor& out, const rt::Tensor* residual,
                  const std::vector<int>& oshape, const char* op, const std::string& where) {
  if (out.shape != oshape) throw InputError(where + ": output must be " + rt::shape_str(oshape));
  if (residual && residual->shape != oshape)
    throw InputError(where + ": residual " + residual->shape_str() + " must be " + rt::shape_str(oshape));
  if (in.mem() == out.mem()) throw InputError(where + ": " + op + " cannot run in place");
}

void check_int_range(const rt::Tensor& t, const std::string& where) {
  if (t.numel() >= (size_t(1) << 31))
    throw DeviceLimitError(where + ": tensor " + t.shape_str() + " has 2^31 or more elements (kernels index with int)");
}

std::vector<size_t> conv3d_local(const rt::Context& ctx, size_t nxt, size_t rows) {
  const size_t maxwg = ctx.limits().max_work_group ? ctx.limits().max_work_group : 64;
  const size_t* fixed = defaults(ctx).conv3d_rows_local;
  if (fixed[0]) {
    // CPUs: PoCL runs a work-group as a loop over its work-items; 8 along x keeps the weights hot.
    // Always the same size: PoCL generates code per (kernel, local size) at the first launch.
    return {fixed[0], fixed[1], fixed[2]};
  }
  size_t l0 = 1;
  while (l0 < nxt && l0 < 32) l0 *= 2;
  size_t l2 = std::max<size_t>(1, 64 / l0);
  while (l2 > 1 && (l2 / 2) >= rows) l2 /= 2;
  while (l0 * l2 > maxwg && l2 > 1) l2 /= 2;
  while (l0 * l2 > maxwg && l0 > 1) l0 /= 2;
  return {l0, 1, l2};
}

// Work-group of the linear mapping: 64 work-items, or the kernel's preferred multiple where that is
// larger (SIMD width x a few on CPU runtimes that vectorize across work-items), within the kernel's
// and the device's maximum.
static size_t linear_local(const rt::Context& ctx, cl_kernel k, const std::string& where) {
  const size_t pref = ctx.kernel_preferred_multiple(k, where), kwg = ctx.kernel_work_group(k, where);
  size_t l = std::max<size_t>(64, pref);
  if (kwg) l = std::min(l, kwg);
  if (ctx.limits().max_work_group) l = std::min(l, ctx.limits().max_work_group);
  if (!ctx.limits().max_work_item_sizes.empty()) l = std::min(l, ctx.limits().max_work_item_sizes[0]);
  return std::max<size_t>(1, l);
}

// Launches the direct conv3d of plan `p`: conv3d_head, conv3d_interleaved or conv3d_rows. The output
// plane may be larger than the input's (k == 1 only): positions outside the input read as zeros.
void conv3d_run(rt::Context& ctx, cl_mem in, int cin, int D, int H, int W, cl_mem out, int cout, int Do, int Ho,
                int Wo, const rt::Buffer& wbuf, const rt::Buffer& bbuf, int k, int stride, Act act, cl_mem residual,
                const std::string& where, const DirectPlan& plan, bool half) {
  DirectPlan p = plan;  // the work-group may be narrowed to what the compiled kernel allows
  const int ncb = (cout + p.cob - 1) / p.cob;
  const size_t es = half ? 2 : sizeof(float);
  const size_t expect = size_t(ncb) * p.cob * cin * k * k * k * es;
  // conv3d_weights appends the plain [cout][cin*k^3] copy on the CLBlast route.
  const size_t plain = size_t(cout) * cin * k * k * k * es;
  check_weight_bytes(where, wbuf, expect, expect + plain);
  const size_t rows = size_t(Do) * size_t(Ho);
  if (p.map == DirectMap::Head) {
    for (;;) {
      cl_kernel kern = ctx.kernel("conv3d_head", "conv3d_head", direct_options(p, k, stride, half));
      size_t cap = ctx.kernel_work_group(kern, where);
      if (ctx.limits().max_work_group) cap = cap ? std::min(cap, ctx.limits().max_work_group) : ctx.limits().max_work_group;
      if (cap && size_t(p.lw) * p.lc > cap && (p.lc > 1 || p.lw > 1)) {
        if (p.lc > 1)
          p.lc /= 2;
        else
          p.lw /= 2;
        continue;
      }
      rt::set_args(kern, where.c_str(), in, wbuf, bbuf, residual ? residual : out, out, cin, D, H, W, Do, Ho, Wo,
                   act_code(act), residual ? 1 : 0);
      const size_t xt = size_t(p.lw) * size_t(p.xb);
      const size_t nst = (size_t(Wo) + xt - 1) / xt;
      ctx.launch(kern, {rows * nst * size_t(p.lw), size_t(p.lc), 1}, {size_t(p.lw), size_t(p.lc), 1}, where + " head");
      return;
    }
  }
  if (p.map == DirectMap::Interleaved) {
    for (;;) {
      cl_kernel kern = ctx.kernel("conv3d_interleaved", "conv3d", direct_options(p, k, stride, half));
      const size_t kwg = ctx.kernel_work_group(kern, where);
      if (kwg && size_t(p.lw) * p.lc > kwg) {
        // The compiled kernel cannot run that many work-items (registers): fewer channel blocks, then
        // a narrower group.
        if (p.lc > 1) {
          int d = p.lc - 1;
          while (d > 1 && ncb % d) --d;
          p.lc = d;
        } else if (p.lw > 1) {
          p.lw /= 2;
        }
        continue;
      }
      rt::set_args(kern, where.c_str(), in, wbuf, bbuf, residual ? residual : out, out, cin, D, H, W, cout, Do, Ho, Wo,
                   act_code(act), residual ? 1 : 0);
      const size_t xt = size_t(p.lw) * size_t(p.xb);
      const size_t nst = (size_t(Wo) + xt - 1) / xt;
      ctx.launch(kern, {rows * nst * size_t(p.lw), size_t(ncb), 1}, {size_t(p.lw), size_t(p.lc), 1},
                 where + " interleaved");
      return;
    }
  }
  const bool linear = p.map == DirectMap::Linear;
  cl_kernel kern = ctx.kernel("conv3d_rows", "conv3d", direct_options(p, k, stride, half));
  rt::set_args(kern, where.c_str(), in, wbuf, bbuf, residual ? residual : out, out, cin, D, H, W, cout, Do, Ho, Wo,
               act_code(act), residual ? 1 : 0);
  const size_t nxt = size_t((Wo + p.xb - 1) / p.xb);
  if (p.lw) {
    // The settings' (or the table's) work-group {lw, lc, 1}: lw along the x tiles (linear: along
    // (row, x tile)), lc along the channel blocks; capped by the kernel and the device.
    size_t lw = size_t(p.lw), lc = std::min<size_t>(size_t(p.lc), size_t(ncb));
    const auto& mwi = ctx.limits().max_work_item_sizes;
    if (mwi.size() > 1) lw = std::min(lw, mwi[0]), lc = std::min(lc, mwi[1]);
    size_t cap = ctx.kernel_work_group(kern, where);
    if (ctx.limits().max_work_group) cap = cap ? std::min(cap, ctx.limits().max_work_group) : ctx.limits().max_work_group;
    while (cap && lw * lc > cap && lc > 1) --lc;
    while (cap && lw * lc > cap && lw > 1) lw /= 2;
    if (linear)
      ctx.launch(kern, {nxt * rows, size_t(ncb), 1}, {lw, lc, 1}, where + " linear");
    else
      ctx.launch(kern, {nxt, size_t(ncb), rows}, {lw, lc, 1}, where);
  } else if (linear) {
    ctx.launch(kern, {nxt * rows, size_t(ncb), 1}, {linear_local(ctx, kern, where), 1, 1}, where + " linear");
  } else {
    ctx.launch(kern, {nxt, size_t(ncb), rows}, conv3d_local(ctx, nxt, rows), where);
  }
}

}  // namespace detail3d

namespace {

constexpr size_t kIm2col3dMaxBytes = size_t(64) << 20;

// Offset (in floats) of the plain [cout][cin*k^3] weights inside the weight buffer: the packed size.
size_t gemm_offset(const ConvWeights& w) {
  const size_t ncb = size_t((w.cout + w.plan.direct.cob - 1) / w.plan.direct.cob);
  return ncb * w.plan.direct.cob * w.cin * w.k * w.k * w.k;
}

void conv3d_clblast(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
                    const rt::Tensor* residual, const std::string& where) {
  const int D = in.dim(1), H = in.dim(2), W = in.dim(3);
  const int Do = out.dim(1), Ho = out.dim(2), Wo = out.dim(3);
  const size_t P = size_t(Do) * Ho * Wo;
  const size_t rows = size_t(w.cin) * w.k * w.k * w.k;  // GEMM K
  const size_t a_off = gemm_offset(w);
  check_weight_bytes(where, w.weight, (a_off + size_t(w.cout) * rows) * sizeof(float));
  const std::string opts = "-DK=" + std::to_string(w.k) + " -DSTRIDE=" + std::to_string(w.stride);

  auto gemm = [&](cl_mem b, size_t n, size_t c_off) {
    const std::string mnk = "M=" + std::to_string(w.cout) + " N=" + std::to_string(n) + " K=" + std::to_string(rows);
    if (!ctx.external_launch("clblast", "Gemm", mnk, where + " gemm")) return;
    cl_event ev = nullptr;
    const auto st = clblast::Gemm<float>(clblast::Layout::kRowMajor, clblast::Transpose::kNo, clblast::Transpose::kNo,
                                         size_t(w.cout), n, rows, 1.0f, w.weight.get(), a_off, rows, b, 0, n, 0.0f,
                                         out.mem(), c_off, P, ctx.queue_ptr(), ctx.profiling() ? &ev : nullptr);
    if (st != clblast::StatusCode::kSuccess)
      throw ClError("clblast::Gemm", int(st),
                    where + " [M=" + std::to_string(w.cout) + " N=" + std::to_string(n) + " K=" + std::to_string(rows) +
                        " c_offset=" + std::to_string(c_off) + "]");
    if (ev) ctx.record_event(ev);
  };

  if (w.k == 1 && w.stride == 1) {
    gemm(in.mem(), P, 0);  // the input already is the [cin][P] matrix
  } else {
    // Chunks of whole output rows (x runs) so that the column buffer stays within 64 MB.
    const size_t max_bytes = std::min<size_t>(kIm2col3dMaxBytes, ctx.limits().max_alloc);
    const size_t col_bytes_per_px = rows * sizeof(float);
    size_t chunk = std::max<size_t>(1, max_bytes / col_bytes_per_px);
    if (chunk >= P)
      chunk = P;
    else if (chunk >= size_t(Wo))
      chunk = chunk / size_t(Wo) * size_t(Wo);
    const rt::Buffer& col = ctx.scratch("conv3d.im2col", chunk * col_bytes_per_px);
    cl_kernel k = ctx.kernel("im2col3d", "im2col3d", opts);
    for (size_t q0 = 0; q0 < P; q0 += chunk) {
      const int n = int(std::min(chunk, P - q0));
      rt::set_args(k, where.c_str(), in, col, w.cin, D, H, W, Ho, Wo, int(q0), n);
      ctx.launch(k, {size_t(n), rows}, local_size(ctx, {16, 4}), where + " im2col3d");
      gemm(col.get(), size_t(n), q0);
    }
  }
  cl_kernel k = ctx.kernel("im2col3d", "conv3d_bias_act", opts);
  rt::set_args(k, where.c_str(), out, w.bias, residual ? residual->buf : w.bias, int(P), w.cout,
               act_code(act), residual ? 1 : 0);
  ctx.launch(k, {P, size_t(w.cout)}, local_size(ctx, {16, 4}), where + " bias_act");
}

}  // namespace

ConvWeights conv3d_weights(rt::Context& ctx, const std::vector<float>& w, const std::vector<float>& bias, int cout,
                           int cin, int k, int stride, const std::string& name) {
  if (cout < 1 || cin < 1) throw InputError(name + ": conv3d channels must be positive");
  if (k != 1 && k != 3) throw InputError(name + ": conv3d kernel size " + std::to_string(k) + " unsupported (1 or 3)");
  if (stride != 1 && stride != 2) throw InputError(name + ": conv3d stride " + std::to_string(stride) + " unsupported");
  const size_t kkk = size_t(k) * k * k;
  if (w.size() != size_t(cout) * cin * kkk)
    throw InputError(name + ": conv3d weight has " + std::to_string(w.size()) + " values, expected " +
                     std::to_string(cout) + "x" + std::to_string(cin) + "x" + std::to_string(k) + "x" +
                     std::to_string(k) + "x" + std::to_string(k));
  ConvWeights cw;
  cw.plan = detail3d::plan_conv3d(ctx, cin, cout, k, stride);
  const Conv3dPlan& p = cw.plan;
  // The packed layout of the direct kernel (every route's fallback), then (CLBlast route only) the
  // plain PyTorch copy; the Winograd route's U (float32 in fp16 too: cl/conv3d_winograd.cl,
  // DV_WEIGHTS_FLOAT).
  auto dev = detail3d::conv3d_pack(w, cout, cin, int(kkk), p.direct.cob, false);
  if (p.gemm_copy) dev.insert(dev.end(), w.begin(), w.end());
  if (p.route == Conv3dRoute::Winograd)
    cw.wino = upload_floats(ctx, detail3d::wino_transform(w, cout, cin, p.wino.cob, p.wino.m), name + ".weight (Winograd)");
  const auto b = detail3d::bias_or_zeros(bias, cout, name);
  return detail3d::upload_weights(ctx, std::move(cw), dev, b, cin, cout, k, stride, name);
}

int conv3d(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
           const rt::Tensor* residual) {
  const std::string where = detail3d::begin_layer(ctx, in, out, w, "conv3d");
  const int D = in.dim(1), H = in.dim(2), W = in.dim(3);
  const std::vector<int> oshape = {w.cout, conv_out(D, w.k, w.stride), conv_out(H, w.k, w.stride),
                                   conv_out(W, w.k, w.stride)};
  if (D < 1 || H < 1 || W < 1 || oshape[1] < 1 || oshape[2] < 1 || oshape[3] < 1)
    throw InputError(where + ": empty input or output");
  detail3d::check_output(in, out, residual, oshape, "conv3d", where);
  detail3d::check_int_range(in, where);
  detail3d::check_int_range(out, where);
  check_precision(where, w.half, {&in, &out, residual});
  const Conv3dPlan& p = w.plan;
  // The GEMM overwrites `out` before the epilogue reads the residual, so an in-place residual
  // (residual == out) stays on the direct kernel, which reads each residual value before writing it.
  if (p.route == Conv3dRoute::CLBlast) {
    if (w.half)
      throw InputError(where + ": the conv3d path clblast cannot run precision fp16 (CLBlast SGEMM is float32 only)");
    if (!(residual && residual->mem() == out.mem())) {
      conv3d_clblast(ctx, in, out, w, act, residual, where);
      return 0;
    }
  }
  if (p.route == Conv3dRoute::Winograd && detail3d::conv3d_wino_run(ctx, in, out, w, act, residual, where))
    return p.wino.m;
  detail3d::conv3d_run(ctx, in.mem(), w.cin, D, H, W, out.mem(), w.cout, oshape[1], oshape[2], oshape[3], w.weight,
                       w.bias, w.k, w.stride, act, residual ? residual->mem() : nullptr, where, p.direct, w.half);
  return 0;
}

}  // namespace dvanet::ops
