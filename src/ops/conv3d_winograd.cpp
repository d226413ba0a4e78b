// conv3d, 3x3x3 stride 1: Winograd F(2x2x2, 3x3x3) (cl/conv3d_winograd.cl).
//
// The weights are transformed once at upload, U = G g G^T along the three axes, in double and rounded
// once to float, and packed [64][cout/cob][cin][cob]. One launch per layer: a work-group transforms
// NT tiles of input into local memory, multiplies them with U (one GEMM register tile per Winograd
// position and channel block) and transforms the products back, with bias, residual and activation.
// NT = 4 tiles (the lanes of the transforms' float4 vectors). The local-memory block is
// 64 * 4 * (cin + cout rounded up to cob) floats (64 KB at 32 -> 32 channels, 256 KB at 128 -> 128);
// when the device's local memory cannot hold it (most GPUs have 32-64 KB), or the kernel cannot run
// LWS work-items, the caller falls back to the direct kernel.
#include <array>
#include <sstream>
#include <string>

#include "ops/op_util.hpp"

namespace dvanet::ops::detail3d {

int wino_cob(const rt::Context& ctx, int cout) {
  if (ctx.limits().is_cpu) return cout >= 16 ? 16 : 4;
  return cout >= 8 ? 8 : 4;
}

std::vector<float> wino_transform(const std::vector<float>& w, int cout, int cin, int cob) {
  static const double G[4][3] = {{1, 0, 0}, {0.5, 0.5, 0.5}, {0.5, -0.5, 0.5}, {0, 0, 1}};
  const int ncb = (cout + cob - 1) / cob;
  std::vector<float> u(size_t(64) * ncb * cin * cob, 0.0f);
  for (int co = 0; co < cout; ++co)
    for (int ci = 0; ci < cin; ++ci) {
      const float* g = w.data() + (size_t(co) * cin + ci) * 27;
      // Along x, then y, then z, each 3 -> 4.
      double gx[3][3][4], gy[3][4][4], gz[4][4][4];
      for (int z = 0; z < 3; ++z)
        for (int y = 0; y < 3; ++y)
          for (int c = 0; c < 4; ++c) {
            double s = 0;
            for (int x = 0; x < 3; ++x) s += G[c][x] * g[(z * 3 + y) * 3 + x];
            gx[z][y][c] = s;
          }
      for (int z = 0; z < 3; ++z)
        for (int b = 0; b < 4; ++b)
          for (int c = 0; c < 4; ++c) {
            double s = 0;
            for (int y = 0; y < 3; ++y) s += G[b][y] * gx[z][y][c];
            gy[z][b][c] = s;
          }
      for (int a = 0; a < 4; ++a)
        for (int b = 0; b < 4; ++b)
          for (int c = 0; c < 4; ++c) {
            double s = 0;
            for (int z = 0; z < 3; ++z) s += G[a][z] * gy[z][b][c];
            gz[a][b][c] = s;
          }
      for (int t = 0; t < 64; ++t) {
        const size_t dst = ((size_t(t) * ncb + co / cob) * cin + ci) * cob + co % cob;
        u[dst] = float(gz[t / 16][(t / 4) % 4][t % 4]);
      }
    }
  return u;
}

namespace {

struct WinoConfig {
  int nt = 0;  // tiles per work-group (4); 0: the block does not fit the device
  int lws = 0;
  size_t local_bytes = 0;
};

WinoConfig wino_config(const rt::Context& ctx, int cin, int cout, int cob) {
  const auto& lim = ctx.limits();
  WinoConfig c;
  c.lws = ctx.tuning().winograd_lws ? ctx.tuning().winograd_lws : lim.is_cpu ? 128 : 64;
  if (lim.max_work_group && size_t(c.lws) > lim.max_work_group) c.lws = int(lim.max_work_group);
  if (!lim.max_work_item_sizes.empty() && size_t(c.lws) > lim.max_work_item_sizes[0])
    c.lws = int(lim.max_work_item_sizes[0]);
  const int coutp = (cout + cob - 1) / cob * cob;
  // Leave 1 KB of local memory for the implementation (some drivers reserve a little).
  const uint64_t avail = lim.local_mem > 1024 ? lim.local_mem - 1024 : 0;
  const size_t bytes = size_t(64) * 4 * size_t(cin + coutp) * sizeof(float);
  if (bytes <= avail) {
    c.nt = 4;
    c.local_bytes = bytes;
  }
  return c;
}

}  // namespace

bool conv3d_wino_run(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, const ConvWeights& w, Act act,
                     const rt::Tensor* residual, const std::string& where) {
  if (!w.wino || w.k != 3 || w.stride != 1) return false;
  const int cob = w.wino_cob;
  const int D = in.dim(1), H = in.dim(2), W = in.dim(3);
  const WinoConfig c = wino_config(ctx, w.cin, w.cout, cob);
  if (c.nt == 0 || c.lws < 1) return false;
  const size_t ncb = size_t((w.cout + cob - 1) / cob);
  if (w.wino.bytes() != size_t(64) * ncb * cob * w.cin * sizeof(float))
    throw InputError(where + ": Winograd weight buffer has " + std::to_string(w.wino.bytes()) + " bytes, expected " +
                     std::to_string(size_t(64) * ncb * cob * w.cin * sizeof(float)));
  std::ostringstream opt;
  opt << "-DCOB=" << cob << " -DLWS=" << c.lws;
  cl_kernel kern = ctx.kernel("conv3d_winograd", "conv3d_wino", opt.str());
  size_t kwg = 0;
  rt::check(clGetKernelWorkGroupInfo(kern, ctx.device(), CL_KERNEL_WORK_GROUP_SIZE, sizeof(kwg), &kwg, nullptr),
            "clGetKernelWorkGroupInfo", where);
  if (kwg && kwg < size_t(c.lws)) return false;
  rt::set_args(kern, where.c_str(), in, w.wino, w.bias, residual ? residual->mem() : out.mem(), out,
               rt::LocalMem{size_t(64) * c.nt * w.cin * sizeof(float)},
               rt::LocalMem{c.local_bytes - size_t(64) * c.nt * w.cin * sizeof(float)}, w.cin, D, H, W, w.cout,
               static_cast<int>(act), residual ? 1 : 0);
  const size_t ntx = size_t((W + 1) / 2), nty = size_t((H + 1) / 2), ntz = size_t((D + 1) / 2);
  const size_t groups_x = (ntx + size_t(c.nt) - 1) / size_t(c.nt);
  ctx.launch(kern, {groups_x * size_t(c.lws), nty, ntz}, {size_t(c.lws), 1, 1}, where + " winograd");
  return true;
}

}  // namespace dvanet::ops::detail3d
