// upsample_trilinear and the fused disparity regression (cl/regression.cl).
#include <algorithm>
#include <sstream>

#include "ops/op_util.hpp"

namespace dvanet::ops {
namespace detail3d {
void check_int_range(const rt::Tensor& t, const std::string& where);  // conv3d.cpp
}

namespace {
std::vector<size_t> local3d(const rt::Context& ctx) {
  return class_local(ctx, {16, 1, 1}, {32, 4, 1});  // fixed: PoCL generates code per local size
}
}  // namespace

void upsample_trilinear(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const std::string& name) {
  ctx.set_tag(name);
  const std::string where = name + " (upsample_trilinear " + in.shape_str() + " -> " + out.shape_str() + ")";
  if (in.shape.size() != 4 || out.shape.size() != 4 || in.dim(0) != out.dim(0))
    throw InputError(where + ": input and output must be {C,D,H,W} with the same C");
  const int C = in.dim(0), d = in.dim(1), h = in.dim(2), w = in.dim(3);
  const int D = out.dim(1), H = out.dim(2), W = out.dim(3);
  if (C < 1 || d < 1 || h < 1 || w < 1 || D < 1 || H < 1 || W < 1) throw InputError(where + ": empty tensor");
  if (in.mem() == out.mem()) throw InputError(where + ": cannot run in place");
  detail3d::check_int_range(out, where);
  check_precision(where, false, {&out});  // the input may be half, the output is float32
  cl_kernel k = ctx.kernel("regression", "upsample_trilinear", half_opt(in.half()));
  rt::set_args(k, where.c_str(), in, out, C, d, h, w, D, H, W, ac_scale(d, D), ac_scale(h, H), ac_scale(w, W));
  ctx.launch(k, {size_t(W), size_t(H), size_t(C) * size_t(D)}, local3d(ctx), where);
}

void disparity_regression(rt::Context& ctx, const rt::Tensor& logits, int maxdisp, rt::Tensor& disp, rt::Tensor* prob,
                          const std::string& name, rt::Tensor* conf, const Frame& frame) {
  ctx.set_tag(name);
  const std::string where = name + " (disparity_regression " + logits.shape_str() + " -> " + disp.shape_str() +
                            ", maxdisp " + std::to_string(maxdisp) + ")";
  if (logits.shape.size() != 4 || logits.dim(0) != 1) throw InputError(where + ": logits must be {1,D,h,w}");
  const int DL = logits.dim(1), h = logits.dim(2), w = logits.dim(3);
  if (DL < 1 || h < 1 || w < 1) throw InputError(where + ": empty logits");
  if (DL > 1024) throw InputError(where + ": more than 1024 disparity planes are not supported");
  if (maxdisp < 1) throw InputError(where + ": maxdisp must be positive");
  if (disp.shape.size() != 2) throw InputError(where + ": disparity output must be {H,W}");
  const int H = disp.dim(0), W = disp.dim(1);
  if (H < 1 || W < 1) throw InputError(where + ": empty output");
  if (prob && prob->shape != std::vector<int>{maxdisp, H, W})
    throw InputError(where + ": probability output " + prob->shape_str() + " must be " +
                     rt::shape_str({maxdisp, H, W}));
  if (prob) detail3d::check_int_range(*prob, where);
  if (conf && conf->shape != std::vector<int>{H, W})
    throw InputError(where + ": confidence output " + conf->shape_str() + " must be " + rt::shape_str({H, W}));
  check_precision(where, false, {&disp, prob, conf});  // the logits may be half, the outputs are float32
  std::ostringstream opt;
  // Pixels per work-item as vector lanes (CPUs 8: vectorized exp; GPUs one).
  const int xv = defaults(ctx).regression_xv;
  // GPUs: one pixel per work-item, the planes streamed per pass (no per-pixel array: cl/regression.cl).
  opt << "-DDL=" << DL << " -DXV=" << xv << (xv == 1 ? " -DSTREAM=1" : "") << half_opt(logits.half());
  const FrameAxis fy = frame_axis(h, H, frame.height, frame.y0, where + " rows");
  const FrameAxis fx = frame_axis(w, W, frame.height ? frame.width : 0, frame.x0, where + " columns");
  cl_kernel k = ctx.kernel("regression", "disparity_regression", opt.str());
  rt::set_args(k, where.c_str(), logits, disp, prob ? prob->mem() : disp.mem(), h, w, maxdisp, H, W,
               ac_scale(DL, maxdisp), fy.scale, fx.scale, prob ? 1 : 0, conf ? conf->mem() : disp.mem(), conf ? 1 : 0,
               fy.origin, fx.origin, fy.first, fx.first);
  const size_t nx = size_t((W + xv - 1) / xv);
  const std::vector<size_t> local = class_local(ctx, {4, 1}, {32, 4});
  ctx.launch(k, {nx, size_t(H)}, local, where);
}

}  // namespace dvanet::ops
