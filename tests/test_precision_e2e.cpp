// Precision::FP16 through the whole network (README "Precision"): the official fixture (the original
// code's float64 answer) and the bundled model's fixtures, each against float64 and against this
// library's own fp32 run; a traced half volume against the original's; the planned device memory at
// 384x1248 / maxdisp 192 against the fp32 plan. Bars at about twice the error measured on
// 2026-12-18 (PoCL 3.1, Intel Xeon, default path unless named; the measured values beside them).
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "dvanet/weights.hpp"
#include "io/image.hpp"
#include "io/npy.hpp"
#include "model/network.hpp"
#include "test_util.hpp"

namespace {

const std::string kModel = std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.safetensors";

dvanet::Model make(const std::string& weights, int maxdisp, dvanet::Precision p,
                   dvanet::Conv3dPath path = dvanet::Conv3dPath::Auto) {
  dvanet::ModelOptions o;
  o.device = dvt::test_device_index();
  o.weights = weights;
  o.maxdisp = maxdisp;
  o.precision = p;
  o.conv3d_path = path;
  return dvanet::Model(o);
}

struct Bars {
  double mean64, max64;  // vs the float64 answer
  double mean32, max32;  // vs this library's fp32 run
  // the tail vs the float64 answer: shares of the pixels more than 0.5 px and 1 px off, and the
  // 99.9th percentile of |error| (px)
  double over05, over1, p999;
};

void check_case(dvanet::Model& m16, dvanet::Model& m32, const std::string& dir, const Bars& b) {
  const auto left = dvanet::io::load_image_rgb8(dvt::data_path(dir + "left.png"));
  const auto right = dvanet::io::load_image_rgb8(dvt::data_path(dir + "right.png"));
  const auto o16 = m16.run(left, right), o32 = m32.run(left, right);
  const auto d64 = dvanet::io::read_npy(dvt::data_path(dir + "disparity_fp64.npy"));
  auto r64 = dvt::allclose(o16.disparity, d64.data, b.max64, 0.0);
  auto r32 = dvt::allclose(o16.disparity, o32.disparity, b.max32, 0.0);
  // the tail of the error (a max bar alone lets a small broken region pass): the share of pixels
  // more than 0.5 px and 1 px off, and the 99.9th percentile
  std::vector<double> e(o16.disparity.size());
  for (size_t i = 0; i < e.size(); ++i) e[i] = std::fabs(double(o16.disparity[i]) - double(d64.data[i]));
  const double over05 = double(std::count_if(e.begin(), e.end(), [](double v) { return v > 0.5; })) / double(e.size());
  const double over1 = double(std::count_if(e.begin(), e.end(), [](double v) { return v > 1.0; })) / double(e.size());
  std::nth_element(e.begin(), e.begin() + long(e.size() * 999 / 1000), e.end());
  const double p999 = e[e.size() * 999 / 1000];
  MESSAGE(dir << " fp16 vs fp64 tail: share > 0.5 px " << over05 << ", > 1 px " << over1 << ", 99.9th percentile " << p999);
  MESSAGE(dir << " fp16 vs fp64: mean " << r64.mean_abs << " (bar " << b.mean64 << "), max " << r64.max_abs << " (bar "
              << b.max64 << "); vs fp32: mean " << r32.mean_abs << " (bar " << b.mean32 << "), max " << r32.max_abs
              << " (bar " << b.max32 << ")");
  CHECK(over05 <= b.over05);
  CHECK(over1 <= b.over1);
  CHECK(p999 <= b.p999);
  CHECK(r64.ok);  // every pixel within the max bar; NaN fails
  CHECK(r64.mean_abs <= b.mean64);
  CHECK(r32.ok);
  CHECK(r32.mean_abs <= b.mean32);
  CHECK(o16.disparity != o32.disparity);  // the fp16 path did run
}

}  // namespace

