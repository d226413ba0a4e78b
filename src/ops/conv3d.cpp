// conv3d: direct, register-tiled 3D convolution (cl/conv3d_rows.cl, cl/conv3d_interleaved.cl,
// cl/conv3d_head.cl; their shared window loop in cl/conv3d_direct_common.cl).
//
// Each work-item computes `cob` consecutive output channels (one OpenCL vector) times `xb`
// consecutive output x positions of one output row. The weights are packed at upload as
// [cout/cob][cin][k][k][k][cob] so the kernel reads one contiguous vector per tap. The tile depends
// on the device (measured on PoCL / AVX2: cob 16 x xb 4 runs at about 85% of the FMA peak), the
// tuning file, or the settings (OpSettings::conv3d_cob/xb, DVANET_CONV3D_TILE=<cob>x<xb>); weights
// keep the tile they were packed with, and a launch with another one is refused.
//
// Second path: im2col3d (cl/im2col3d.cl) + CLBlast SGEMM, selected per call by OpSettings::conv3d_path (DVANET_CONV3D)
// = CLBlast, or with Auto by the layer's entry of the per-layer table (runtime/tuning.hpp), which can
// also choose the Winograd variant (F(2), F(4), chunked F(2)) or the direct tile of one layer.
// Weights uploaded while that path is selected hold the packed layout followed by the plain PyTorch
// [cout][cin*k^3] copy the GEMM reads (offset = packed size, see gemm_offset()); the
// others hold the packed layout only. The column buffer is the context's scratch "conv3d.im2col", at
// most 64 MB (chunks of whole output rows).
#include <clblast.h>

#include <algorithm>
#include <sstream>
#include <string>

#include "ops/op_util.hpp"

