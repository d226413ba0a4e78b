// Squeeze-excitation (cl/se.cl): per-channel mean (one work-group per channel, tree reduction; CPUs sum
// float8 vectors of contiguous chunks, GPUs strided scalars), then
// fc1 + SiLU and fc2 + sigmoid in one work-group. The means are staged in the output buffer.
#include <algorithm>
#include <string>

#include "ops/op_util.hpp"

namespace dvanet::ops {

SEWeights se_weights(rt::Context& ctx, const std::vector<float>& w1, const std::vector<float>& b1,
                     const std::vector<float>& w2, const std::vector<float>& b2, int c, int sq, const std::string& name) {
  const std::string where = "SE weights '" + name + "'";
  if (c <= 0 || sq <= 0)
    throw InputError(where + ": channels " + std::to_string(c) + ", squeezed " + std::to_string(sq));
  const size_t n = size_t(c) * sq;
  if (w1.size() != n || b1.size() != size_t(sq) || w2.size() != n || b2.size() != size_t(c))
    throw InputError(where + ": sizes fc1 " + std::to_string(w1.size()) + "/" + std::to_string(b1.size()) + ", fc2 " +
                     std::to_string(w2.size()) + "/" + std::to_string(b2.size()) + ", expected fc1 [" +
                     std::to_string(sq) + "x" + std::to_string(c) + "]/" + std::to_string(sq) + ", fc2 [" +
                     std::to_string(c) + "x" + std::to_string(sq) + "]/" + std::to_string(c));
  SEWeights s;
  s.c = c;
  s.sq = sq;
  s.name = name;
  auto up = [&](const std::vector<float>& v, const std::string& what) { return upload_floats(ctx, v, where + " " + what); };
  s.w1 = up(w1, "fc1.weight");
  s.b1 = up(b1, "fc1.bias");
  s.w2 = up(w2, "fc2.weight");
  s.b2 = up(b2, "fc2.bias");
  return s;
}

void squeeze_excite(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& scale, const SEWeights& w,
                    const SEFrame* frame) {
  ctx.set_tag(w.name);
  const std::string where = "SE '" + w.name + "' (in " + in.shape_str() + ", scale " + scale.shape_str() + ")";
  if (in.shape.size() != 3 || in.dim(0) != w.c)
    throw InputError(where + ": input must be {" + std::to_string(w.c) + ",H,W}");
  if (scale.numel() != size_t(w.c)) throw InputError(where + ": scale must hold " + std::to_string(w.c) + " values");
  const int HW = in.dim(1) * in.dim(2);
  if (HW <= 0) throw InputError(where + ": empty input");
  const auto& lim = ctx.limits();
  // GPUs: 64 work-items per channel, strided (coalesced). CPUs: 16, each summing a contiguous chunk in
  // float8 vectors (op_layers --se 768:64:128, AMD EPYC, 2 cores: PoCL 2.9-5.0 -> 0.8-1.4 ms, Intel's
  // runtime 6.4-6.6 -> 1.9-2.1 ms against the scalar chunks of 64 work-items; bench/RESULTS.md).
  size_t cap = std::min<size_t>(size_t(defaults(ctx).se_lanes), lim.max_work_group);
  if (!lim.max_work_item_sizes.empty()) cap = std::min(cap, lim.max_work_item_sizes[0]);
  size_t ls = 1;
  while (ls * 2 <= cap) ls *= 2;
  const std::string mopts = "-DLS=" + std::to_string(ls) + " -DCONTIG=" + std::to_string(defaults(ctx).se_contig);
  const int H = in.dim(1), W = in.dim(2);
  if (frame) {
    const SEFrame& f = *frame;
    for (const rt::Tensor* t : {f.given, static_cast<const rt::Tensor*>(f.share)})
      if (t && (t->half() || t->numel() < size_t(f.offset) + size_t(w.c) || f.offset < 0))
        throw InputError(where + ": the frame's means must hold float " + std::to_string(w.c) + " values from " +
                         std::to_string(f.offset) + ", not " + t->shape_str());
    if (f.share && (f.y0 < 0 || f.y0 > f.y1 || f.y1 > H || f.x0 < 0 || f.x0 > f.x1 || f.x1 > W || !(f.count > 0)))
      throw InputError(where + ": share window rows [" + std::to_string(f.y0) + ", " + std::to_string(f.y1) +
                       "), columns [" + std::to_string(f.x0) + ", " + std::to_string(f.x1) + ") outside the plane");
    if (f.share) {
      cl_kernel ks = ctx.kernel("se", "se_window_share", mopts);
      rt::set_args(ks, where.c_str(), in, *f.share, f.offset, w.c, H, W, f.y0, f.y1, f.x0, f.x1, float(f.count));
      ctx.launch(ks, {ls, size_t(w.c)}, {ls, 1}, where + " share");
    }
  }
  const bool given = frame && frame->given;
  if (!given) {
    cl_kernel km = ctx.kernel("se", "se_mean", mopts);
    rt::set_args(km, where.c_str(), in, scale, w.c, HW);
    ctx.launch(km, {ls, size_t(w.c)}, {ls, 1}, where + " mean");
  }

  cl_kernel kf = ctx.kernel("se", "se_fc", "-DSQ=" + std::to_string(w.sq));
  const size_t kwg = ctx.kernel_work_group(kf, where);
  size_t L = std::min<size_t>({256, lim.max_work_group, kwg ? kwg : 1});
  if (!lim.max_work_item_sizes.empty()) L = std::min(L, lim.max_work_item_sizes[0]);
  L = std::max<size_t>(1, L);
  rt::set_args(kf, where.c_str(), scale, given ? frame->given->mem() : scale.mem(), given ? frame->offset : 0, w.w1,
               w.b1, w.w2, w.b2, w.c);
  ctx.launch(kf, {L}, {L}, where + " fc");
}

}  // namespace dvanet::ops