TEST_CASE("fp16 network: the official fixture and the padded crop, default and direct conv3d paths") {
  const std::string ckpt = dvt::data_path("e2e/official/weights.ckpt");
  auto m32 = make(ckpt, 64, dvanet::Precision::FP32);
  {
    auto m16 = make(ckpt, 64, dvanet::Precision::FP16);
    // The original weights drive the cost logits to about 120 (mean 28), where half's step is 0.06:
    // the rounding of some 40 layers adds up (traced logits below). measured (PoCL; Intel): official
    // vs fp64 mean 0.0750, max 2.858; 0.0797 / 4.209; vs fp32 0.0749 / 2.853; 0.0796 / 4.203;
    // crop_100x150 0.0799 / 1.163; 0.0775 / 1.358, vs fp32 0.0799 / 1.168; 0.0774 / 1.365.
    // Re-measured 2026-12-25 on the AMD EPYC (2 cores, loaded; PoCL 3.1; Intel's CPU runtime):
    // official mean 0.0745 / 0.0815, max 2.625 / 2.730, share > 0.5 px 2.54 % / 3.26 %, > 1 px
    // 0.446 % / 0.699 %, 99.9th percentile 1.468 / 1.708 px; crop_100x150 mean 0.0825 / 0.0785, max
    // 1.219 / 1.040, > 0.5 px 2.33 % / 1.77 %, > 1 px 0.107 % / 0.0067 %, 99.9th 1.026 / 0.840 px.
    // The max bars stay at twice the largest max seen (the Intel Xeon's 4.209 px): the max is a
    // handful of pixels whose logits sit where half's step is coarsest and moves with the machine's
    // summation order (2.6 to 4.2 px on the same fixture); the tail bars (twice the larger of the two
    // runtimes' figures) bound everything but those pixels, so a broken region of more than 0.1 %
    // of the image fails even where the max bar would let it pass.
    check_case(m16, m32, "e2e/official/", {0.16, 8.4, 0.16, 8.4, 0.065, 0.014, 3.4});
    check_case(m16, m32, "e2e/crop_100x150/", {0.16, 2.7, 0.16, 2.7, 0.047, 0.0022, 2.1});
  }
  {
    auto d16 = make(ckpt, 64, dvanet::Precision::FP16, dvanet::Conv3dPath::Direct);
    // measured (PoCL; Intel): vs fp64 mean 0.0848, max 3.079; 0.0935 / 3.215; vs fp32 0.0847 / 3.067;
    // 0.0934 / 3.202. 2026-12-25 (AMD EPYC): mean 0.0928 / 0.0863, max 3.455 / 2.795, > 0.5 px
    // 3.89 % / 3.59 %, > 1 px 0.870 % / 0.647 %, 99.9th percentile 1.952 / 1.712 px
    check_case(d16, m32, "e2e/official/", {0.19, 6.5, 0.19, 6.5, 0.078, 0.0175, 3.9});
  }
}

TEST_CASE("fp16 network: the bundled model on its fixtures") {
  auto m32 = make(kModel, 128, dvanet::Precision::FP32);
  auto m16 = make(kModel, 128, dvanet::Precision::FP16);
  // measured (PoCL; Intel): crop_128x96 vs fp64 mean 2.47e-4, max 1.40e-3; 2.55e-4 / 1.40e-3; vs
  // fp32 the same; pad_100x80 3.89e-4 / 2.88e-3; 3.78e-4 / 2.88e-3, vs fp32 3.89e-4 / 2.87e-3
  // (no pixel is 0.5 px off: the tail bars are the max bar)
  check_case(m16, m32, "bundled/crop_128x96/", {5.1e-4, 2.8e-3, 5.1e-4, 2.8e-3, 0, 0, 2.8e-3});
  check_case(m16, m32, "bundled/pad_100x80/", {7.8e-4, 5.8e-3, 7.8e-4, 5.8e-3, 0, 0, 5.8e-3});
}

