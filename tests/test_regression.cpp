// upsample_trilinear, disparity_regression (fused trilinear + softmax over disparity + soft-argmin)
// and softmax_d_multiply vs naive CPU references in double (reference_ops.hpp).
// Tolerances: trilinear |gpu - ref| <= 1e-5 + 1e-5*|ref| (float source coordinates);
// probabilities 1e-6 + 1e-4*|ref|; disparities 2e-4 + 1e-5*|ref| px; softmax_d 1e-6 + 1e-5*|ref|;
// confidence 5e-7 + 5e-6*|ref|.
#include <doctest/doctest.h>

#include <filesystem>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <vector>

#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

namespace ops = dvanet::ops;

namespace {

void check_regression(dvanet::rt::Context& ctx, int d, int h, int w, int maxdisp, int H, int W, float scale,
                      unsigned seed) {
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
  // With the confidence output: the same disparities, and the mass within +-2 px of the device's
  // own disparity matches the reference summed over the reference probabilities. Measured max error
  // 2.2e-7 where the confidence is small, 2.4e-6 where it is near 1 (the peaked case, scale 30).
  auto td3 = ctx.tensor({H, W}, "disp3");
  auto tc = ctx.tensor({H, W}, "conf");
  ops::disparity_regression(ctx, tl, maxdisp, td3, nullptr, "reg.conf", &tc);
  const auto d3 = ctx.to_host(td3);
  CHECK(d3 == ctx.to_host(td));
  const auto conf = ctx.to_host(tc);
  DVT_CHECK_CLOSE(conf, dvt::confidence_ref(rprob, d3, maxdisp, H, W), 5e-7, 5e-6);
  for (float c : conf) REQUIRE((c >= 0.0f && c <= 1.0f));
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

void regression_cases(dvanet::rt::Context& ctx) {
  check_regression(ctx, 5, 7, 13, 20, 28, 52, 1.0f, 1);   // the network's geometry (x4 in every axis)
  check_regression(ctx, 5, 7, 13, 20, 25, 49, 3.0f, 2);   // not a multiple of 4, peaked distributions
  check_regression(ctx, 5, 3, 4, 5, 3, 4, 2.0f, 3);       // identity upsampling: plain soft-argmin
  check_regression(ctx, 5, 2, 3, 64, 8, 12, 30.0f, 4);    // very peaked: max subtraction matters
  check_regression(ctx, 12, 5, 9, 48, 20, 36, 2.0f, 5);   // the network's 4x in disparity, 12 planes
}

TEST_CASE("disparity_regression: fused trilinear + softmax + soft-argmin") { regression_cases(dvt::ctx()); }

// The GPU form (one pixel per work-item, the planes streamed per pass: -DSTREAM=1) on this device
// under a GPU profile, held to the same bars; plan.json's options show which form ran.
TEST_CASE("disparity_regression: the GPU form (streamed planes) under a GPU profile") {
  auto s = dvt::settings();
  s.device_profile = "amd-mi250";
  const std::string dump = (std::filesystem::temp_directory_path() / ("dvanet_reg_" + std::to_string(getpid()))).string();
  s.dump_programs = dump;
  auto c = dvt::make_context(s);
  regression_cases(*c);
  int streamed = 0;
  for (const auto& kv : c->kernel_uses())
    if (kv.second.kernel == "disparity_regression") {
      CHECK(kv.second.options.find("-DXV=1 -DSTREAM=1") != std::string::npos);
      ++streamed;
    }
  CHECK(streamed == 2);  // DL 5 and 12
  c.reset();
  std::filesystem::remove_all(dump);
}

TEST_CASE("disparity_regression confidence: known answers") {
  auto& ctx = dvt::ctx();
  // Equal logits: P(d) = 1/20, disparity 9.5, planes 8..11 lie within +-2 px: confidence 4/20.
  auto flat = ctx.from_host(std::vector<float>(5 * 3 * 4, 0.0f), {1, 5, 3, 4}, "flat");
  auto td = ctx.tensor({3, 4}, "disp");
  auto tc = ctx.tensor({3, 4}, "conf");
  ops::disparity_regression(ctx, flat, 20, td, nullptr, "flat", &tc);
  for (float d : ctx.to_host(td)) CHECK(std::fabs(d - 9.5f) <= 1e-4f);  // measured 0
  for (float c : ctx.to_host(tc)) CHECK(std::fabs(c - 0.2f) <= 1e-6f);  // measured 0
  // One plane far above the others (identity upsampling, maxdisp = 5 planes): confidence 1 at the
  // peak, and a two-peak pixel (planes 0 and 4 equal, disparity 2, both within 2 px) is also 1,
  // while peaks at 0 and 19 of 20 planes (disparity 9.5) give almost 0.
  std::vector<float> peak(5 * 1 * 2, -50.0f);
  peak[3 * 2 + 0] = 50.0f;                        // pixel 0: plane 3
  peak[0 * 2 + 1] = 50.0f, peak[4 * 2 + 1] = 50.0f;  // pixel 1: planes 0 and 4
  auto tp = ctx.from_host(peak, {1, 5, 1, 2}, "peak");
  auto td2 = ctx.tensor({1, 2}, "disp2");
  auto tc2 = ctx.tensor({1, 2}, "conf2");
  ops::disparity_regression(ctx, tp, 5, td2, nullptr, "peak", &tc2);
  const auto d2 = ctx.to_host(td2), c2 = ctx.to_host(tc2);
  CHECK(std::fabs(d2[0] - 3.0f) <= 1e-4f);
  CHECK(std::fabs(d2[1] - 2.0f) <= 1e-4f);
  CHECK(std::fabs(c2[0] - 1.0f) <= 1e-6f);
  CHECK(std::fabs(c2[1] - 1.0f) <= 1e-6f);
  std::vector<float> two(20, -50.0f);
  two[0] = 50.0f, two[19] = 50.0f;
  auto tt = ctx.from_host(two, {1, 20, 1, 1}, "two");
  auto td3 = ctx.tensor({1, 1}, "disp3");
  auto tc3 = ctx.tensor({1, 1}, "conf3");
  ops::disparity_regression(ctx, tt, 20, td3, nullptr, "two", &tc3);
  CHECK(std::fabs(ctx.to_host(td3)[0] - 9.5f) <= 1e-3f);
  CHECK(ctx.to_host(tc3)[0] <= 1e-6f);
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
  auto tc = ctx.tensor({28, 51}, "conf");
  CHECK_THROWS_AS(ops::disparity_regression(ctx, tl, 20, td, nullptr, "bad.conf", &tc), dvanet::InputError);
  auto up = ctx.tensor({2, 20, 28, 52}, "up");
  CHECK_THROWS_AS(ops::upsample_trilinear(ctx, tl, up, "bad.up"), dvanet::InputError);
}

TEST_CASE("softmax_d_multiply") {
  auto& ctx = dvt::ctx();
  {
    // 35 channels: on CPUs a work-item takes 32 channels, so a second group of 3 (its remainder).
    const int C = 35, D = 5, H = 3, W = 11;
    const auto in = dvt::randn(size_t(C) * D * H * W, 42);
    const auto att = dvt::randn(size_t(D) * H * W, 43, 4.0f);
    auto ti = ctx.from_host(in, {C, D, H, W}, "in");
    auto ta = ctx.from_host(att, {1, D, H, W}, "att");
    auto to = ctx.tensor({C, D, H, W}, "out");
    ops::softmax_d_multiply(ctx, ti, ta, to, "test.softmax_d.35");
    DVT_CHECK_CLOSE(ctx.to_host(to), dvt::softmax_d_multiply_ref(in, att, C, D, H, W), 1e-6, 1e-5);
  }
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

