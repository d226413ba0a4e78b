// deconv3d (ConvTranspose3d k3 s2 p1 output_padding 1) vs dvt::deconv3d_ref (reference_ops.hpp), written as a
// SCATTER (each input voxel adds its 27 taps at o = 2*i - 1 + t, the definition of a transposed
// convolution), independent of the gather the kernel uses. Weights [cin][cout][3][3][3].
// Tolerance: |gpu - ref| <= 2e-5 + 1e-4 * |ref| for the fixtures; run_case (random weights, outputs
// O(1)) uses 5e-6 + 1e-6 * |ref|, about twice its largest error measured on PoCL 3.1 and Intel's CPU
// runtime (AMD EPYC, 2026-12-22: max |diff| 2.6e-6 over every tile and shape below).
#include <doctest/doctest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

using dvanet::ops::Act;
namespace ops = dvanet::ops;

namespace {

void run_case(int cin, int cout, int D, int H, int W, Act act, bool residual, unsigned seed) {
  auto& ctx = dvt::ctx();
  const auto in = dvt::randn(size_t(cin) * D * H * W, seed);
  const auto w = dvt::randn(size_t(cin) * cout * 27, seed + 1, 0.2f);
  const auto b = dvt::randn(size_t(cout), seed + 2, 0.5f);
  const std::vector<int> oshape = {cout, 2 * D, 2 * H, 2 * W};
  std::vector<float> res;
  if (residual) res = dvt::randn(size_t(cout) * 8 * D * H * W, seed + 3);
  const auto ref = dvt::deconv3d_ref(in, cin, D, H, W, w, b, cout, act, residual ? &res : nullptr);
  auto cw = ops::deconv3d_weights(ctx, w, b, cin, cout, "test.deconv3d");
  auto tin = ctx.from_host(in, {cin, D, H, W}, "in");
  auto tout = ctx.tensor(oshape, "out");
  dvanet::rt::Tensor tres;
  if (residual) tres = ctx.from_host(res, oshape, "res");
  ops::deconv3d(ctx, tin, tout, cw, act, residual ? &tres : nullptr);
  const auto got = ctx.to_host(tout);
  INFO("cin " << cin << " cout " << cout << " in " << D << "x" << H << "x" << W << " act " << int(act)
              << " residual " << residual);
  DVT_CHECK_CLOSE(got, ref, 5e-6, 1e-6);
}

}  // namespace

TEST_CASE("deconv3d odd shapes, every activation") {
  const Act acts[] = {Act::None, Act::ReLU, Act::LeakyReLU, Act::SiLU, Act::Sigmoid};
  unsigned seed = 1;
  for (Act a : acts) run_case(5, 7, 3, 5, 7, a, false, seed += 10);
  run_case(3, 5, 1, 1, 1, Act::None, false, 77);   // a single input voxel
  run_case(3, 6, 2, 3, 1, Act::None, false, 78);   // width 1
  run_case(4, 7, 2, 2, 9, Act::ReLU, false, 79);
}

TEST_CASE("deconv3d with residual (the hourglass's ReLU(conv5(a) + redir2(c2)))") {
  run_case(5, 7, 3, 5, 7, Act::ReLU, true, 200);
  run_case(16, 20, 2, 3, 5, Act::ReLU, true, 201);  // a full and a partial 16-channel block
  run_case(32, 16, 2, 3, 4, Act::LeakyReLU, true, 202);
}

// Every register tile (COB x XB, even XB) of the parity-class kernel (settings' override, the weights
// packed for it): all 8 output parity classes with 1, 2 and 4 (z tap, y tap) pairs, the far border
// where an odd row's t = 0 tap is left out (D, H >= 2 so both kinds of odd rows exist), the last x
// tile of a row masked (W not a multiple of XB/2) and an x tile reaching past the row, channel
// counts that do not fill the vector (cout 11 with COB 4 / 8 / 16, cout 3), and a single input column.
TEST_CASE("deconv3d parity classes, every register tile, borders and partial channel blocks") {
  const std::pair<int, int> tiles[] = {{4, 2}, {4, 8}, {8, 4}, {8, 8}, {8, 10}, {16, 4}, {16, 6}};
  unsigned seed = 600;
  for (const auto& t : tiles) {
    dvt::ScopedOps o([&](dvanet::rt::OpSettings& s) {
      s.conv3d_cob = t.first;
      s.conv3d_xb = t.second;
    });
    INFO("tile " << t.first << "x" << t.second);
    run_case(5, 11, 3, 4, 7, Act::LeakyReLU, true, seed += 10);
    run_case(7, 3, 2, 3, 5, Act::None, false, seed += 10);
    run_case(4, 9, 2, 2, 1, Act::ReLU, false, seed += 10);  // one input column: Wo = 2
  }
}

