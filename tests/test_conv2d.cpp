// conv2d (direct kernels and im2col + CLBlast) and fold_batchnorm against naive CPU references.
//
// Tolerance: outputs are O(1) (weights scaled by 1/sqrt(fan-in)); float32 accumulation of n products
// has a random-walk error growing like sqrt(n), so |a-b| <= atol + rtol*|b| with
// atol = kAtol * max(1, sqrt(n/64)) and rtol = kRtol (n = cin/groups*k*k), against the double CPU
// reference. Measured (DVANET_TEST_TOL_REPORT=1, every check of this file, PoCL 3.1 and Intel's CPU
// runtime 2026.2 on an AMD EPYC, 2026-12-23): the worst check used 5.9 % of the former bars
// (1e-5 / 1e-4), i.e. an error of 0.059 * (1e-5 + 1e-4 |b|); the bars below are 0.12x those, so the
// worst check uses ~49 % of them (about twice the measured error). The PyTorch-fixture checks (against
// PyTorch's float32 outputs, atol scaled by the output's magnitude) used 0.77 % of the same former
// bars: theirs are 0.015x, ~51 % used. A wrong tap, channel, bias, activation or offset gives
// errors of order 0.1 to 1.
#include <sys/resource.h>

#include <chrono>
#include <cstdlib>
#include <string>

#include "io/npy.hpp"
#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

using dvanet::ops::Act;
using dvt::act_name;
namespace ops = dvanet::ops;