namespace dvanet::ops {
namespace detail3d {

const rt::LayerChoice* layer_choice(const rt::Context& ctx, bool auto_path, const std::string& key) {
  if (!auto_path || key.empty()) return nullptr;
  return rt::find_layer(ctx.tuning(), defaults(ctx).cpu_layer_table, key);
}

// The tile used for a layer with `cout` output channels (and table key `key`) on this device.
// `even_xb` for deconv3d.
Conv3dTile conv3d_tile(const rt::Context& ctx, int cout, bool even_xb, const std::string& key, bool k3s1) {
  Conv3dTile t;
  const auto& ops = ctx.settings().ops;
  // The table's tile applies whatever the global path (it tunes the direct kernel of that layer).
  const rt::LayerChoice* lc = layer_choice(ctx, true, key);
  if (ops.conv3d_cob) {
    t.cob = ops.conv3d_cob;  // the settings' override
    t.xb = ops.conv3d_xb;
  } else if (lc && lc->path == rt::LayerPath::Direct && lc->cob) {
    t.cob = lc->cob;  // this layer's entry of the per-layer table
    t.xb = lc->xb;
  } else if (ctx.tuning().conv3d_cob && cout >= 16) {
    t.cob = ctx.tuning().conv3d_cob;  // autotuned for this device (apps/dvanet_tune)
    t.xb = ctx.tuning().conv3d_xb;
  } else {
    // The device class's rule for this many channels (runtime/device_class.cpp says why).
    for (const rt::ClassTile& r : defaults(ctx).conv3d_tiles)
      if (cout >= r.min_cout) {
        t = {r.cob, k3s1 ? r.xb_k3s1 : r.xb};
        break;
      }
  }
  if (even_xb) {
    if (t.cob == 1) t.cob = 4;  // deconv3d has no scalar variant
    if (t.xb % 2) ++t.xb;
  }
  return t;
}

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

// The interleaved mapping's work-group and staging (cl/conv3d_interleaved.cl): LW work-items along
// x (a GPU warp: 32; a CPU runtime's SIMD width: 8), LC channel blocks (all of them where LW*LC fits
// 256 work-items and the device, else the largest divisor of ncb that fits), and the input rows
// staged in local memory where it is the device's own (CL_LOCAL) and CIC channels' rows fit.
struct Conv3dIlPlan {
  int lw = 8, lc = 1;
  int cic = 0;  // input channels staged per barrier pair; 0 = no staging
};
static Conv3dIlPlan conv3d_il_plan(const rt::Context& ctx, int ncb, int k, int stride, int xb, int lw, int lc) {
  const auto& ops = ctx.settings().ops;
  Conv3dIlPlan p;
  size_t cap = 256;
  if (ctx.limits().max_work_group) cap = std::min(cap, ctx.limits().max_work_group);
  const auto& mwi = ctx.limits().max_work_item_sizes;
  const size_t cap0 = mwi.size() > 0 ? std::min(cap, mwi[0]) : cap;
  const size_t cap1 = mwi.size() > 1 ? std::min(cap, mwi[1]) : cap;
  p.lw = lw ? lw : defaults(ctx).interleaved_lw;
  p.lw = int(std::max<size_t>(1, std::min<size_t>(size_t(p.lw), cap0)));
  int want = lw ? lc : defaults(ctx).interleaved_all_blocks ? ncb : 1;
  p.lc = 1;
  for (int d = 1; d <= std::min(want, ncb); ++d)
    if (ncb % d == 0 && size_t(p.lw) * d <= cap && size_t(d) <= cap1) p.lc = d;
  const bool stage = rt::resolve(ops.conv3d_stage, ctx.limits().local_mem_dedicated);
  if (stage) {
    uint64_t lm = ctx.limits().local_mem;
    if (ops.local_mem_limit) lm = std::min<uint64_t>(lm, ops.local_mem_limit);
    const uint64_t avail = lm > 1024 ? lm - 1024 : 0;
    const uint64_t seg = uint64_t((p.lw * xb - 1) * stride + k);
    for (int c : {4, 2, 1})
      if (uint64_t(c) * k * k * seg * sizeof(float) <= avail) {
        p.cic = c;
        break;
      }
  }
  return p;
}


// Launches the direct conv3d: conv3d_head, conv3d_interleaved or conv3d_rows. The output plane may be larger than the input's (k == 1 only): positions
// outside the input read as zeros.
void conv3d_run(rt::Context& ctx, cl_mem in, int cin, int D, int H, int W, cl_mem out, int cout, int Do, int Ho,
                int Wo, const rt::Buffer& wbuf, const rt::Buffer& bbuf, int k, int stride, Act act, cl_mem residual,
                const std::string& where, const std::string& key, bool half) {
  const Conv3dTile t = conv3d_tile(ctx, cout, false, key, k == 3 && stride == 1);
  const int ncb = (cout + t.cob - 1) / t.cob;
  const size_t es = half ? 2 : sizeof(float);
  const size_t expect = size_t(ncb) * t.cob * cin * k * k * k * es;
  // conv3d_weights appends the plain [cout][cin*k^3] copy when the CLBlast path is selected at upload.
  const size_t plain = size_t(cout) * cin * k * k * k * es;
  if (wbuf.bytes() != expect && wbuf.bytes() != expect + plain)
    throw InputError(where + ": weight buffer has " + std::to_string(wbuf.bytes()) + " bytes, expected " +
                     std::to_string(expect) + " (weights uploaded with another conv3d tile?)");
  const rt::Conv3dMap map = ctx.settings().ops.conv3d_map;
  const size_t rows = size_t(Do) * size_t(Ho);
  // The work-group {lw, lc}: the settings' (DVANET_CONV3D_LOCAL), else the layer's entry of the
  // per-layer table (tuning file version 3), else 0 = the launcher's choice per mapping.
  int lw_set = ctx.settings().ops.conv3d_lw, lc_set = ctx.settings().ops.conv3d_lc;
  if (!lw_set) {
    const rt::LayerChoice* lc = layer_choice(ctx, true, key);
    if (lc && lc->path == rt::LayerPath::Direct && lc->lw) lw_set = lc->lw, lc_set = lc->lc;
  }
  // The Cout == 1 layers take conv3d_head where the device class says so (GPUs: lanes along x,
  // coalesced, Cin split over the work-group's second axis; Intel's CPU runtime, which maps
  // neighbouring work-items onto SIMD lanes), or where the settings force it.
  if (cout == 1 && t.cob == 1 && rt::resolve(ctx.settings().ops.conv3d_head, defaults(ctx).conv3d_head)) {
    // conv3d_head (cl/conv3d_head.cl): LW along x, LC input-channel slices (a power of two),
    // XB positions per work-item (the settings' tile, else 4).
    const auto& ops = ctx.settings().ops;
    int lw = lw_set ? lw_set : defaults(ctx).head_lw;
    int lc = lw_set ? lc_set : defaults(ctx).head_lc;
    const int xb = ops.conv3d_cob ? t.xb : 4;
    const auto& mwi = ctx.limits().max_work_item_sizes;
    if (mwi.size() > 1) lw = int(std::min<size_t>(size_t(lw), mwi[0])), lc = int(std::min<size_t>(size_t(lc), mwi[1]));
    int p2 = 1;
    while (p2 * 2 <= lc) p2 *= 2;
    lc = p2;
    for (;;) {
      std::ostringstream opt;
      opt << "-DK=" << k << " -DSTRIDE=" << stride << " -DCOB=1 -DXB=" << xb << " -DLW=" << lw
          << " -DLC=" << lc << half_opt(half);
      cl_kernel kern = ctx.kernel("conv3d_head", "conv3d_head", opt.str());
      size_t cap = ctx.kernel_work_group(kern, where);
      if (ctx.limits().max_work_group) cap = cap ? std::min(cap, ctx.limits().max_work_group) : ctx.limits().max_work_group;
      if (cap && size_t(lw) * lc > cap && (lc > 1 || lw > 1)) {
        if (lc > 1)
          lc /= 2;
        else
          lw /= 2;
        continue;
      }
      rt::set_args(kern, where.c_str(), in, wbuf, bbuf, residual ? residual : out, out, cin, D, H, W, Do, Ho, Wo,
                   act_code(act), residual ? 1 : 0);
      const size_t xt = size_t(lw) * size_t(xb);
      const size_t nst = (size_t(Wo) + xt - 1) / xt;
      ctx.launch(kern, {rows * nst * size_t(lw), size_t(lc), 1}, {size_t(lw), size_t(lc), 1}, where + " head");
      return;
    }
  }
  // The interleaved mapping where the device class takes it (GPUs: coalesced loads and stores) or the
  // settings force it; else the row mapping (CPUs, runtime/device_class.cpp).
  if (map == rt::Conv3dMap::Interleaved || (map == rt::Conv3dMap::Auto && defaults(ctx).conv3d_interleaved)) {
    Conv3dIlPlan p = conv3d_il_plan(ctx, ncb, k, stride, t.xb, lw_set, lc_set);
    for (;;) {
      std::ostringstream opt;
      opt << "-DK=" << k << " -DSTRIDE=" << stride << " -DCOB=" << t.cob << " -DXB=" << t.xb
          << " -DLW=" << p.lw << " -DLC=" << p.lc << " -DLSTAGE=" << (p.cic ? 1 : 0);
      if (p.cic) opt << " -DCIC=" << p.cic;
      opt << half_opt(half);
      cl_kernel kern = ctx.kernel("conv3d_interleaved", "conv3d", opt.str());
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
      const size_t xt = size_t(p.lw) * size_t(t.xb);
      const size_t nst = (size_t(Wo) + xt - 1) / xt;
      ctx.launch(kern, {rows * nst * size_t(p.lw), size_t(ncb), 1}, {size_t(p.lw), size_t(p.lc), 1},
                 where + " interleaved");
      return;
    }
  }
  const bool linear = map == rt::Conv3dMap::Linear;
  std::ostringstream opt;
  opt << "-DK=" << k << " -DSTRIDE=" << stride << " -DCOB=" << t.cob << " -DXB=" << t.xb << " -DLINEAR=" << (linear ? 1 : 0)
      << half_opt(half);
  cl_kernel kern = ctx.kernel("conv3d_rows", "conv3d", opt.str());
  rt::set_args(kern, where.c_str(), in, wbuf, bbuf, residual ? residual : out, out, cin, D, H, W, cout, Do, Ho, Wo,
               act_code(act), residual ? 1 : 0);
  const size_t nxt = size_t((Wo + t.xb - 1) / t.xb);
  if (lw_set) {
    // The settings' (or the tuner's) work-group {lw, lc, 1}: lw along the x tiles (linear: along
    // (row, x tile)), lc along the channel blocks; capped by the kernel and the device.
    size_t lw = size_t(lw_set), lc = std::min<size_t>(size_t(lc_set), size_t(ncb));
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
std::string key_of(const ConvWeights& w) { return rt::layer_key("conv3d", w.cin, w.cout, w.k, w.stride); }

size_t gemm_offset(const rt::Context& ctx, const ConvWeights& w) {
  const auto t = detail3d::conv3d_tile(ctx, w.cout, false, key_of(w));
  const size_t ncb = size_t((w.cout + t.cob - 1) / t.cob);
  return ncb * t.cob * w.cin * w.k * w.k * w.k;
}

void conv3d_clblast(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
                    const rt::Tensor* residual, const std::string& where) {
  const int D = in.dim(1), H = in.dim(2), W = in.dim(3);
  const int Do = out.dim(1), Ho = out.dim(2), Wo = out.dim(3);
  const size_t P = size_t(Do) * Ho * Wo;
  const size_t rows = size_t(w.cin) * w.k * w.k * w.k;  // GEMM K
  const size_t a_off = gemm_offset(ctx, w);
  if (w.weight.bytes() != (a_off + size_t(w.cout) * rows) * sizeof(float))
    throw InputError(where + ": weight buffer has " + std::to_string(w.weight.bytes()) + " bytes, expected " +
                     std::to_string((a_off + size_t(w.cout) * rows) * sizeof(float)) +
                     " (the CLBlast path needs weights uploaded by conv3d_weights while it is selected)");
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
  const std::string key = rt::layer_key("conv3d", cin, cout, k, stride);
  const Conv3dPath gp = ctx.settings().ops.conv3d_path;
  const rt::LayerChoice* lc = detail3d::layer_choice(ctx, gp == Conv3dPath::Auto, key);
  const auto t = detail3d::conv3d_tile(ctx, cout, false, key);
  // The packed layout of the direct kernel, then (CLBlast path only) the plain PyTorch copy.
  auto dev = detail3d::conv3d_pack(w, cout, cin, int(kkk), t.cob, false);
  if (gp == Conv3dPath::CLBlast || (lc && lc->path == rt::LayerPath::CLBlast)) dev.insert(dev.end(), w.begin(), w.end());
  const auto b = detail3d::bias_or_zeros(bias, cout, name);
  ConvWeights cw;
  // Winograd weights, unless the table puts the layer on the direct or CLBlast path; F(4) where the
  // table says winograd4, F(2) for its other Winograd entries, else the settings' m.
  const bool no_wino = lc && (lc->path == rt::LayerPath::Direct || lc->path == rt::LayerPath::CLBlast);
  if (k == 3 && stride == 1 && !no_wino) {
    const int cob = detail3d::wino_cob(ctx, cout);
    const int want = lc ? (lc->path == rt::LayerPath::Winograd4 ? 4 : 2) : ctx.settings().ops.winograd_m;
    const int m = detail3d::wino_m(ctx, cin, cout, cob, want);
    if (m) {
      cw.wino_cob = cob;
      cw.wino_m = m;
      // U stays float32 in fp16 too (cl/conv3d_winograd.cl, DV_WEIGHTS_FLOAT).
      cw.wino = upload_floats(ctx, detail3d::wino_transform(w, cout, cin, cob, m), name + ".weight (Winograd)");
    }
  }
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
  // The GEMM overwrites `out` before the epilogue reads the residual, so an in-place residual
  // (residual == out) stays on the direct kernel, which reads each residual value before writing it.
  const Conv3dPath path = ctx.settings().ops.conv3d_path;
  const std::string key = key_of(w);
  // Auto: the layer's entry of the per-layer table (tuning file, else the device type's built-in one).
  const rt::LayerChoice* lc = detail3d::layer_choice(ctx, path == Conv3dPath::Auto, key);
  const bool clblast = path == Conv3dPath::CLBlast || (lc && lc->path == rt::LayerPath::CLBlast);
  if (clblast && w.half)
    throw InputError(where + ": the conv3d path clblast cannot run precision fp16 (CLBlast SGEMM is float32 only)");
  if (clblast && !(residual && residual->mem() == out.mem())) {
    conv3d_clblast(ctx, in, out, w, act, residual, where);
    return 0;
  }
  // Without a table entry, Auto: Winograd for the layers that have its weights (k3 s1) with at least
  // 16 output channels (below that the padded channel block wastes most of the products; the
  // network's 32 -> 1 classifiers stay direct unless the table says otherwise).
  const bool wino = lc ? lc->path == rt::LayerPath::Winograd2 || lc->path == rt::LayerPath::Winograd4 ||
                             lc->path == rt::LayerPath::Winograd2Chunked
                       : path == Conv3dPath::Winograd || (path == Conv3dPath::Auto && w.cout >= 16);
  if (wino && detail3d::conv3d_wino_run(ctx, in, out, w, act, residual, where,
                                        lc && lc->path == rt::LayerPath::Winograd2Chunked))
    return w.wino_m;
  detail3d::conv3d_run(ctx, in.mem(), w.cin, D, H, W, out.mem(), w.cout, oshape[1], oshape[2], oshape[3], w.weight,
                     w.bias, w.k, w.stride, act, residual ? residual->mem() : nullptr, where, key, w.half);
  return 0;
}

}  // namespace dvanet::ops
