// softmax_d_multiply (cl/softmax_d.cl): C_tda = C_agg * softmax_d(att).
#include <algorithm>

#include "ops/op_util.hpp"

namespace dvanet::ops {
namespace {
}
namespace detail3d {
void check_int_range(const rt::Tensor& t, const std::string& where);  // conv3d.cpp
}

void softmax_d_multiply(rt::Context& ctx, const rt::Tensor& in, const rt::Tensor& att, rt::Tensor& out,
                        const std::string& name) {
  ctx.set_tag(name);
  const std::string where = name + " (softmax_d_multiply " + in.shape_str() + " * " + att.shape_str() + ")";
  if (in.shape.size() != 4) throw InputError(where + ": input must be {C,D,H,W}");
  const int C = in.dim(0), D = in.dim(1), H = in.dim(2), W = in.dim(3);
  if (C < 1 || D < 1 || H < 1 || W < 1) throw InputError(where + ": empty input");
  if (att.shape != std::vector<int>{1, D, H, W}) throw InputError(where + ": att must be " + rt::shape_str({1, D, H, W}));
  if (out.shape != in.shape) throw InputError(where + ": output " + out.shape_str() + " must be " + in.shape_str());
  if (att.mem() == out.mem()) throw InputError(where + ": output cannot alias att");  // (it may alias in)
  detail3d::check_int_range(in, where);
  check_precision(where, in.half(), {&att, &out});
  // CPU: 8 pixels per work-item as vector lanes, all channels of them in one work-item (the softmax
  // statistics computed once per pixel, not once per channel); GPU: one pixel and one channel per
  // work-item. CG is a build option, fixed per device type (C = 32 in the network); the kernel takes
  // the last group's remainder at run time.
  const int xv = defaults(ctx).softmax_xv, cg = defaults(ctx).softmax_cg;
  cl_kernel k = ctx.kernel("softmax_d", "softmax_d_multiply",
                           "-DXV=" + std::to_string(xv) + " -DCG=" + std::to_string(cg) + half_opt(in.half()));
  rt::set_args(k, where.c_str(), in, att, out, C, D, H, W);
  const std::vector<size_t> local = class_local(ctx, {4, 1, 1}, {32, 4, 1});
  ctx.launch(k, {size_t((W + xv - 1) / xv), size_t(H), size_t((C + cg - 1) / cg)}, local, where);
}

}  // namespace dvanet::ops
