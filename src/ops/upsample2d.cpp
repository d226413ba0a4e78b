// Bilinear upsampling (align_corners=True) and the fused depth regression (cl/upsample2d.cl).
#include <algorithm>
#include <string>

#include "ops/op_util.hpp"

namespace dvanet::ops {
void upsample_bilinear(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const std::string& name) {
  ctx.set_tag(name);
  const std::string where = "upsample_bilinear '" + name + "' (in " + in.shape_str() + ", out " + out.shape_str() + ")";
  if (in.shape.size() != 3 || out.shape.size() != 3 || in.dim(0) != out.dim(0))
    throw InputError(where + ": expected {C,h,w} -> {C,H,W}");
  const int C = in.dim(0), h = in.dim(1), w = in.dim(2), H = out.dim(1), W = out.dim(2);
  if (h <= 0 || w <= 0 || H <= 0 || W <= 0) throw InputError(where + ": empty tensor");
  cl_kernel k = ctx.kernel("upsample2d", "upsample_bilinear");
  rt::set_args(k, where.c_str(), in, out, C, h, w, H, W, ac_scale(h, H), ac_scale(w, W));
  ctx.launch(k, {size_t(W), size_t(H), size_t(C)}, local_size(ctx, {16, 4, 1}), where);
}

void depth_regression(rt::Context& ctx, const rt::Tensor& fatt, rt::Tensor& out, const Frame& frame) {
  ctx.set_tag("depth_regression");
  const std::string where = "depth_regression (F_att " + fatt.shape_str() + ", out " + out.shape_str() + ")";
  if (fatt.shape.size() != 3) throw InputError(where + ": F_att must be {C,h,w}");
  int H = 0, W = 0;
  if (out.shape.size() == 2) {
    H = out.dim(0);
    W = out.dim(1);
  } else if (out.shape.size() == 3 && out.dim(0) == 1) {
    H = out.dim(1);
    W = out.dim(2);
  } else {
    throw InputError(where + ": output must be {H,W}");
  }
  const int C = fatt.dim(0), h = fatt.dim(1), w = fatt.dim(2);
  if (C <= 0 || h <= 0 || w <= 0 || H <= 0 || W <= 0) throw InputError(where + ": empty tensor");
  const FrameAxis fy = frame_axis(h, H, frame.height, frame.y0, where + " rows");
  const FrameAxis fx = frame_axis(w, W, frame.height ? frame.width : 0, frame.x0, where + " columns");
  cl_kernel k = ctx.kernel("upsample2d", "depth_regression");
  rt::set_args(k, where.c_str(), fatt, out, C, h, w, H, W, fy.scale, fx.scale, fy.origin, fx.origin, fy.first,
               fx.first);
  ctx.launch(k, {size_t(W), size_t(H)}, local_size(ctx, {16, 4}), where);
}

}  // namespace dvanet::ops
