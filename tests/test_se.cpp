// squeeze_excite against a naive CPU reference (double; dvt::squeeze_excite_ref, reference_ops.hpp).
//
// Tolerance: the mean sums H*W float32 values (per-work-item partial sums, then a tree), fc1 sums C
// products, fc2 sq products; sigmoid's slope is <= 1/4. With O(1) inputs the float32 rounding error
// of each stage is ~sqrt(n) * 6e-8 relative (n <= 8192), i.e. < 1e-5 on the pre-sigmoid value and
// < 3e-6 after it, so atol 2e-6 + rtol 1e-5 on outputs in (0,1) holds, while a wrong channel, weight
// index or a missing SiLU changes outputs by > 1e-2.
#include <cstring>
#include <string>

#include "io/npy.hpp"
#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

namespace ops = dvanet::ops;
using dvanet::ops::Act;

namespace {

// cin: the MBConv block's input channels (sq = max(1, cin/4)); C: the SE's channels (cin * expand).
void run(int cin, int C, int H, int W, unsigned seed, float mean_offset = 0.0f) {
  auto& ctx = dvt::ctx();
  const int sq = std::max(1, cin / 4);
  auto in = dvt::randn(size_t(C) * H * W, seed);
  for (size_t i = 0; i < in.size(); ++i) in[i] += mean_offset * float(int(i / (size_t(H) * W)) % 3 - 1);
  auto w1 = dvt::randn(size_t(sq) * C, seed + 1, 2.0f / std::sqrt(float(C)));
  auto b1 = dvt::randn(size_t(sq), seed + 2, 0.5f);
  auto w2 = dvt::randn(size_t(C) * sq, seed + 3, 2.0f / std::sqrt(float(sq)));
  auto b2 = dvt::randn(size_t(C), seed + 4, 0.5f);
  auto sw = ops::se_weights(ctx, w1, b1, w2, b2, C, sq, "se");
  auto tin = ctx.from_host(in, {C, H, W}, "in");
  auto tsc = ctx.tensor({C}, "scale");
  ops::squeeze_excite(ctx, tin, tsc, sw);
  auto got = ctx.to_host(tsc);
  auto ref = dvt::squeeze_excite_ref(in, C, H * W, w1, b1, w2, b2, sq);
  INFO("cin " << cin << " C " << C << " sq " << sq << " " << H << "x" << W);
  DVT_CHECK_CLOSE(got, ref, 2e-6, 1e-5);
}

}  // namespace

TEST_CASE("squeeze_excite on odd shapes") {
  run(5, 5, 13, 27, 1, 1.0f);    // no expand, sq = 1
  run(7, 42, 13, 27, 11, 1.0f);  // expand 6, sq = 1
  run(13, 13, 1, 1, 21);         // 1x1 plane
  run(9, 54, 3, 5, 31, 2.0f);    // sq = 2, fewer pixels than work-items
}

TEST_CASE("squeeze_excite at the network's sizes") {
  run(128, 768, 32, 64, 41, 0.5f);  // l4: sq = 32
  run(32, 32, 64, 128, 51, 0.5f);   // l1.1: sq = 8, 8192 pixels per channel
}

TEST_CASE("squeeze_excite is deterministic") {
  auto& ctx = dvt::ctx();
  const int C = 24, sq = 1, H = 37, W = 41;
  auto in = dvt::randn(size_t(C) * H * W, 7);
  auto sw = ops::se_weights(ctx, dvt::randn(size_t(sq) * C, 8), dvt::randn(sq, 9), dvt::randn(size_t(C) * sq, 10),
                            dvt::randn(C, 11), C, sq, "det");
  auto tin = ctx.from_host(in, {C, H, W}, "in");
  auto a = ctx.tensor({C}, "a"), b = ctx.tensor({C}, "b");
  ops::squeeze_excite(ctx, tin, a, sw);
  ops::squeeze_excite(ctx, tin, b, sw);
  const auto ha = ctx.to_host(a), hb = ctx.to_host(b);
  CHECK(std::memcmp(ha.data(), hb.data(), ha.size() * sizeof(float)) == 0);
}

TEST_CASE("squeeze_excite rejects bad shapes") {
  auto& ctx = dvt::ctx();
  const int C = 8, sq = 2;
  auto sw = ops::se_weights(ctx, std::vector<float>(sq * C), std::vector<float>(sq), std::vector<float>(C * sq),
                            std::vector<float>(C), C, sq, "bad");
  auto in = ctx.tensor({C + 1, 4, 4}, "in");
  auto sc = ctx.tensor({C}, "scale");
  CHECK_THROWS_AS(ops::squeeze_excite(ctx, in, sc, sw), dvanet::InputError);
  CHECK_THROWS_AS(ops::se_weights(ctx, std::vector<float>(3), std::vector<float>(sq), std::vector<float>(C * sq),
                                  std::vector<float>(C), C, sq, "bad"),
                  dvanet::InputError);
}

// ---- PyTorch fixtures (tests/data/ops/, float64 expected outputs from float32 inputs) ----
namespace {
std::string fx(const std::string& cs, const std::string& f) { return dvt::op_fixture(cs, f); }
int fx_int(const std::string& cs, const std::string& key) { return std::stoi(dvt::param(fx(cs, "params.txt"), key)); }
std::vector<float> fx_f32(const std::string& cs, const std::string& name, std::vector<int64_t>* shape = nullptr) {
  return dvanet::io::read_npy_f32(fx(cs, name + ".npy"), shape);
}
double max_abs(const std::vector<double>& v) {
  double m = 0;
  for (double x : v) m = std::max(m, std::fabs(x));
  return m;
}
}  // namespace

