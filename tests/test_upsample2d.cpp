// upsample_bilinear (align_corners=True) and the fused depth_regression against naive references
// (reference_ops.hpp).
//
// Reference coordinates are computed in double: s = o * (n_in-1)/(n_out-1). The kernel computes them
// in float32 like PyTorch; the interpolation weight then differs by <= ~1e-7 * n_in, which moves a
// value by <= |difference of neighbours| * 1e-7 * n_in (< 1e-5 here for N(0,1) inputs and
// n_in <= 64), hence atol 2e-5, rtol 1e-5. Depth: softmax over C channels of such values, then a mean
// of c/(C-1) in [0,1]: error below 2e-5 as well; a wrong corner, an off-by-one in the source index,
// or a softmax without the c/(C-1) weights changes results by > 1e-3.
#include <string>

#include "io/npy.hpp"
#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

namespace ops = dvanet::ops;

namespace {

void run_upsample(int C, int h, int w, int H, int W, unsigned seed) {
  auto& ctx = dvt::ctx();
  auto in = dvt::randn(size_t(C) * h * w, seed);
  auto tin = ctx.from_host(in, {C, h, w}, "in");
  auto tout = ctx.tensor({C, H, W}, "out");
  ops::upsample_bilinear(ctx, tin, tout, "up");
  const auto ref = dvt::upsample_bilinear_ref(in, C, h, w, H, W);
  INFO(C << "x" << h << "x" << w << " -> " << H << "x" << W);
  DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 2e-5, 1e-5);
}

void run_depth(int C, int h, int w, int H, int W, unsigned seed, float scale) {
  auto& ctx = dvt::ctx();
  auto f = dvt::randn(size_t(C) * h * w, seed, scale);
  auto tf = ctx.from_host(f, {C, h, w}, "fatt");
  auto tout = ctx.tensor({H, W}, "depth");
  ops::depth_regression(ctx, tf, tout);
  const auto ref = dvt::depth_regression_ref(f, C, h, w, H, W);
  INFO("depth C " << C << " " << h << "x" << w << " -> " << H << "x" << W << " logit scale " << scale);
  DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 2e-5, 1e-5);
}

}  // namespace

TEST_CASE("upsample_bilinear align_corners on odd shapes") {
  run_upsample(5, 7, 9, 13, 27, 1);
  run_upsample(3, 13, 27, 13, 27, 2);  // same size: identity
  run_upsample(2, 1, 5, 4, 11, 3);     // single source row
  run_upsample(2, 6, 4, 1, 1, 4);      // single output pixel: the top-left value
  run_upsample(7, 8, 16, 32, 64, 5);   // x4 as in the depth branch
}

TEST_CASE("upsample_bilinear hits the source pixels at the corners (hand-derived)") {
  // align_corners=True maps output (0,0) to source (0,0) and output (H-1,W-1) to source (h-1,w-1);
  // 2x2 -> 3x3: the centre is the mean of the 4 inputs, edge midpoints the mean of 2.
  auto& ctx = dvt::ctx();
  auto tin = ctx.from_host({1, 2, 3, 4}, {1, 2, 2}, "in");
  auto tout = ctx.tensor({1, 3, 3}, "out");
  ops::upsample_bilinear(ctx, tin, tout, "corners");
  const std::vector<double> expect = {1, 1.5, 2, 2, 2.5, 3, 3, 3.5, 4};
  DVT_CHECK_CLOSE(ctx.to_host(tout), expect, 1e-6, 0.0);
}

TEST_CASE("depth_regression on odd shapes and the network's C=32") {
  run_depth(32, 7, 9, 28, 36, 10, 1.0f);
  run_depth(32, 8, 16, 32, 64, 11, 8.0f);  // peaked softmax (large logits): max subtraction matters
  run_depth(5, 13, 27, 13, 27, 12, 1.0f);  // same size
  run_depth(2, 3, 5, 11, 19, 13, 30.0f);   // C=2, logits up to ~100 (exp overflows without the max)
}

TEST_CASE("depth_regression of constant logits is 1/2 (hand-derived)") {
  // softmax of equal logits is uniform: sum_c c/(C-1) / C = 1/2 for any C.
  auto& ctx = dvt::ctx();
  const int C = 32, h = 3, w = 4;
  auto tf = ctx.from_host(std::vector<float>(size_t(C) * h * w, 3.0f), {C, h, w}, "f");
  auto tout = ctx.tensor({12, 16}, "z");
  ops::depth_regression(ctx, tf, tout);
  DVT_CHECK_CLOSE(ctx.to_host(tout), std::vector<double>(12 * 16, 0.5), 1e-6, 0.0);
}

TEST_CASE("upsample / depth reject bad shapes") {
  auto& ctx = dvt::ctx();
  auto in = ctx.tensor({3, 4, 4}, "in");
  auto bad = ctx.tensor({2, 8, 8}, "out");
  CHECK_THROWS_AS(ops::upsample_bilinear(ctx, in, bad, "bad"), dvanet::InputError);
  auto bad_depth = ctx.tensor({2, 8, 8}, "depth");
  CHECK_THROWS_AS(ops::depth_regression(ctx, in, bad_depth), dvanet::InputError);
}

// PyTorch fixtures (tests/data/ops/, float64 expected outputs from the float32 inputs).
TEST_CASE("upsample_bilinear and depth_regression against the PyTorch fixtures") {
  auto& ctx = dvt::ctx();
  {
    const std::string dir = "ops/upsample_bilinear_7x13_to_25x49/";
    const std::string params = dvt::data_path(dir + "params.txt");
    REQUIRE(dvt::param(params, "align_corners") == "1");
    std::vector<int64_t> xs;
    auto x = dvanet::io::read_npy_f32(dvt::data_path(dir + "x.npy"), &xs);
    REQUIRE(xs.size() == 4);
    const int C = int(xs[1]), h = int(xs[2]), w = int(xs[3]);
    const int H = std::stoi(dvt::param(params, "out_height")), W = std::stoi(dvt::param(params, "out_width"));
    auto tin = ctx.from_host(x, {C, h, w}, "x");
    auto tout = ctx.tensor({C, H, W}, "out");
    ops::upsample_bilinear(ctx, tin, tout, "fixture");
    DVT_CHECK_CLOSE(ctx.to_host(tout), dvanet::io::read_npy(dvt::data_path(dir + "out.npy")).data, 2e-5, 1e-5);
  }
  {
    // The fixture weights channels by float32(c)*float32(1/31); the kernel divides by 31 exactly:
    // <= 6e-8 apart (tests/data/README.md), inside the tolerance.
    const std::string dir = "ops/depth_regression_7x13_to_25x49/";
    const std::string params = dvt::data_path(dir + "params.txt");
    std::vector<int64_t> xs;
    auto x = dvanet::io::read_npy_f32(dvt::data_path(dir + "x.npy"), &xs);
    REQUIRE(xs.size() == 4);
    const int C = int(xs[1]), h = int(xs[2]), w = int(xs[3]);
    REQUIRE(C == std::stoi(dvt::param(params, "channels")));
    const int H = std::stoi(dvt::param(params, "height")), W = std::stoi(dvt::param(params, "width"));
    auto tin = ctx.from_host(x, {C, h, w}, "fatt");
    auto tout = ctx.tensor({H, W}, "depth");
    ops::depth_regression(ctx, tin, tout);
    DVT_CHECK_CLOSE(ctx.to_host(tout), dvanet::io::read_npy(dvt::data_path(dir + "out.npy")).data, 2e-5, 1e-5);
  }
}
