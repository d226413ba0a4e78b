// attention_block: the hourglass's windowed attention (docs/design.md, "Windowed attention") in three launches:
//   1. qkv = Linear(C -> 3C) over the token grid zero-padded to multiples of 4 in H and W, run as a
//      1x1x1 conv3d whose output plane is larger than its input (padded tokens get the bias);
//   2. cl/attention.cl: per (window, head) softmax(q k^T * scale + mask) v, cropped to {C,D,H,W};
//   3. final1x1 (1x1x1 conv3d with bias).
// The two intermediates are allocated per call.
#include <cmath>
#include <sstream>

#include "ops/op_util.hpp"

namespace dvanet::ops {
AttentionWeights attention_weights(rt::Context& ctx, const std::vector<float>& qkv_w, const std::vector<float>& qkv_b,
                                   const std::vector<float>& final_w, const std::vector<float>& final_b, int c,
                                   const std::string& name) {
  const int heads = 16;
  if (c < heads || c % heads != 0)
    throw InputError(name + ": attention channels " + std::to_string(c) + " must be a multiple of " +
                     std::to_string(heads));
  const size_t cc = size_t(c);
  auto expect = [&](const std::vector<float>& v, size_t n, const char* what) {
    if (v.size() != n)
      throw InputError(name + "." + what + " has " + std::to_string(v.size()) + " values, expected " +
                       std::to_string(n));
  };
  expect(qkv_w, 3 * cc * cc, "qkv_3d.weight");
  expect(qkv_b, 3 * cc, "qkv_3d.bias");
  expect(final_w, cc * cc, "final1x1.weight");
  expect(final_b, cc, "final1x1.bias");
  AttentionWeights w;
  w.c = c;
  w.heads = heads;
  w.name = name;
  w.qkv_plan = detail3d::plan_direct3d(ctx, 3 * c, 1, 1, "");
  w.final_plan = detail3d::plan_direct3d(ctx, c, 1, 1, "");
  w.half = weights_half(ctx);
  w.qkv_w = ctx.upload_values(detail3d::conv3d_pack(qkv_w, 3 * c, c, 1, w.qkv_plan.cob, false), w.half,
                              name + ".qkv_3d.weight");
  w.qkv_b = upload_floats(ctx, qkv_b, name + ".qkv_3d.bias");
  w.final_w = ctx.upload_values(detail3d::conv3d_pack(final_w, c, c, 1, w.final_plan.cob, false), w.half, name + ".final1x1.weight");
  w.final_b = upload_floats(ctx, final_b, name + ".final1x1.bias");
  return w;
}

void attention_block(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const AttentionWeights& w) {
  ctx.set_tag(w.name);
  const std::string where = w.name + " (attention " + in.shape_str() + ")";
  if (in.shape.size() != 4 || in.dim(0) != w.c)
    throw InputError(where + ": input must be {" + std::to_string(w.c) + ",D,H,W}");
  const int C = w.c, D = in.dim(1), H = in.dim(2), W = in.dim(3);
  if (D < 4 || D % 4 != 0) throw InputError(where + ": D = " + std::to_string(D) + " must be a positive multiple of 4");
  if (H < 1 || W < 1) throw InputError(where + ": empty input");
  if (out.shape != in.shape) throw InputError(where + ": output " + out.shape_str() + " must be " + in.shape_str());
  if (in.mem() == out.mem()) throw InputError(where + ": attention cannot run in place");
  if (w.heads < 1 || C % w.heads != 0) throw InputError(where + ": bad head count");
  check_precision(where, w.half, {&in, &out});
  const size_t es = w.half ? 2 : sizeof(float);
  const int hd = C / w.heads;
  const int Hp = (H + 3) / 4 * 4, Wp = (W + 3) / 4 * 4;
  const int pad_b = Hp - H, pad_r = Wp - W;
  // The original code masks only when both pads are non-zero (docs/design.md, "Attention mask rules").
  const int mask_on = (pad_b > 0 && pad_r > 0) ? 1 : 0;

  // Temporaries come from the context's scratch (shared by the three attention blocks, which run one
  // after another on the in-order queue), so a steady-state run allocates nothing.
  {
    rt::Tensor shape_only;
    shape_only.shape = {3 * C, D, Hp, Wp};
    detail3d::check_int_range(shape_only, where);
  }
  const rt::Buffer& qkv = ctx.scratch("attention.qkv", size_t(3) * C * D * Hp * Wp * es);
  detail3d::conv3d_run(ctx, in.mem(), C, D, H, W, qkv.get(), 3 * C, D, Hp, Wp, w.qkv_w, w.qkv_b, 1, 1, Act::None,
                     nullptr, where + " qkv_3d", w.qkv_plan, w.half);

  const rt::Buffer& att = ctx.scratch("attention.heads", size_t(C) * D * H * W * es);
  // The window in local memory where the device class takes it (GPUs; CPUs: no barrier, cl/attention.cl).
  const std::string opt = "-DHD=" + std::to_string(hd) + " -DUSE_LOCAL=" + (defaults(ctx).attention_local ? "1" : "0") + half_opt(w.half);
  cl_kernel k = ctx.kernel("attention", "attn_window", opt);
  const float scale = float(1.0 / std::sqrt(double(hd)));
  rt::set_args(k, where.c_str(), qkv, att, C, D, H, W, Hp, Wp, mask_on, scale);
  const size_t nwin = size_t(D / 4) * (Hp / 4) * (Wp / 4);
  ctx.launch(k, {nwin * 64, size_t(w.heads)}, {64, 1}, where + " windows");

  detail3d::conv3d_run(ctx, att.get(), C, D, H, W, out.mem(), C, D, H, W, w.final_w, w.final_b, 1, 1, Act::None,
                     nullptr, where + " final1x1", w.final_plan, w.half);
}

}  // namespace dvanet::ops