TEST_CASE("deconv3d is deterministic and rejects bad shapes") {
  auto& ctx = dvt::ctx();
  const int cin = 6, cout = 5, D = 2, H = 3, W = 5;
  const auto in = dvt::randn(size_t(cin) * D * H * W, 300);
  const auto w = dvt::randn(size_t(cin) * cout * 27, 301, 0.2f);
  auto cw = ops::deconv3d_weights(ctx, w, {}, cin, cout, "det");
  auto tin = ctx.from_host(in, {cin, D, H, W}, "in");
  auto a = ctx.tensor({cout, 2 * D, 2 * H, 2 * W}, "a");
  auto b = ctx.tensor({cout, 2 * D, 2 * H, 2 * W}, "b");
  ops::deconv3d(ctx, tin, a, cw, Act::None);
  ops::deconv3d(ctx, tin, b, cw, Act::None);
  const auto ha = ctx.to_host(a), hb = ctx.to_host(b);
  CHECK(ha == hb);
  DVT_CHECK_CLOSE(ha, dvt::deconv3d_ref(in, cin, D, H, W, w, {}, cout, Act::None, nullptr), 2e-5, 1e-4);
  auto wrong = ctx.tensor({cout, 2 * D, 2 * H, 2 * W - 1}, "wrong");
  CHECK_THROWS_AS(ops::deconv3d(ctx, tin, wrong, cw, Act::None), dvanet::InputError);
  auto bad_in = ctx.tensor({cin + 1, D, H, W}, "bad_in");
  CHECK_THROWS_AS(ops::deconv3d(ctx, bad_in, a, cw, Act::None), dvanet::InputError);
  CHECK_THROWS_AS(ops::deconv3d_weights(ctx, std::vector<float>(7), {}, cin, cout, "short"), dvanet::InputError);
}

// ---- PyTorch fixtures (tests/data/ops/deconv3d_*): ConvTranspose3d (no bias) -> BN eval, float64
// expected outputs; BN folded here in double along the weight's output axis (1).
TEST_CASE("deconv3d matches the PyTorch fixtures") {
  auto& ctx = dvt::ctx();
  for (const std::string name : {"deconv3d_k3_s2_bn", "deconv3d_k3_s2_bn_b"}) {
    INFO("fixture " << name);
    auto fx = [&](const std::string& f) { return dvt::data_path("ops/" + name + "/" + f); };
    const std::string params = fx("params.txt");
    const int cin = std::stoi(dvt::param(params, "cin")), cout = std::stoi(dvt::param(params, "cout"));
    REQUIRE(dvt::param(params, "bn") == "1");
    std::vector<int64_t> xs, ws;
    const auto x = dvanet::io::read_npy_f32(fx("x.npy"), &xs);
    const auto w = dvanet::io::read_npy_f32(fx("weight.npy"), &ws);
    REQUIRE(ws == std::vector<int64_t>{cin, cout, 3, 3, 3});
    REQUIRE(xs.size() == 5);
    const double eps = std::stod(dvt::param(params, "bn_eps"));
    const auto g = dvanet::io::read_npy_f32(fx("bn_gamma.npy"));
    const auto be = dvanet::io::read_npy_f32(fx("bn_beta.npy"));
    const auto mu = dvanet::io::read_npy_f32(fx("bn_mean.npy"));
    const auto var = dvanet::io::read_npy_f32(fx("bn_var.npy"));
    std::vector<float> wf(w.size()), bf(static_cast<size_t>(cout));
    for (int co = 0; co < cout; ++co) {
      const double f = double(g[co]) / std::sqrt(double(var[co]) + eps);
      for (int ci = 0; ci < cin; ++ci)
        for (int t = 0; t < 27; ++t) {
          const size_t i = (size_t(ci) * cout + co) * 27 + t;
          wf[i] = float(double(w[i]) * f);
        }
      bf[co] = float(double(be[co]) - double(mu[co]) * f);
    }
    const auto expected = dvanet::io::read_npy(fx("out.npy"));
    REQUIRE(expected.shape == std::vector<int64_t>{1, cout, 2 * xs[2], 2 * xs[3], 2 * xs[4]});
    auto cw = ops::deconv3d_weights(ctx, wf, bf, cin, cout, name);
    auto tin = ctx.from_host(x, {int(xs[1]), int(xs[2]), int(xs[3]), int(xs[4])}, "x");
    auto tout = ctx.tensor({cout, int(2 * xs[2]), int(2 * xs[3]), int(2 * xs[4])}, "out");
    ops::deconv3d(ctx, tin, tout, cw, Act::None);
    DVT_CHECK_CLOSE(ctx.to_host(tout), expected.data, 2e-5, 1e-4);
  }
}

