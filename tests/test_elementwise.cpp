// activation against double-precision references, including large magnitudes where exp overflows.
//
// Tolerance: OpenCL's exp is accurate to 3 ulp and the divisions to 2.5 ulp (full profile), so a
// few float32 ulp: atol 1e-6, rtol 2e-6. A wrong slope (LeakyReLU 0.1 instead of 0.01), SiLU vs
// sigmoid or a NaN for large |x| fails by far more.
#include <cstring>

#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

using dvanet::ops::Act;
namespace ops = dvanet::ops;

namespace {

std::vector<float> inputs() {
  auto v = dvt::randn(1001, 5, 4.0f);  // odd length: the range guard
  for (float x : {0.0f, -0.0f, 1e-30f, -1e-30f, 50.0f, -50.0f, 88.0f, -88.0f, 100.0f, -100.0f, 1e4f, -1e4f})
    v.push_back(x);
  return v;
}

}  // namespace

TEST_CASE("activation: every Act, out of place and in place") {
  auto& ctx = dvt::ctx();
  const auto x = inputs();
  const int n = int(x.size());
  for (Act a : {Act::None, Act::ReLU, Act::LeakyReLU, Act::SiLU, Act::Sigmoid}) {
    std::vector<double> r(x.size());
    for (size_t i = 0; i < x.size(); ++i) r[i] = dvt::act_ref(x[i], a);
    auto tin = ctx.from_host(x, {n}, "in");
    auto tout = ctx.tensor({n}, "out");
    ops::activation(ctx, tin, tout, a, "act");
    INFO("act " << int(a) << " out of place");
    DVT_CHECK_CLOSE(ctx.to_host(tout), r, 1e-6, 2e-6);
    ops::activation(ctx, tin, tin, a, "act in place");
    INFO("act " << int(a) << " in place");
    DVT_CHECK_CLOSE(ctx.to_host(tin), r, 1e-6, 2e-6);
  }
}

TEST_CASE("activation hand-derived values") {
  // sigmoid(0) = 1/2, SiLU(0) = 0, LeakyReLU(-2) = -0.02, ReLU(-2) = 0, SiLU(-100) ~ -3.7e-42 (0 in
  // float32 up to denormals), sigmoid(-100) ~ 3.7e-44 (same).
  auto& ctx = dvt::ctx();
  auto t = ctx.from_host({0.0f, -2.0f, -100.0f, 3.0f}, {4}, "x");
  auto o = ctx.tensor({4}, "o");
  ops::activation(ctx, t, o, Act::Sigmoid, "s");
  DVT_CHECK_CLOSE(ctx.to_host(o), std::vector<double>({0.5, 1 / (1 + std::exp(2.0)), 0.0, 1 / (1 + std::exp(-3.0))}),
                  1e-7, 1e-6);
  ops::activation(ctx, t, o, Act::LeakyReLU, "l");
  DVT_CHECK_CLOSE(ctx.to_host(o), std::vector<double>({0.0, -0.02, -1.0, 3.0}), 1e-7, 1e-6);
  ops::activation(ctx, t, o, Act::SiLU, "silu");
  DVT_CHECK_CLOSE(ctx.to_host(o), std::vector<double>({0.0, -2 / (1 + std::exp(2.0)), 0.0, 3 / (1 + std::exp(-3.0))}),
                  1e-7, 1e-6);
}

TEST_CASE("activation on a 3D tensor and shape mismatch") {
  auto& ctx = dvt::ctx();
  auto x = dvt::randn(3 * 5 * 7 * 9, 3);
  auto t = ctx.from_host(x, {3, 5, 7, 9}, "x");
  auto o = ctx.tensor({3, 5, 7, 9}, "o");
  ops::activation(ctx, t, o, Act::ReLU, "relu");
  std::vector<double> r(x.size());
  for (size_t i = 0; i < x.size(); ++i) r[i] = x[i] > 0 ? x[i] : 0;
  DVT_CHECK_CLOSE(ctx.to_host(o), r, 0.0, 0.0);
  auto bad = ctx.tensor({3, 5, 7, 8}, "bad");
  CHECK_THROWS_AS(ops::activation(ctx, t, bad, Act::ReLU, "bad"), dvanet::InputError);
}
