// upsample_trilinear, disparity_regression (fused trilinear + softmax over disparity + soft-argmin)
// and softmax_d_multiply vs naive CPU references in double (reference_ops.hpp).
// Tolerances: trilinear |gpu - ref| <= 1e-5 + 1e-5*|ref| (float source coordinates);
// probabilities 1e-6 + 1e-4*|ref|; disparities 2e-4 + 1e-5*|ref| px; softmax_d 1e-6 + 1e-5*|ref|.
#include <doctest/doctest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

namespace ops = dvanet::ops;

namespace {

void check_regression(int d, int h, int w, int maxdisp, int H, int W, float scale, unsigned seed) {
  auto& ctx = dvt::ctx();
  const auto logits = dvt::randn(size_t(d) * h * w, seed, scale);
  std::vector<double> rdisp, rprob;
  dvt::disparity_regression_ref(logits, d, h, w, maxdisp, H, W, rdisp, rprob);
  auto tl = ctx.from_host(logits, {1, d, h, w}, "logits");
  auto td = ctx.tensor({H, W}, "disp");
  auto tp = ctx.tensor({maxdisp, H, W}, "prob");
  INFO("logits " << d << "x" << h << "x" << w << " -> " << maxdisp << "x" << H << "x" << W << " scale " << scale);
  ops::disparity_regression(ctx, tl, maxdisp, td, &tp);
  DVT_CHECK_CLOSE(ctx.to_host(td), rdisp, 2e-4, 1e-5);
  DVT_CHECK_CLOSE(ctx.to_host(tp), rprob, 1e-6, 1e-4);
  // Without prob, the same disparities.
  auto td2 = ctx.tensor({H, W}, "disp2");
  ops::disparity_regression(ctx, tl, maxdisp, td2, nullptr);
  CHECK(ctx.to_host(td2) == ctx.to_host(td));
}

}  // namespace

TEST_CASE("upsample_trilinear align_corners on odd sizes") {
  auto& ctx = dvt::ctx();
  struct S {
    int C, d, h, w, D, H, W;
  };
  for (const S s : {S{3, 5, 7, 13, 20, 28, 52}, S{2, 5, 7, 13, 20, 25, 37}, S{1, 1, 1, 3, 4, 3, 9}, S{2, 3, 4, 5, 3, 4, 5}}) {
    const auto in = dvt::randn(size_t(s.C) * s.d * s.h * s.w, 11 + s.W);
    const auto ref = dvt::upsample_trilinear_ref(in, s.C, s.d, s.h, s.w, s.D, s.H, s.W);
    auto ti = ctx.from_host(in, {s.C, s.d, s.h, s.w}, "in");
    auto to = ctx.tensor({s.C, s.D, s.H, s.W}, "out");
    ops::upsample_trilinear(ctx, ti, to, "test.up");
    INFO(s.C << "x" << s.d << "x" << s.h << "x" << s.w << " -> " << s.D << "x" << s.H << "x" << s.W);
    DVT_CHECK_CLOSE(ctx.to_host(to), ref, 1e-5, 1e-5);
  }
}

TEST_CASE("disparity_regression: fused trilinear + softmax + soft-argmin") {
  check_regression(5, 7, 13, 20, 28, 52, 1.0f, 1);   // the network's geometry (x4 in every axis)
  check_regression(5, 7, 13, 20, 25, 49, 3.0f, 2);   // not a multiple of 4, peaked distributions
  check_regression(5, 3, 4, 5, 3, 4, 2.0f, 3);       // identity upsampling: plain soft-argmin
  check_regression(5, 2, 3, 64, 8, 12, 30.0f, 4);    // very peaked: max subtraction matters
}

TEST_CASE("disparity_regression and upsample_trilinear reject bad shapes") {
  auto& ctx = dvt::ctx();
  auto tl = ctx.tensor({1, 5, 7, 13}, "logits");
  auto bad = ctx.tensor({2, 5, 7, 13}, "bad");
  auto td = ctx.tensor({28, 52}, "disp");
  auto tp = ctx.tensor({20, 28, 51}, "prob");
  CHECK_THROWS_AS(ops::disparity_regression(ctx, bad, 20, td), dvanet::InputError);
  CHECK_THROWS_AS(ops::disparity_regression(ctx, tl, 20, td, &tp), dvanet::InputError);
  auto t3 = ctx.tensor({28, 52, 1}, "disp3");
  CHECK_THROWS_AS(ops::disparity_regression(ctx, tl, 20, t3), dvanet::InputError);
  auto up = ctx.tensor({2, 20, 28, 52}, "up");
  CHECK_THROWS_AS(ops::upsample_trilinear(ctx, tl, up, "bad.up"), dvanet::InputError);
}

TEST_CASE("softmax_d_multiply") {
  auto& ctx = dvt::ctx();
  const int C = 3, D = 7, H = 5, W = 9;
  const auto in = dvt::randn(size_t(C) * D * H * W, 40);
  const auto att = dvt::randn(size_t(D) * H * W, 41, 4.0f);
  const auto ref = dvt::softmax_d_multiply_ref(in, att, C, D, H, W);
  auto ti = ctx.from_host(in, {C, D, H, W}, "in");
  auto ta = ctx.from_host(att, {1, D, H, W}, "att");
  auto to = ctx.tensor({C, D, H, W}, "out");
  ops::softmax_d_multiply(ctx, ti, ta, to, "test.softmax_d");
  DVT_CHECK_CLOSE(ctx.to_host(to), ref, 1e-6, 1e-5);
  // in place (out aliases in) gives the same values
  ops::softmax_d_multiply(ctx, ti, ta, ti, "test.softmax_d.inplace");
  CHECK(ctx.to_host(ti) == ctx.to_host(to));
  auto bad = ctx.tensor({1, D, H, W + 1}, "bad");
  CHECK_THROWS_AS(ops::softmax_d_multiply(ctx, ti, bad, to, "bad"), dvanet::InputError);
}