namespace {

// The bars of the header comment (measured 2026-12-23; ~2x the worst measured error).
constexpr double kAtol = 1.2e-6, kRtol = 1.2e-5;        // vs the double CPU reference
constexpr double kFixAtol = 1.5e-7, kFixRtol = 1.5e-6;  // vs the PyTorch fixtures' float32 outputs

namespace rt = dvanet::rt;

// Selects the conv2d path of the shared context for one scope.
struct PathScope : dvt::ScopedOps {
  explicit PathScope(rt::Conv2dPath p) : ScopedOps([p](rt::OpSettings& o) { o.conv2d_path = p; }) {}
};
// Sets the direct kernels' register tile (VW, XV) for one scope.
struct VecScope : dvt::ScopedOps {
  VecScope(int vw, int xv) : ScopedOps([vw, xv](rt::OpSettings& o) {
    o.conv2d_vw = vw;
    o.conv2d_xv = xv;
  }) {}
};

struct Case {
  int cin, cout, H, W, k, s, groups;
  Act act;
  bool residual, scale;
};

// Runs one case on the device with the current path settings and checks it against dvt::conv2d_ref.
void run_case(const Case& c, unsigned seed) {
  auto& ctx = dvt::ctx();
  const int cig = c.cin / c.groups;
  const int n_acc = cig * c.k * c.k;
  const float wscale = 1.0f / std::sqrt(float(n_acc));
  const int Ho = ops::conv_out(c.H, c.k, c.s), Wo = ops::conv_out(c.W, c.k, c.s);
  auto in = dvt::randn(size_t(c.cin) * c.H * c.W, seed);
  auto w = dvt::randn(size_t(c.cout) * n_acc, seed + 1, wscale);
  auto b = dvt::randn(size_t(c.cout), seed + 2, 0.5f);
  auto res = dvt::randn(size_t(c.cout) * Ho * Wo, seed + 3);
  auto sc = dvt::randn(size_t(c.cin), seed + 4, 0.5f);
  for (auto& v : sc) v += 1.0f;

  auto cw = ops::conv2d_weights(ctx, w, b, c.cout, c.cin, c.k, c.s, c.groups, "test");
  auto tin = ctx.from_host(in, {c.cin, c.H, c.W}, "in");
  auto tout = ctx.tensor({c.cout, Ho, Wo}, "out");
  auto tres = ctx.from_host(res, {c.cout, Ho, Wo}, "res");
  auto tsc = ctx.from_host(sc, {c.cin}, "scale");
  ops::conv2d(ctx, tin, tout, cw, c.act, c.residual ? &tres : nullptr, c.scale ? &tsc : nullptr);
  auto got = ctx.to_host(tout);
  auto ref = dvt::conv2d_ref(in, c.cin, c.H, c.W, w, b, c.cout, c.k, c.s, c.groups, c.act, c.residual ? &res : nullptr,
                      c.scale ? &sc : nullptr);
  const double atol = kAtol * std::max(1.0, std::sqrt(n_acc / 64.0)), rtol = kRtol;
  INFO("case cin " << c.cin << " cout " << c.cout << " " << c.H << "x" << c.W << " k" << c.k << " s" << c.s << " g"
                   << c.groups << " act " << act_name(c.act) << " residual " << c.residual << " scale " << c.scale
                   << " path " << rt::to_string(ctx.settings().ops.conv2d_path) << " vec "
                   << (ctx.settings().ops.conv2d_vw ? std::to_string(ctx.settings().ops.conv2d_vw) + "," +
                                                          std::to_string(ctx.settings().ops.conv2d_xv)
                                                    : std::string("default")));
  DVT_CHECK_CLOSE(got, ref, atol, rtol);
}

// The cases are grouped so that few kernel variants (-D option sets) are needed, since every variant
// costs a device compile on the first run: they reuse the (K, stride, act) combinations of the
// PyTorch fixtures below; residual and in_scale get their own few variants.
// Dense: odd shapes, every kernel size of the network, strides 1 and 2.
std::vector<Case> dense_cases() {
  return {
      {5, 7, 13, 27, 3, 1, 1, Act::SiLU, true, true},
      {7, 5, 1, 1, 3, 1, 1, Act::SiLU, true, true},  // 1x1 image
      {5, 7, 13, 27, 3, 2, 1, Act::ReLU, false, false},
      {5, 7, 14, 28, 3, 2, 1, Act::ReLU, false, false},
      {5, 7, 13, 27, 5, 1, 1, Act::LeakyReLU, false, false},
      {5, 7, 13, 27, 7, 1, 1, Act::SiLU, false, false},
      {32, 32, 11, 37, 7, 1, 1, Act::SiLU, false, false},  // first_conv.1 geometry, full cout tiles
      {5, 7, 13, 27, 9, 1, 1, Act::LeakyReLU, false, false},
      {3, 32, 13, 27, 9, 1, 1, Act::SiLU, false, false},  // first_conv.0 geometry
      {5, 7, 13, 27, 1, 2, 1, Act::SiLU, false, false},   // 1x1 stride 2 (dense kernel)
  };
}
// Pointwise (1x1 stride 1, the GEMM-like kernel): residual + in_scale as in MBConv's project conv.
std::vector<Case> pointwise_cases() {
  return {
      {5, 7, 13, 27, 1, 1, 1, Act::None, true, true},
      {48, 20, 9, 17, 1, 1, 1, Act::None, true, true},  // project-like, cout not a tile multiple
      {7, 13, 5, 3, 1, 1, 1, Act::None, true, true},    // fewer pixels than one tile
      {5, 7, 13, 27, 1, 1, 1, Act::SiLU, false, false},
      {16, 96, 9, 17, 1, 1, 1, Act::SiLU, false, false},  // expand-like
      {5, 7, 13, 27, 1, 1, 1, Act::Sigmoid, true, false},
  };
}
// Depthwise k3/k5/k7, strides 1 and 2 (the network: k5 s2, k5 s1, k3 s2, k3 s1, all SiLU; the other
// activations share the epilogue code checked by the dense and pointwise cases).
std::vector<Case> depthwise_cases() {
  return {
      {7, 7, 13, 27, 3, 1, 7, Act::SiLU, true, true},
      {5, 5, 13, 45, 3, 1, 5, Act::SiLU, true, true},
      {7, 7, 13, 27, 3, 1, 7, Act::SiLU, false, false},
      {7, 7, 13, 27, 3, 2, 7, Act::SiLU, false, false},
      {7, 7, 14, 28, 5, 2, 7, Act::SiLU, false, false},
      {3, 3, 2, 3, 5, 2, 3, Act::SiLU, false, false},  // kernel larger than the image
      {7, 7, 13, 27, 5, 1, 7, Act::SiLU, false, false},
      {7, 7, 13, 27, 7, 1, 7, Act::SiLU, false, false},
  };
}

}  // namespace

TEST_CASE("conv2d dense, direct (default tiles)") {
  PathScope p(rt::Conv2dPath::Direct);
  unsigned seed = 10;
  for (const auto& c : dense_cases()) run_case(c, seed += 10);
}

