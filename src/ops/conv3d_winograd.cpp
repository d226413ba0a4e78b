// conv3d, 3x3x3 stride 1: Winograd F(m x m x m, 3x3x3), m = 4 or 2 (cl/conv3d_winograd.cl).
//
// The weights are transformed once at upload, U = G g G^T along the three axes, in double and rounded
// once to float, and packed [(m+2)^3][cout/cob][cin][cob]. One launch per layer: a work-group
// transforms 4 tiles of input into local memory, multiplies them with U (one GEMM register tile per
// Winograd position and channel block) and transforms the products back, with bias, residual and
// activation. The tile m is chosen at upload: 2 (64 products per 8 outputs) by default, or 4 (216
// products per 64 outputs, about 1.25x faster on PoCL) with OpSettings::winograd_m = 4
// (ModelOptions::winograd_m, DVANET_WINOGRAD_M=4) — F(4) rounds more:
// on the official fixture the disparity's error against float64 grows from mean 6.6e-4 / max 0.023 px
// (F(2); PyTorch's own float32 run: 6.1e-4 / 0.029) to 9.5e-4 / 0.041 px, so parity-first is the
// default. Either needs the work-group's local-memory block, (m+2)^3 * 4 * (cin + cout rounded up to
// cob) floats, to fit the device (PoCL: 512 KB; F(2) at 32 -> 32 channels: 64 KB, F(4): 221 KB).
// Where it does not (most GPUs have 32-64 KB), F(2) runs the chunked kernel conv3d_wino_chunked:
// input channels in chunks of CC, output channels in chunks of KC, (CC + KC) * 64 * 4 floats of
// local memory (24 KB for CC 8, KC 16), the input transform repeated once per output chunk. Only
// where that does not fit either does the layer run the direct kernel. The local memory planned with
// is the device's, or less under OpSettings::local_mem_limit (DVANET_LOCAL_MEM_LIMIT, a test aid that
// makes a CPU device choose as a GPU would).
#include <algorithm>
#include <sstream>
#include <string>

#include "ops/op_util.hpp"