// ---- PyTorch fixtures (tests/data/ops/, float64 expected outputs).
namespace {
std::string fx(const std::string& c, const std::string& f) { return dvt::op_fixture(c, f); }
}  // namespace

TEST_CASE("upsample_trilinear matches the PyTorch fixture") {
  auto& ctx = dvt::ctx();
  const std::string name = "upsample_trilinear_5x7x13_to_20x25x37";
  std::vector<int64_t> xs;
  const auto x = dvanet::io::read_npy_f32(fx(name, "x.npy"), &xs);
  REQUIRE(xs.size() == 5);
  const int D = std::stoi(dvt::param(fx(name, "params.txt"), "out_depth"));
  const int H = std::stoi(dvt::param(fx(name, "params.txt"), "out_height"));
  const int W = std::stoi(dvt::param(fx(name, "params.txt"), "out_width"));
  const auto expected = dvanet::io::read_npy(fx(name, "out.npy"));
  REQUIRE(expected.shape == std::vector<int64_t>{1, xs[1], D, H, W});
  auto ti = ctx.from_host(x, {int(xs[1]), int(xs[2]), int(xs[3]), int(xs[4])}, "x");
  auto to = ctx.tensor({int(xs[1]), D, H, W}, "out");
  ops::upsample_trilinear(ctx, ti, to, name);
  DVT_CHECK_CLOSE(ctx.to_host(to), expected.data, 1e-5, 1e-5);
}

TEST_CASE("disparity_regression matches the PyTorch fixtures") {
  auto& ctx = dvt::ctx();
  {
    const std::string name = "disparity_regression_5x7x13_md20";
    std::vector<int64_t> xs;
    const auto x = dvanet::io::read_npy_f32(fx(name, "x.npy"), &xs);
    REQUIRE(xs.size() == 5);
    const int maxdisp = std::stoi(dvt::param(fx(name, "params.txt"), "maxdisp"));
    const int H = std::stoi(dvt::param(fx(name, "params.txt"), "height"));
    const int W = std::stoi(dvt::param(fx(name, "params.txt"), "width"));
    const auto expected = dvanet::io::read_npy(fx(name, "out.npy"));
    REQUIRE(expected.shape == std::vector<int64_t>{1, H, W});
    auto tl = ctx.from_host(x, {1, int(xs[2]), int(xs[3]), int(xs[4])}, "x");
    auto td = ctx.tensor({H, W}, "disp");
    ops::disparity_regression(ctx, tl, maxdisp, td);
    DVT_CHECK_CLOSE(ctx.to_host(td), expected.data, 2e-4, 1e-5);
  }
  {
    // soft-argmin of a {D,h,w} volume = the regression with identity upsampling (maxdisp = D).
    const std::string name = "soft_argmin_d20";
    std::vector<int64_t> xs;
    const auto x = dvanet::io::read_npy_f32(fx(name, "x.npy"), &xs);
    REQUIRE(xs.size() == 4);
    const auto expected = dvanet::io::read_npy(fx(name, "out.npy"));
    auto tl = ctx.from_host(x, {1, int(xs[1]), int(xs[2]), int(xs[3])}, "x");
    auto td = ctx.tensor({int(xs[2]), int(xs[3])}, "disp");
    ops::disparity_regression(ctx, tl, int(xs[1]), td);
    DVT_CHECK_CLOSE(ctx.to_host(td), expected.data, 2e-4, 1e-5);
  }
}

TEST_CASE("softmax_d_multiply matches the softmax_disparity fixture") {
  // softmax over D of each channel c of x (1,C,D,H,W) = softmax_d_multiply(ones, x[c]).
  auto& ctx = dvt::ctx();
  const std::string name = "softmax_disparity";
  std::vector<int64_t> xs;
  const auto x = dvanet::io::read_npy_f32(fx(name, "x.npy"), &xs);
  REQUIRE(xs.size() == 5);
  const int C = int(xs[1]), D = int(xs[2]), H = int(xs[3]), W = int(xs[4]);
  const auto expected = dvanet::io::read_npy(fx(name, "out.npy"));
  const size_t per = size_t(D) * H * W;
  std::vector<float> got;
  auto ones = ctx.from_host(std::vector<float>(per, 1.0f), {1, D, H, W}, "ones");
  for (int c = 0; c < C; ++c) {
    auto ta = ctx.from_host(std::vector<float>(x.begin() + c * per, x.begin() + (c + 1) * per), {1, D, H, W}, "att");
    auto to = ctx.tensor({1, D, H, W}, "out");
    ops::softmax_d_multiply(ctx, ones, ta, to, name);
    const auto h = ctx.to_host(to);
    got.insert(got.end(), h.begin(), h.end());
  }
  DVT_CHECK_CLOSE(got, expected.data, 1e-6, 1e-5);
}