TEST_CASE("conv2d pointwise, direct") {
  PathScope p(rt::Conv2dPath::Direct);
  unsigned seed = 500;
  for (const auto& c : pointwise_cases()) run_case(c, seed += 10);
}

TEST_CASE("conv2d depthwise, direct") {
  unsigned seed = 900;
  for (const auto& c : depthwise_cases()) run_case(c, seed += 10);
}

TEST_CASE("conv2d direct, other register tiles (VW=1: the GPU variant; VW=4; depthwise 8x4)") {
  PathScope p(rt::Conv2dPath::Direct);
  unsigned seed = 1300;
  {
    VecScope v(1, 4);  // the GPU variant
    const Case cs[] = {{5, 7, 13, 27, 3, 1, 1, Act::SiLU, true, true},
                       {7, 7, 13, 27, 3, 1, 7, Act::SiLU, true, true},
                       {5, 7, 13, 27, 1, 1, 1, Act::None, true, true}};
    for (const auto& c : cs) run_case(c, seed += 10);
  }
  {
    VecScope v(4, 2);
    const Case cs[] = {{5, 7, 13, 27, 3, 2, 1, Act::ReLU, false, false},
                       {5, 7, 14, 28, 3, 2, 1, Act::ReLU, false, false}};
    for (const auto& c : cs) run_case(c, seed += 10);
  }
  {
    VecScope v(8, 4);  // depthwise on Intel's CPU runtime: 32-pixel tiles, partial at widths 27, 45, 14
    const auto dw = depthwise_cases();
    for (const size_t i : {0, 1, 3, 4}) run_case(dw[i], seed += 10);
  }
}

// Both variants of the dense kernel on every dense case (odd widths, all kernel sizes, strides 1 and 2,
// residual + in_scale, a 1x1 image, 7 of 8 channels): the channel-vector one (-DCHV=1, the CPU
// default) and the pixel-vector one with 8-wide vectors (the CPU kernel before it), scalar lanes
// XV 4 (the GPU default: each input row read once into registers, shared by the K taps) and XV 3.
TEST_CASE("conv2d dense, both kernel variants (channels, pixels) and the GPU tiles") {
  PathScope p(rt::Conv2dPath::Direct);
  unsigned seed = 3000;
  {
    dvt::ScopedOps m([](rt::OpSettings& o) { o.conv2d_dense_map = rt::DenseMap::Channels; });
    INFO("dense map: channels");
    for (const auto& c : dense_cases()) run_case(c, seed += 10);
  }
  dvt::ScopedOps m([](rt::OpSettings& o) { o.conv2d_dense_map = rt::DenseMap::Pixels; });
  for (const std::pair<int, int> v : {std::make_pair(8, 1), std::make_pair(1, 4), std::make_pair(1, 3)}) {
    VecScope vs(v.first, v.second);
    INFO("dense map: pixels");
    for (const auto& c : dense_cases()) run_case(c, seed += 10);
  }
}

TEST_CASE("conv2d im2col + CLBlast path") {
  PathScope p(rt::Conv2dPath::CLBlast);
  unsigned seed = 2000;
  const Case cs[] = {
      {5, 7, 13, 27, 3, 1, 1, Act::SiLU, true, true},
      {32, 32, 11, 37, 7, 1, 1, Act::SiLU, false, false},
      {5, 7, 13, 27, 3, 2, 1, Act::ReLU, false, false},
      {48, 20, 9, 17, 1, 1, 1, Act::None, true, true},    // 1x1 with scale: im2col (scaled copy)
      {16, 96, 9, 17, 1, 1, 1, Act::SiLU, false, false},  // 1x1 without scale: GEMM on the input
      {7, 7, 13, 27, 3, 1, 7, Act::SiLU, true, true},     // depthwise: falls back to the direct kernel
  };
  for (const auto& c : cs) run_case(c, seed += 10);
}

