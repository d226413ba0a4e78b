// attention_block (docs/design.md, "Windowed attention") vs a CPU reference (dvt::attention_ref,
// reference_ops.hpp) that follows the original code's steps literally: zero-pad H and W to
// multiples of 4, a padded-flag image built the way the original code builds it (all tokens flagged
// when only one pad is non-zero, so the mask vanishes), window partition by explicit (d,h,w) token
// lists, qkv Linear, per-head softmax(q k^T * scale + mask) v, window reverse, crop, final1x1.
// Double precision.
// The three mask cases: no padding, one pad only (padded tokens exist but NO mask), both pads (mask).
// Tolerance: |gpu - ref| <= 2e-5 + 1e-4 * |ref|.
#include <doctest/doctest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <string>
#include <vector>

#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

namespace ops = dvanet::ops;

namespace {

constexpr int kC = 128;  // 16 heads of 8

struct AttnWeights {
  std::vector<float> qkv_w, qkv_b, final_w, final_b;
};

AttnWeights make_weights(unsigned seed) {
  AttnWeights w;
  w.qkv_w = dvt::randn(size_t(3) * kC * kC, seed, 0.12f);
  w.qkv_b = dvt::randn(size_t(3) * kC, seed + 1, 0.3f);
  w.final_w = dvt::randn(size_t(kC) * kC, seed + 2, 0.09f);
  w.final_b = dvt::randn(size_t(kC), seed + 3, 0.2f);
  return w;
}

using dvt::MaskMode;

// dvt::attention_ref (reference_ops.hpp) with these weights: in {C,D,H,W} -> out {C,D,H,W}.
std::vector<double> attention_ref(const std::vector<float>& in, int D, int H, int W, const AttnWeights& w,
                                  MaskMode mode = MaskMode::Original) {
  return dvt::attention_ref(in, kC, D, H, W, w.qkv_w, w.qkv_b, w.final_w, w.final_b, mode);
}

std::vector<float> run_gpu(const std::vector<float>& in, int D, int H, int W, const AttnWeights& w) {
  auto& ctx = dvt::ctx();
  auto aw = ops::attention_weights(ctx, w.qkv_w, w.qkv_b, w.final_w, w.final_b, kC, "test.attention");
  auto tin = ctx.from_host(in, {kC, D, H, W}, "in");
  auto tout = ctx.tensor({kC, D, H, W}, "out");
  ops::attention_block(ctx, tin, tout, aw);
  return ctx.to_host(tout);
}

double max_abs_diff(const std::vector<double>& a, const std::vector<double>& b) {
  double m = 0;
  for (size_t i = 0; i < a.size(); ++i) m = std::max(m, std::fabs(a[i] - b[i]));
  return m;
}

void run_case(int D, int H, int W, unsigned seed, const char* expect_mask) {
  const auto w = make_weights(seed);
  const auto in = dvt::randn(size_t(kC) * D * H * W, seed + 10);
  const auto ref = attention_ref(in, D, H, W, w);
  const auto got = run_gpu(in, D, H, W, w);
  INFO("attention D'=" << D << " H'=" << H << " W'=" << W << " (" << expect_mask << ")");
  DVT_CHECK_CLOSE(got, ref, 2e-5, 1e-4);
  // The case must discriminate the mask decision: the other choice moves the output far beyond
  // the tolerance (no discrimination is possible without padding).
  const int pad_b = (H + 3) / 4 * 4 - H, pad_r = (W + 3) / 4 * 4 - W;
  if (pad_b > 0 || pad_r > 0) {
    const bool masked = pad_b > 0 && pad_r > 0;
    const auto flipped = attention_ref(in, D, H, W, w, masked ? MaskMode::ForceNoMask : MaskMode::ForceMask);
    CHECK(max_abs_diff(flipped, ref) > 0.05);
  }
}

}  // namespace

TEST_CASE("attention: no padding (D'=4, H'=4, W'=8): no mask") { run_case(4, 4, 8, 100, "no padding"); }

TEST_CASE("attention: only pad_r (H'=4, W'=6): padded tokens but NO mask") { run_case(4, 4, 6, 200, "pad_r only"); }

