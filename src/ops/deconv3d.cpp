// deconv3d: ConvTranspose3d k3 s2 p1 output_padding 1 as a deterministic gather over the output's
// parity classes (cl/deconv3d.cl), tiled like conv3d (see conv3d.cpp) with an even number of x
// positions per work-item (the layer's plan: detail3d::plan_deconv3d; the per-layer table's `layer
// deconv3d` entry sets the tile of one layer, its only path is this kernel). Work-groups: conv3d_local (CPUs: 8 x-tiles of a row; GPUs: up to 32
// x-tiles of a row x rows, fitted to the device), so a GPU work-group's x axis lies in one output row
// and all its work-items take the same parity-class copy of the loop.
#include <sstream>

#include "ops/op_util.hpp"

namespace dvanet::ops {
namespace {
// PyTorch's [cin][cout][3][3][3] as the kernel's [cout/cob][tz*3 + ty][cin][tx][cob] (zeros in the
// missing channels of the last block).
std::vector<float> deconv3d_pack(const std::vector<float>& w, int cout, int cin, int cob) {
  const int ncb = (cout + cob - 1) / cob;
  std::vector<float> p(size_t(ncb) * cob * cin * 27, 0.0f);
  for (int ci = 0; ci < cin; ++ci)
    for (int co = 0; co < cout; ++co)
      for (int zy = 0; zy < 9; ++zy)
        for (int tx = 0; tx < 3; ++tx)
          p[(((size_t(co / cob) * 9 + zy) * cin + ci) * 3 + tx) * cob + co % cob] =
              w[(size_t(ci) * cout + co) * 27 + zy * 3 + tx];
  return p;
}

}  // namespace

ConvWeights deconv3d_weights(rt::Context& ctx, const std::vector<float>& w, const std::vector<float>& bias, int cin,
                             int cout, const std::string& name) {
  if (cout < 1 || cin < 1) throw InputError(name + ": deconv3d channels must be positive");
  if (w.size() != size_t(cin) * cout * 27)
    throw InputError(name + ": deconv3d weight has " + std::to_string(w.size()) + " values, expected " +
                     std::to_string(cin) + "x" + std::to_string(cout) + "x3x3x3");
  ConvWeights cw;
  cw.plan.key = rt::layer_key("deconv3d", cin, cout, 3, 2);
  cw.plan.direct = detail3d::plan_deconv3d(ctx, cin, cout);
  const auto packed = deconv3d_pack(w, cout, cin, cw.plan.direct.cob);
  const auto b = detail3d::bias_or_zeros(bias, cout, name);
  return detail3d::upload_weights(ctx, std::move(cw), packed, b, cin, cout, 3, 2, name);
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

  const DirectPlan& t = w.plan.direct;
  const int ncb = (w.cout + t.cob - 1) / t.cob;
  const size_t expect = size_t(ncb) * t.cob * w.cin * 27 * (w.half ? 2 : sizeof(float));
  check_weight_bytes(where, w.weight, expect);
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