// The plan travels with the weights (ops/layer_plan.hpp): resolved at upload, the GEMM copy only on
// the CLBlast path, a later setting does not reach weights uploaded before it, and weights whose plan
// asks for the GEMM without holding its copy are refused, naming the layer.
TEST_CASE("conv2d plan: resolved at upload, the GEMM copy only on the CLBlast path") {
  auto& ctx = dvt::ctx();
  const int cin = 6, cout = 10, H = 7, W = 11, k = 3;
  const auto x = dvt::randn(size_t(cin) * H * W, 4300);
  const auto w = dvt::randn(size_t(cout) * cin * k * k, 4301, 0.2f);
  const auto b = dvt::randn(size_t(cout), 4302, 0.3f);
  auto tin = ctx.from_host(x, {cin, H, W}, "in");
  auto direct = [&] {
    PathScope d(rt::Conv2dPath::Direct);
    return ops::conv2d_weights(ctx, w, b, cout, cin, k, 1, 1, "plan.direct");
  }();
  CHECK(direct.plan2d.kernel == ops::Conv2dKernel::Dense);
  CHECK_FALSE(direct.plan2d.gemm_copy);
  const int ct = direct.plan2d.cout_tile;
  const size_t packed = size_t((cout + ct - 1) / ct) * ct * cin * k * k * sizeof(float);
  CHECK(direct.weight.bytes() == packed);
  auto t1 = ctx.tensor({cout, H, W}, "o1");
  ops::conv2d(ctx, tin, t1, direct, Act::SiLU);
  const auto first = ctx.to_host(t1);
  PathScope c(rt::Conv2dPath::CLBlast);
  auto t2 = ctx.tensor({cout, H, W}, "o2");
  ops::conv2d(ctx, tin, t2, direct, Act::SiLU);  // planned direct: runs direct
  CHECK(ctx.last_launch().find("bias_act") == std::string::npos);
  CHECK(ctx.to_host(t2) == first);
  const auto gemm = ops::conv2d_weights(ctx, w, b, cout, cin, k, 1, 1, "plan.clblast");
  CHECK(gemm.plan2d.kernel == ops::Conv2dKernel::CLBlast);
  CHECK(gemm.weight.bytes() == packed + w.size() * sizeof(float));
  ops::conv2d(ctx, tin, t2, gemm, Act::SiLU);
  CHECK(ctx.last_launch().find("bias_act") != std::string::npos);
  DVT_CHECK_CLOSE(ctx.to_host(t2), first, 1e-5, 1e-4);
  ops::ConvWeights forged = std::move(direct);
  forged.plan2d.kernel = ops::Conv2dKernel::CLBlast;
  forged.plan2d.gemm_copy = true;
  const std::string e = dvt::error_of([&] { ops::conv2d(ctx, tin, t2, forged, Act::SiLU); });
  CHECK(e.find("plan.direct") != std::string::npos);
  CHECK(e.find("bytes") != std::string::npos);
}

TEST_CASE("conv2d CLBlast path chunks im2col into buffers of at most 64 MB") {
  // 16->32 k9: 16*81 = 1296 rows x 4 B = 5184 B per output pixel -> 12945 pixels fit in 64 MiB, rounded
  // down to 80 whole rows of 160; the 96x160 output needs 2 chunks (80 rows, then 16).
  PathScope p(rt::Conv2dPath::CLBlast);
  auto& ctx = dvt::ctx();
  ctx.reset_peak();
  const uint64_t before = ctx.live_bytes();
  run_case({16, 32, 96, 160, 9, 1, 1, Act::SiLU, false, false}, 4242);
  CHECK(ctx.peak_bytes() - before <= (uint64_t(64) << 20) + (uint64_t(8) << 20));
}