TEST_CASE("fp16 network: a traced half volume downloads as float and matches the original's") {
  using namespace dvanet;
  const std::string dir = "e2e/official/";
  const std::string ckpt = dvt::data_path(dir + "weights.ckpt");
  auto s = dvt::settings();
  s.precision = Precision::FP16;
  auto ctx = dvt::make_context(s);
  const WeightMap wm = load_weights(ckpt);
  const net::NetWeights w = net::load_network(*ctx, wm, ckpt);
  std::vector<int64_t> shape;
  const auto left = io::read_npy_f32(dvt::data_path(dir + "input_left.npy"), &shape);
  const auto right = io::read_npy_f32(dvt::data_path(dir + "input_right.npy"));
  REQUIRE(shape.size() == 4);
  const int H = int(shape[2]), W = int(shape[3]);
  net::Workspace ws(*ctx);
  ws.prepare(H, W, 64, false, true);
  CHECK(ws.at("vA").half());
  CHECK(ws.at("trace_volume_diff").half());
  CHECK(!ws.at("feat_l").half());
  CHECK(!ws.at("disp").half());
  ctx->upload(ws.at("left").buf, left.data(), left.size() * 4, "left");
  ctx->upload(ws.at("right").buf, right.data(), right.size() * 4, "right");
  std::map<std::string, std::vector<float>> traced;
  net::forward(*ctx, w, ws, 64, false, nullptr,
               [&](const std::string& name, const rt::Tensor& t) { traced[name] = ctx->to_host(t, name); });
  // Deeper intermediates: the error grows along the 3D part (measured max / mean, PoCL; Intel:
  // attention block 4.98e-3 / 7.29e-4; 4.52e-3 / 7.23e-4, classif_att_dis 0.0339 / 3.68e-3; 0.0310 /
  // 3.68e-3, classif0 0.420 / 0.0377; 0.452 / 0.0390).
  struct Inter {
    std::string name;
    double max, mean;
  };
  for (const Inter& in : {Inter{"volume_agg_4_attention_block", 0.01, 1.5e-3}, Inter{"classif_att_dis", 0.068, 7.4e-3},
                          Inter{"classif0", 0.91, 0.078}}) {
    REQUIRE(traced.count(in.name) == 1);
    auto rr = dvt::allclose(traced[in.name], io::read_npy(dvt::data_path(dir + in.name + ".npy")).data, in.max, 0.0);
    MESSAGE(in.name << " fp16: max |diff| " << rr.max_abs << " (bar " << in.max << "), mean " << rr.mean_abs << " (bar "
                    << in.mean << ")");
    CHECK(rr.ok);
    CHECK(rr.mean_abs <= in.mean);
  }
  const auto ref = io::read_npy(dvt::data_path(dir + "volume_diff.npy"));
  REQUIRE(traced.count("volume_diff") == 1);
  // The fp32 features (fp32 bar of test_network: 4.2e-4) rounded to half: rtol 1e-3 (2^-11 = 4.9e-4
  // x2); measured max 0.0155 at |value| up to 36.
  auto r = dvt::allclose(traced["volume_diff"], ref.data, 4.2e-4, 1e-3);
  MESSAGE("volume_diff fp16: max |diff| " << r.max_abs << ", mean " << r.mean_abs << "; " << r.first);
  CHECK(r.ok);
}

TEST_CASE("fp16 memory plan: at 384x1248, maxdisp 192 at most 55 % of fp32's") {
  auto m32 = make(kModel, 192, dvanet::Precision::FP32);
  auto m16 = make(kModel, 192, dvanet::Precision::FP16);
  const double b32 = double(m32.memory_needed(1248, 384)), b16 = double(m16.memory_needed(1248, 384));
  MESSAGE("planned device memory fp32 " << b32 / (1 << 20) << " MiB, fp16 " << b16 / (1 << 20) << " MiB ("
                                        << 100 * b16 / b32 << " %)");
  CHECK(b16 <= 0.55 * b32);  // measured 837.9 / 457.0 MiB: 54.5 % (841.4 / 460.6 before the weights held only their route's layout)
  CHECK(b16 >= 0.40 * b32);  // the 2D features stay float32: not a plan that forgot half of it
}