TEST_CASE("squeeze_excite against the PyTorch fixtures (out = x * s)") {
  auto& ctx = dvt::ctx();
  for (const std::string cs : {"se_c12_sq3", "se_c7_sq1"}) {
    INFO("fixture " << cs);
    REQUIRE(dvt::param(fx(cs, "params.txt"), "op") == "squeeze_excitation");
    const int C = fx_int(cs, "channels"), sq = fx_int(cs, "squeeze");
    std::vector<int64_t> xs;
    auto x = fx_f32(cs, "x", &xs);
    REQUIRE(xs.size() == 4);
    const int H = int(xs[2]), W = int(xs[3]);
    auto sw = ops::se_weights(ctx, fx_f32(cs, "fc1.weight"), fx_f32(cs, "fc1.bias"), fx_f32(cs, "fc2.weight"),
                              fx_f32(cs, "fc2.bias"), C, sq, cs);
    auto tin = ctx.from_host(x, {C, H, W}, "x");
    auto tsc = ctx.tensor({C}, "scale");
    ops::squeeze_excite(ctx, tin, tsc, sw);
    const auto sc = ctx.to_host(tsc);
    std::vector<double> got(x.size());
    for (size_t i = 0; i < x.size(); ++i) got[i] = double(x[i]) * sc[i / (size_t(H) * W)];
    const auto expect = dvanet::io::read_npy(fx(cs, "out.npy")).data;
    // |x| * (error of s, < 7e-6 as above)
    DVT_CHECK_CLOSE(got, expect, 7e-6 * std::max(1.0, max_abs(expect)), 1e-5);
  }
}

// MBConv composed from the 2D ops exactly as the network does: expand 1x1 (SiLU), depthwise (SiLU),
// SE, project 1x1 with the SE scale fused as in_scale and the residual fused (Act::None).
TEST_CASE("MBConv from conv2d + squeeze_excite against the PyTorch fixtures") {
  auto& ctx = dvt::ctx();
  for (const std::string cs : {"mbconv_e6_k3_s1_res", "mbconv_e6_k3_s1_nores", "mbconv_e6_k3_s2", "mbconv_e1_k5_s1_res",
                               "mbconv_e1_k5_s2"}) {
    INFO("fixture " << cs);
    REQUIRE(dvt::param(fx(cs, "params.txt"), "op") == "mbconv");
    const int cin = fx_int(cs, "cin"), cout = fx_int(cs, "cout"), hidden = fx_int(cs, "hidden"),
              k = fx_int(cs, "kernel"), stride = fx_int(cs, "stride"), sq = fx_int(cs, "squeeze");
    const bool expand = fx_int(cs, "expand") != 0, residual = fx_int(cs, "residual") != 0;
    CHECK(sq == std::max(1, cin / 4));  // docs/design.md, "Squeeze-excitation": sq from the block's INPUT channels
    std::vector<int64_t> xs;
    auto x = fx_f32(cs, "x", &xs);
    const int H = int(xs[2]), W = int(xs[3]);
    // Loads `<p>.0.weight` and folds `<p>.1.*` into it.
    auto convbn = [&](const std::string& p, int co, int ci, int kk, int s, int groups) {
      std::vector<int64_t> ws;
      auto w = fx_f32(cs, p + ".0.weight", &ws);
      std::vector<float> b;
      ops::fold_batchnorm(w, b, 0, ws, fx_f32(cs, p + ".1.weight"), fx_f32(cs, p + ".1.bias"),
                          fx_f32(cs, p + ".1.running_mean"), fx_f32(cs, p + ".1.running_var"));
      return ops::conv2d_weights(ctx, w, b, co, ci, kk, s, groups, cs + "/" + p);
    };
    int i = 0;
    auto tx = ctx.from_host(x, {cin, H, W}, "x");
    dvanet::rt::Tensor te;
    const dvanet::rt::Tensor* cur = &tx;
    if (expand) {
      auto we = convbn("block." + std::to_string(i++), hidden, cin, 1, 1, 1);
      te = ctx.tensor({hidden, H, W}, "expand");
      ops::conv2d(ctx, tx, te, we, Act::SiLU);
      cur = &te;
    }
    const int Ho = ops::conv_out(H, k, stride), Wo = ops::conv_out(W, k, stride);
    auto wd = convbn("block." + std::to_string(i++), hidden, hidden, k, stride, hidden);
    auto td = ctx.tensor({hidden, Ho, Wo}, "dw");
    ops::conv2d(ctx, *cur, td, wd, Act::SiLU);
    const std::string se = "block." + std::to_string(i++);
    auto sw = ops::se_weights(ctx, fx_f32(cs, se + ".fc1.weight"), fx_f32(cs, se + ".fc1.bias"),
                              fx_f32(cs, se + ".fc2.weight"), fx_f32(cs, se + ".fc2.bias"), hidden, sq, cs + "/se");
    auto tsc = ctx.tensor({hidden}, "se");
    ops::squeeze_excite(ctx, td, tsc, sw);
    auto wp = convbn("block." + std::to_string(i++), cout, hidden, 1, 1, 1);
    auto tout = ctx.tensor({cout, Ho, Wo}, "out");
    REQUIRE((!residual || (stride == 1 && cin == cout)));
    ops::conv2d(ctx, td, tout, wp, Act::None, residual ? &tx : nullptr, &tsc);
    const auto expect = dvanet::io::read_npy(fx(cs, "out.npy")).data;
    // Four float32 stages of accumulation lengths <= hidden (48): a few 1e-6 relative to the
    // magnitude of the values.
    DVT_CHECK_CLOSE(ctx.to_host(tout), expect, 2e-5 * std::max(1.0, max_abs(expect)), 1e-4);
  }
}
