// deconv3d: ConvTranspose3d k3 s2 p1 output_padding 1 as a deterministic gather (cl/deconv3d.cl),
// tiled like conv3d (see conv3d.cpp) with an even number of x positions per work-item; the per-layer
// table's `layer deconv3d` entry sets the tile of one layer (its only path is this kernel).
#include <sstream>

#include "ops/op_util.hpp"

namespace dvanet::ops {
ConvWeights deconv3d_weights(rt::Context& ctx, const std::vector<float>& w, const std::vector<float>& bias, int cin,
                             int cout, const std::string& name) {
  if (cout < 1 || cin < 1) throw InputError(name + ": deconv3d channels must be positive");
  if (w.size() != size_t(cin) * cout * 27)
    throw InputError(name + ": deconv3d weight has " + std::to_string(w.size()) + " values, expected " +
                     std::to_string(cin) + "x" + std::to_string(cout) + "x3x3x3");
  const auto t = detail3d::conv3d_tile(ctx, cout, true, rt::layer_key("deconv3d", cin, cout, 3, 2));
  const auto packed = detail3d::conv3d_pack(w, cout, cin, 27, t.cob, true);
  const auto b = detail3d::bias_or_zeros(bias, cout, name);
  return detail3d::upload_weights(ctx, ConvWeights{}, packed, b, cin, cout, 3, 2, name);
}

void deconv3d(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
              const rt::Tensor* residual) {
  const std::string where = detail3d::begin_layer(ctx, in, out, w, "deconv3d");
  const int D = in.dim(1), H = in.dim(2), W = in.dim(3);
  if (D < 1 || H < 1 || W < 1) throw InputError(where + ": empty input");
  const std::vector<int> oshape = {w.cout, 2 * D, 2 * H, 2 * W};
  detail3d::check_output(in, out, residual, oshape, "deconv3d", where);
  detail3d::check_int_range(out, where);
  check_precision(where, w.half, {&in, &out, residual});

  const auto t = detail3d::conv3d_tile(ctx, w.cout, true, rt::layer_key("deconv3d", w.cin, w.cout, 3, 2));
  const int ncb = (w.cout + t.cob - 1) / t.cob;
  const size_t expect = size_t(ncb) * t.cob * w.cin * 27 * (w.half ? 2 : sizeof(float));
  if (w.weight.bytes() != expect)
    throw InputError(where + ": weight buffer has " + std::to_string(w.weight.bytes()) + " bytes, expected " +
                     std::to_string(expect) + " (not uploaded by deconv3d_weights?)");
  std::ostringstream opt;
  opt << "-DCOB=" << t.cob << " -DXB=" << t.xb << half_opt(w.half);
  cl_kernel k = ctx.kernel("deconv3d", "deconv3d", opt.str());
  rt::set_args(k, where.c_str(), in, w.weight, w.bias, residual ? residual->mem() : out.mem(), out, w.cin, D, H, W,
               w.cout, act_code(act), residual ? 1 : 0);
  const size_t nxt = size_t((2 * W + t.xb - 1) / t.xb);
  const size_t rows = size_t(4) * D * H;
  ctx.launch(k, {nxt, size_t(ncb), rows}, detail3d::conv3d_local(ctx, nxt, rows), where);
}

}  // namespace dvanet::ops