TEST_CASE("attention: only pad_b (H'=5, W'=8): padded tokens but NO mask") { run_case(4, 5, 8, 300, "pad_b only"); }

TEST_CASE("attention: both pads (H'=6, W'=6 and 5x7, D'=8): masked") {
  run_case(4, 6, 6, 400, "both pads");
  run_case(8, 5, 7, 500, "both pads, pad_b 3, pad_r 1");
}

TEST_CASE("attention rejects bad shapes") {
  auto& ctx = dvt::ctx();
  const auto w = make_weights(1);
  auto aw = ops::attention_weights(ctx, w.qkv_w, w.qkv_b, w.final_w, w.final_b, kC, "bad");
  auto a = ctx.tensor({kC, 6, 4, 4}, "a");  // D not a multiple of 4
  auto b = ctx.tensor({kC, 6, 4, 4}, "b");
  CHECK_THROWS_AS(ops::attention_block(ctx, a, b, aw), dvanet::InputError);
  auto c = ctx.tensor({kC, 4, 4, 4}, "c");
  auto d = ctx.tensor({kC, 4, 4, 5}, "d");
  CHECK_THROWS_AS(ops::attention_block(ctx, c, d, aw), dvanet::InputError);
  CHECK_THROWS_AS(ops::attention_weights(ctx, std::vector<float>(5), w.qkv_b, w.final_w, w.final_b, kC, "short"),
                  dvanet::InputError);
}

// ---- PyTorch fixtures (tests/data/ops/attention_*): the five mask cases with shared weights;
// float64 expected outputs. Also checks that the independent CPU reference above agrees with them.
TEST_CASE("attention_block matches the PyTorch fixtures (all mask cases)") {
  auto& ctx = dvt::ctx();
  auto wpath = [](const std::string& f) { return dvt::data_path("ops/attention_weights/" + f); };
  AttnWeights w;
  std::vector<int64_t> s;
  w.qkv_w = dvanet::io::read_npy_f32(wpath("qkv_3d.weight.npy"), &s);
  REQUIRE(s == std::vector<int64_t>{3 * kC, kC});
  w.qkv_b = dvanet::io::read_npy_f32(wpath("qkv_3d.bias.npy"));
  w.final_w = dvanet::io::read_npy_f32(wpath("final1x1.weight.npy"), &s);
  REQUIRE(s == std::vector<int64_t>{kC, kC, 1, 1, 1});
  w.final_b = dvanet::io::read_npy_f32(wpath("final1x1.bias.npy"));
  auto aw = ops::attention_weights(ctx, w.qkv_w, w.qkv_b, w.final_w, w.final_b, kC, "fixture.attention");
  for (const std::string name :
       {"attention_nopad_4x8", "attention_padr_4x6", "attention_padb_6x4", "attention_both_6x6", "attention_both_5x3"}) {
    INFO("fixture " << name);
    auto fx = [&](const std::string& f) { return dvt::data_path("ops/" + name + "/" + f); };
    const std::string params = fx("params.txt");
    const int D = std::stoi(dvt::param(params, "D")), H = std::stoi(dvt::param(params, "H")),
              W = std::stoi(dvt::param(params, "W"));
    const int pad_b = std::stoi(dvt::param(params, "pad_b")), pad_r = std::stoi(dvt::param(params, "pad_r"));
    CHECK(dvt::param(params, "mask") == ((pad_b > 0 && pad_r > 0) ? "1" : "0"));
    std::vector<int64_t> xs;
    const auto x = dvanet::io::read_npy_f32(fx("x.npy"), &xs);
    REQUIRE(xs == std::vector<int64_t>{1, kC, D, H, W});
    const auto expected = dvanet::io::read_npy(fx("out.npy"));
    REQUIRE(expected.shape == xs);
    auto tin = ctx.from_host(x, {kC, D, H, W}, "x");
    auto tout = ctx.tensor({kC, D, H, W}, "out");
    ops::attention_block(ctx, tin, tout, aw);
    DVT_CHECK_CLOSE(ctx.to_host(tout), expected.data, 2e-5, 1e-4);
    DVT_CHECK_CLOSE(attention_ref(x, D, H, W, w), expected.data, 1e-9, 1e-9);
  }
}

