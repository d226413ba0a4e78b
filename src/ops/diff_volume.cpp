// Group-wise difference cost volume with the optional fused channel-attention multiply (cl/diff_volume.cl).
#include <algorithm>
#include <string>

#include "ops/op_util.hpp"

namespace dvanet::ops {
void diff_volume(rt::Context& ctx, const rt::Tensor& fl, const rt::Tensor& fr, const rt::Tensor* att,
                 rt::Tensor& out) {
  ctx.set_tag("diff_volume");
  const std::string where = "diff_volume (FL " + fl.shape_str() + ", FR " + fr.shape_str() +
                            (att ? ", att " + att->shape_str() : std::string()) + ", out " + out.shape_str() + ")";
  if (fl.shape.size() != 3 || fl.shape != fr.shape) throw InputError(where + ": FL and FR must be the same {C,h,w}");
  if (out.shape.size() != 4) throw InputError(where + ": output must be {G,D,h,w}");
  const int C = fl.dim(0), h = fl.dim(1), w = fl.dim(2);
  const int G = out.dim(0), D = out.dim(1);
  if (G <= 0 || C % G != 0) throw InputError(where + ": " + std::to_string(C) + " channels are not divisible into " +
                                             std::to_string(G) + " groups");
  if (out.dim(2) != h || out.dim(3) != w) throw InputError(where + ": output plane must be " + std::to_string(h) + "x" + std::to_string(w));
  if (D <= 0) throw InputError(where + ": no disparity planes");
  if (att && att->shape != std::vector<int>{G, h, w})
    throw InputError(where + ": att must be " + rt::shape_str({G, h, w}));
  if (out.numel() > size_t(0x7fffffff) || fl.numel() > size_t(0x7fffffff)) throw InputError(where + ": tensor too large");
  check_precision(where, false, {&fl, &fr, att});  // the features are float32; out may be either
  // VX x positions per work-item as one vector where the device class takes it (CPUs), else one.
  const int vx = defaults(ctx).volume_vx;
  cl_kernel k = ctx.kernel("diff_volume", "diff_volume",
                           std::string("-DHAS_ATT=") + (att ? "1" : "0") + " -DVX=" + std::to_string(vx) + half_opt(out.half()));
  rt::set_args(k, where.c_str(), fl, fr, att ? att->buf : fl.buf, out, G, C / G, D, h, w);
  ctx.launch(k, {(size_t(w) + vx - 1) / vx, size_t(h), size_t(G)}, local_size(ctx, {16, 4, 1}), where);
}

}  // namespace dvanet::ops