TEST_CASE("conv2d rejects bad shapes and options") {
  auto& ctx = dvt::ctx();
  auto w = dvt::randn(7 * 5 * 9, 1);
  auto cw = ops::conv2d_weights(ctx, w, {}, 7, 5, 3, 1, 1, "bad");
  auto in = ctx.tensor({5, 8, 8}, "in");
  auto wrong_in = ctx.tensor({4, 8, 8}, "in");
  auto out = ctx.tensor({7, 8, 8}, "out");
  auto wrong_out = ctx.tensor({7, 4, 4}, "out");
  CHECK_THROWS_AS(ops::conv2d(ctx, wrong_in, out, cw, Act::None), dvanet::InputError);
  CHECK_THROWS_AS(ops::conv2d(ctx, in, wrong_out, cw, Act::None), dvanet::InputError);
  auto wrong_res = ctx.tensor({7, 8, 7}, "res");
  CHECK_THROWS_AS(ops::conv2d(ctx, in, out, cw, Act::None, &wrong_res), dvanet::InputError);
  CHECK_THROWS_AS(ops::conv2d_weights(ctx, w, {}, 7, 5, 5, 1, 1, "bad size"), dvanet::InputError);
  CHECK_THROWS_AS(ops::conv2d_weights(ctx, w, {}, 7, 5, 3, 3, 1, "bad stride"), dvanet::InputError);
  {
    // Not a path (the environment's spelling, DVANET_CONV2D=fast, is refused by rt::settings_for,
    // tests/test_runtime.cpp); nor is a tile outside the kernels' variants.
    const rt::OpSettings before = ctx.settings().ops;
    rt::OpSettings bad = before;
    bad.conv2d_path = static_cast<rt::Conv2dPath>(7);
    CHECK_THROWS_AS(ctx.set_op_settings(bad), dvanet::InputError);
    bad = before;
    bad.conv2d_dense_map = rt::DenseMap(3);
    CHECK_THROWS_AS(ctx.set_op_settings(bad), dvanet::InputError);
    bad = before;
    bad.conv2d_vw = 3;
    bad.conv2d_xv = 1;
    CHECK_THROWS_AS(ctx.set_op_settings(bad), dvanet::InputError);
    CHECK(ctx.settings().ops.conv2d_path == before.conv2d_path);  // unchanged
    CHECK(ctx.settings().ops.conv2d_vw == before.conv2d_vw);
  }
  try {
    ops::conv2d(ctx, in, wrong_out, cw, Act::None);
  } catch (const dvanet::InputError& e) {
    const std::string m = e.what();
    CHECK(m.find("bad") != std::string::npos);        // the layer name
    CHECK(m.find("7x4x4") != std::string::npos);      // the offending shape
    CHECK(m.find("7x8x8") != std::string::npos);      // the expected shape
  }
}

TEST_CASE("fold_batchnorm matches conv followed by eval BatchNorm") {
  // conv [cout=3][cin=2][1][1] with bias, BN (gamma, beta, mean, var): folded weights and bias must
  // give the same result as y = (conv(x) + b - mean) / sqrt(var + 1e-5) * gamma + beta, in double.
  std::vector<float> w = {0.5f, -1.0f, 2.0f, 0.25f, -0.75f, 1.5f};
  std::vector<float> b = {0.1f, -0.2f, 0.3f};
  const std::vector<float> gamma = {1.5f, 0.5f, -2.0f}, beta = {0.25f, -0.5f, 1.0f}, mean = {0.2f, -0.1f, 0.4f},
                           var = {0.81f, 4.0f, 0.01f};
  auto wf = w, bf = b;
  ops::fold_batchnorm(wf, bf, 0, {3, 2, 1, 1}, gamma, beta, mean, var);
  const double x[2] = {0.7, -1.3};
  for (int co = 0; co < 3; ++co) {
    const double conv = w[co * 2] * x[0] + w[co * 2 + 1] * x[1] + b[co];
    const double ref = (conv - mean[co]) / std::sqrt(double(var[co]) + 1e-5) * gamma[co] + beta[co];
    const double got = double(wf[co * 2]) * x[0] + double(wf[co * 2 + 1]) * x[1] + bf[co];
    CHECK(std::fabs(got - ref) <= 1e-5 * (1 + std::fabs(ref)));
  }
  // No bias (empty vector) and output axis 1 (deconv layout [cin=2][cout=3][1][1][1]).
  std::vector<float> wd = w, bd;
  ops::fold_batchnorm(wd, bd, 1, {2, 3, 1, 1, 1}, gamma, beta, mean, var);
  REQUIRE(bd.size() == 3);
  for (int ci = 0; ci < 2; ++ci)
    for (int co = 0; co < 3; ++co) {
      const double s = gamma[co] / std::sqrt(double(var[co]) + 1e-5);
      CHECK(std::fabs(wd[ci * 3 + co] - w[ci * 3 + co] * s) <= 1e-6 * std::fabs(w[ci * 3 + co] * s) + 1e-7);
    }
  for (int co = 0; co < 3; ++co) {
    const double s = gamma[co] / std::sqrt(double(var[co]) + 1e-5);
    CHECK(std::fabs(bd[co] - (beta[co] - mean[co] * s)) <= 1e-6);
  }
  std::vector<float> bad = w, bb;
  CHECK_THROWS_AS(ops::fold_batchnorm(bad, bb, 0, {3, 2, 1, 1}, {1, 1}, beta, mean, var), dvanet::InputError);
}