namespace dvanet::ops::detail3d {

namespace {

// Bytes of local memory of one work-group: (m+2)^3 positions x 4 tiles x (cin + cout padded) floats.
size_t wino_local_bytes(int m, int cin, int cout, int cob) {
  const size_t a = size_t(m + 2);
  const size_t coutp = size_t((cout + cob - 1) / cob * cob);
  return a * a * a * 4 * (size_t(cin) + coutp) * sizeof(float);
}

// Local memory a work-group may plan with: the device's (or the test cap), less 1 KB that some
// drivers reserve for themselves.
uint64_t local_avail(const rt::Context& ctx) {
  uint64_t lm = ctx.limits().local_mem;
  const uint64_t cap = ctx.settings().ops.local_mem_limit;
  if (cap && cap < lm) lm = cap;
  return lm > 1024 ? lm - 1024 : 0;
}

int lws_for(const rt::Context& ctx) {
  const auto& lim = ctx.limits();
  int lws = ctx.tuning().winograd_lws ? ctx.tuning().winograd_lws : defaults(ctx).wino_lws;
  if (lim.max_work_group && size_t(lws) > lim.max_work_group) lws = int(lim.max_work_group);
  if (!lim.max_work_item_sizes.empty() && size_t(lws) > lim.max_work_item_sizes[0])
    lws = int(lim.max_work_item_sizes[0]);
  return lws;
}

// Chunk sizes of conv3d_wino_chunked (F(2): 64 positions) that fit `avail`: the largest KC (a multiple
// of cob, at most 2 (position, channel block) items per work-item so that the accumulators stay in
// registers), then the largest CC of 16, 8, 4 (or cin when smaller). {0, 0}: nothing fits.
struct Chunks {
  int cc = 0, kc = 0;
};
Chunks wino_chunks(int lws, int cob, int cin, int cout, uint64_t avail) {
  const int npos = 64;
  const int coutp = (cout + cob - 1) / cob * cob;
  const int kc_max = std::min(coutp, cob * std::max(1, 2 * lws / npos));
  for (int kc = kc_max; kc >= cob; kc -= cob)
    for (int cc : {16, 8, 4}) {
      const int c = std::min(cc, cin);
      if (uint64_t(npos) * 4 * uint64_t(c + kc) * sizeof(float) <= avail) return {c, kc};
    }
  return {};
}

}  // namespace

// The whole-block kernel's CPU layout (cl/conv3d_winograd.cl, CH_OUT and IN4): fewer, wider vector
// operations per work-item, but only Cout / COB * 4 (resp. Cin / 4) busy work-items in the output
// (input) transform. Measured at 32 -> 32 channels, 48x64x128 (op_conv3d, Intel Xeon, 2 cores): on
// PoCL, which runs each work-item as its own loop iteration, 1.5x (F(2)) and 1.7x (F(4)) faster than
// the gpu layout; on Intel's CPU runtime, which maps neighbouring work-items onto SIMD lanes as a GPU
// does, F(2) is 1.4x slower with it (371-412 vs 251-271 ms) and F(4) 1.2x faster (148-152 vs
// 173-202 ms). GPUs keep the channel-per-work-item layout. OpSettings::winograd_layout overrides.
static bool wino_cpu_layout(const rt::Context& ctx, int m) {
  const rt::WinogradLayout l = ctx.settings().ops.winograd_layout;
  if (l != rt::WinogradLayout::Auto) return l == rt::WinogradLayout::Cpu;
  return m == 4 ? defaults(ctx).wino_cpu_layout_f4 : defaults(ctx).wino_cpu_layout_f2;
}

WinoPlan wino_plan(const rt::Context& ctx, int cin, int cout, int want, bool chunked) {
  WinoPlan p;
  const int wide = defaults(ctx).wino_cob_wide;
  p.cob = cout >= wide ? wide : 4;
  p.lws = lws_for(ctx);
  if (p.lws < 1) return {};
  const uint64_t avail = local_avail(ctx);
  if (wino_local_bytes(want, cin, cout, p.cob) <= avail)
    p.m = want;
  else if (wino_local_bytes(2, cin, cout, p.cob) <= avail)
    p.m = 2;  // F(4) too big: F(2)
  else if (wino_chunks(p.lws, p.cob, cin, cout, avail).kc)
    p.m = 2;  // F(2), chunked
  else
    return {};
  p.chunked = wino_local_bytes(p.m, cin, cout, p.cob) > avail || (chunked && p.m == 2);
  if (p.chunked) {
    const Chunks ch = wino_chunks(p.lws, p.cob, cin, cout, avail);
    p.cc = ch.cc;
    p.kc = ch.kc;
  }
  p.cpu_layout = !p.chunked && wino_cpu_layout(ctx, p.m);
  return p;
}

std::vector<float> wino_transform(const std::vector<float>& w, int cout, int cin, int cob, int m) {
  static const double G2[4][3] = {{1, 0, 0}, {0.5, 0.5, 0.5}, {0.5, -0.5, 0.5}, {0, 0, 1}};
  static const double G4[6][3] = {{1.0 / 4, 0, 0},
                                  {-1.0 / 6, -1.0 / 6, -1.0 / 6},
                                  {-1.0 / 6, 1.0 / 6, -1.0 / 6},
                                  {1.0 / 24, 1.0 / 12, 1.0 / 6},
                                  {1.0 / 24, -1.0 / 12, 1.0 / 6},
                                  {0, 0, 1}};
  if (m != 2 && m != 4) throw InputError("Winograd tile m = " + std::to_string(m) + " unsupported (2 or 4)");
  const int A = m + 2;
  auto G = [&](int i, int j) { return m == 2 ? G2[i][j] : G4[i][j]; };
  const int ncb = (cout + cob - 1) / cob;
  const size_t npos = size_t(A) * A * A;
  std::vector<float> u(npos * ncb * cin * cob, 0.0f);
  std::vector<double> gx(size_t(9) * A), gy(size_t(3) * A * A), gz(npos);
  for (int co = 0; co < cout; ++co)
    for (int ci = 0; ci < cin; ++ci) {
      const float* g = w.data() + (size_t(co) * cin + ci) * 27;
      // Along x, then y, then z, each 3 -> A.
      for (int z = 0; z < 3; ++z)
        for (int y = 0; y < 3; ++y)
          for (int c = 0; c < A; ++c) {
            double s = 0;
            for (int x = 0; x < 3; ++x) s += G(c, x) * g[(z * 3 + y) * 3 + x];
            gx[size_t(z * 3 + y) * A + c] = s;
          }
      for (int z = 0; z < 3; ++z)
        for (int b = 0; b < A; ++b)
          for (int c = 0; c < A; ++c) {
            double s = 0;
            for (int y = 0; y < 3; ++y) s += G(b, y) * gx[size_t(z * 3 + y) * A + c];
            gy[size_t(z * A + b) * A + c] = s;
          }
      for (int a = 0; a < A; ++a)
        for (int b = 0; b < A; ++b)
          for (int c = 0; c < A; ++c) {
            double s = 0;
            for (int z = 0; z < 3; ++z) s += G(a, z) * gy[size_t(z * A + b) * A + c];
            gz[size_t(a * A + b) * A + c] = s;
          }
      for (size_t t = 0; t < npos; ++t) u[((t * ncb + co / cob) * cin + ci) * cob + co % cob] = float(gz[t]);
    }
  return u;
}

bool conv3d_wino_run(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
                     const rt::Tensor* residual, const std::string& where) {
  const WinoPlan& p = w.plan.wino;
  if (!w.wino || w.k != 3 || w.stride != 1 || (p.m != 2 && p.m != 4)) return false;
  const int cob = p.cob, m = p.m;
  const int D = in.dim(1), H = in.dim(2), W = in.dim(3);
  const size_t npos = size_t(m + 2) * (m + 2) * (m + 2);
  const size_t ncb = size_t((w.cout + cob - 1) / cob);
  const size_t es = sizeof(float);  // U is float32 in both precisions (cl/conv3d_winograd.cl)
  if (w.wino.bytes() != npos * ncb * cob * w.cin * es)
    throw InputError(where + ": Winograd weight buffer has " + std::to_string(w.wino.bytes()) + " bytes, expected " +
                     std::to_string(npos * ncb * cob * w.cin * es));
  // The kernels loop over their work with stride LWS, so any work-group size is correct. A driver
  // may allow a compiled kernel fewer work-items than the device's maximum (Mesa's rusticl: 32 for
  // the chunked kernel; GPU drivers by register use): the kernel is then built again for the
  // largest power of two it allows (the chunks fitted to it), rather than the layer leaving Winograd.
  int lws = p.lws;
  Chunks ch{p.cc, p.kc};
  cl_kernel kern = nullptr;
  for (;;) {
    std::ostringstream opt;
    opt << "-DWM=" << m << " -DCOB=" << cob << " -DLWS=" << lws << half_opt(w.half);
    if (p.cpu_layout) opt << " -DCH_OUT=1 -DIN4=1";
    if (p.chunked) opt << " -DCC=" << ch.cc << " -DKC=" << ch.kc;
    if (p.chunked && ctx.limits().sub_group) opt << " -DREQD_SG=" << ctx.limits().sub_group;
    kern = ctx.kernel("conv3d_winograd", p.chunked ? "conv3d_wino_chunked" : "conv3d_wino", opt.str());
    const size_t kwg = ctx.kernel_work_group(kern, where);
    if (!kwg || kwg >= size_t(lws)) break;
    int narrower = 1;
    while (size_t(narrower) * 2 <= kwg) narrower *= 2;
    if (narrower < 16) return false;  // too narrow to be worth it: the direct path
    lws = narrower;
    if (p.chunked) {
      ch = wino_chunks(lws, cob, w.cin, w.cout, local_avail(ctx));
      if (!ch.kc) return false;
    }
  }
  const size_t vbytes = npos * 4 * size_t(p.chunked ? ch.cc : w.cin) * sizeof(float);
  const size_t mbytes = p.chunked ? npos * 4 * size_t(ch.kc) * sizeof(float)
                                  : wino_local_bytes(m, w.cin, w.cout, cob) - vbytes;
  rt::set_args(kern, where.c_str(), in, w.wino, w.bias, residual ? residual->mem() : out.mem(), out,
               rt::LocalMem{vbytes}, rt::LocalMem{mbytes}, w.cin, D, H, W, w.cout, act_code(act),
               residual ? 1 : 0);
  const size_t ntx = size_t((W + m - 1) / m), nty = size_t((H + m - 1) / m), ntz = size_t((D + m - 1) / m);
  const size_t groups_x = (ntx + 3) / 4;
  ctx.launch(kern, {groups_x * size_t(lws), nty, ntz}, {size_t(lws), 1, 1},
             where + " winograd F(" + std::to_string(m) + ")" + (p.chunked ? " chunked" : p.cpu_layout ? " cpu layout" : ""));
  return true;
}

}  // namespace dvanet::ops::detail3d