// ---- PyTorch fixtures: tests/data/ops/conv2d_*/ (Conv2d without bias -> BatchNorm2d eval -> act),
// expected outputs in float64 from the float32 inputs. Run on the default (direct) path; the CLBlast
// path is checked against the same naive reference above. Tolerance as above, scaled by the output
// magnitude (BN can scale outputs beyond O(1)).
namespace {
std::string fx(const std::string& cs, const std::string& f) { return dvt::op_fixture(cs, f); }
int fx_int(const std::string& cs, const std::string& key) { return std::stoi(dvt::param(fx(cs, "params.txt"), key)); }
std::vector<float> fx_f32(const std::string& cs, const std::string& name) {
  return dvanet::io::read_npy_f32(fx(cs, name + ".npy"));
}
}  // namespace

TEST_CASE("conv2d + folded BatchNorm against the PyTorch fixtures") {
  auto& ctx = dvt::ctx();
  const char* cases[] = {"conv2d_dense_k3_s1_silu", "conv2d_dense_k3_s2_relu", "conv2d_dense_k5_s1_leaky",
                         "conv2d_dense_k5_s2_none", "conv2d_dense_k7_s1_silu", "conv2d_dense_k7_s2_relu",
                         "conv2d_dense_k9_s1_leaky", "conv2d_dense_k9_s2_none", "conv2d_dw_k3_s1_silu",
                         "conv2d_dw_k3_s2_silu",    "conv2d_dw_k5_s1_silu",    "conv2d_dw_k5_s2_silu",
                         "conv2d_dw_k7_s1_silu",    "conv2d_dw_k7_s2_silu",    "conv2d_dw_k9_s1_silu",
                         "conv2d_dw_k9_s2_silu",    "conv2d_1x1_s1_none",      "conv2d_1x1_s2_silu",
                         "conv2d_dense_k9_s1_cin3_silu"};
  for (const std::string cs : cases) {
    INFO("fixture " << cs);
    REQUIRE(dvt::param(fx(cs, "params.txt"), "op") == "conv2d_bn_act");
    const int cin = fx_int(cs, "cin"), cout = fx_int(cs, "cout"), k = fx_int(cs, "kernel"),
              s = fx_int(cs, "stride"), groups = fx_int(cs, "groups");
    REQUIRE(fx_int(cs, "padding") == (k - 1) / 2);
    const Act act = dvt::parse_act(dvt::param(fx(cs, "params.txt"), "act"));
    std::vector<int64_t> xs, ws;
    auto x = dvanet::io::read_npy_f32(fx(cs, "x.npy"), &xs);
    auto w = dvanet::io::read_npy_f32(fx(cs, "weight.npy"), &ws);
    REQUIRE(xs.size() == 4);
    std::vector<float> bias;
    ops::fold_batchnorm(w, bias, 0, ws, fx_f32(cs, "bn_gamma"), fx_f32(cs, "bn_beta"), fx_f32(cs, "bn_mean"),
                        fx_f32(cs, "bn_var"));
    const auto expect = dvanet::io::read_npy(fx(cs, "out.npy"));
    REQUIRE(expect.shape.size() == 4);
    const int H = int(xs[2]), W = int(xs[3]), Ho = int(expect.shape[2]), Wo = int(expect.shape[3]);
    auto cw = ops::conv2d_weights(ctx, w, bias, cout, cin, k, s, groups, cs);
    auto tin = ctx.from_host(x, {cin, H, W}, "x");
    auto tout = ctx.tensor({cout, Ho, Wo}, "out");
    ops::conv2d(ctx, tin, tout, cw, act);
    double scale = 1;
    for (double v : expect.data) scale = std::max(scale, std::fabs(v));
    const int n_acc = cin / groups * k * k;
    DVT_CHECK_CLOSE(ctx.to_host(tout), expect.data, kFixAtol * scale * std::max(1.0, std::sqrt(n_acc / 64.0)), kFixRtol);
  }
}

