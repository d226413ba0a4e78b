// diff_volume against a naive CPU reference (dvt::diff_volume_ref, reference_ops.hpp).
//
// Tolerance: each value is a mean of CPG float32 differences of N(0,1) inputs (times att): the
// float32 rounding error is a few ulp of O(1) values, so atol 1e-6, rtol 1e-6; a wrong shift
// direction, group or the x<d rule gives errors of order 1.
#include <cstring>
#include <string>

#include "io/npy.hpp"
#include "ops/ops.hpp"
#include "runtime/context.hpp"
#include "runtime/device_class.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

namespace ops = dvanet::ops;

namespace {

void run(int C, int G, int D, int h, int w, bool with_att, unsigned seed) {
  auto& ctx = dvt::ctx();
  auto fl = dvt::randn(size_t(C) * h * w, seed), fr = dvt::randn(size_t(C) * h * w, seed + 1);
  auto att = dvt::randn(size_t(G) * h * w, seed + 2);
  auto tl = ctx.from_host(fl, {C, h, w}, "fl"), tr = ctx.from_host(fr, {C, h, w}, "fr");
  auto ta = ctx.from_host(att, {G, h, w}, "att");
  auto tout = ctx.tensor({G, D, h, w}, "vol");
  ops::diff_volume(ctx, tl, tr, with_att ? &ta : nullptr, tout);
  const auto ref = dvt::diff_volume_ref(fl, fr, with_att ? &att : nullptr, C, G, D, h, w);
  INFO("C " << C << " G " << G << " D " << D << " " << h << "x" << w << " att " << with_att);
  DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 1e-6, 1e-6);
}

}  // namespace

TEST_CASE("diff_volume on odd shapes") {
  run(12, 3, 5, 7, 11, false, 1);
  run(12, 3, 5, 7, 11, true, 2);
  run(7, 7, 3, 5, 9, true, 3);    // one channel per group
  run(10, 2, 13, 3, 9, false, 4);  // D > w: planes d >= w are all zero
}

TEST_CASE("diff_volume at the network's grouping (C=128, G=32)") {
  run(128, 32, 16, 8, 16, true, 5);
  run(128, 32, 12, 9, 13, false, 6);
}

// The class's vector width (device_class.hpp volume_vx: 8 x positions per work-item on CPUs, 1 on
// GPUs): the same operations per position in the same order, so the same bits, on rows cut by the
// vector width, with x < d inside a vector, D > w, with and without att, float and half storage.
TEST_CASE("diff_volume: the CPU vector variant and the GPU one give the same bits") {
  auto s = dvt::settings();
  s.device_profile = "nvidia-h100";
  dvanet::rt::Context gpu(dvt::test_device_index(), s);
  auto& cpu = dvt::ctx();
  REQUIRE(std::string(dvanet::rt::class_defaults(gpu.limits()).name) == "gpu");
  INFO("this device's class: " << dvanet::rt::class_defaults(cpu.limits()).name);
  struct Case {
    int C, G, D, h, w;
    bool att;
  };
  unsigned seed = 40;
  for (const Case c : {Case{12, 3, 5, 7, 11, false}, Case{12, 3, 21, 3, 29, true}, Case{8, 2, 40, 2, 37, true},
                       Case{128, 32, 24, 4, 64, true}, Case{10, 2, 13, 3, 9, false}})
    for (const auto dt : {dvanet::rt::DType::F32, dvanet::rt::DType::F16}) {
      INFO("C " << c.C << " G " << c.G << " D " << c.D << " " << c.h << "x" << c.w << " att " << c.att
                << " half " << (dt == dvanet::rt::DType::F16));
      const auto fl = dvt::randn(size_t(c.C) * c.h * c.w, ++seed), fr = dvt::randn(size_t(c.C) * c.h * c.w, ++seed);
      const auto att = dvt::randn(size_t(c.G) * c.h * c.w, ++seed);
      auto on = [&](dvanet::rt::Context& ctx) {
        auto tl = ctx.from_host(fl, {c.C, c.h, c.w}, "fl"), tr = ctx.from_host(fr, {c.C, c.h, c.w}, "fr");
        auto ta = ctx.from_host(att, {c.G, c.h, c.w}, "att");
        auto tout = ctx.tensor({c.G, c.D, c.h, c.w}, "vol", dt);
        ops::diff_volume(ctx, tl, tr, c.att ? &ta : nullptr, tout);
        return ctx.to_host(tout);
      };
      const auto a = on(cpu), b = on(gpu);
      REQUIRE(a.size() == b.size());
      size_t first = a.size();
      for (size_t i = 0; i < a.size() && first == a.size(); ++i)
        if (std::memcmp(&a[i], &b[i], sizeof(float)) != 0) first = i;
      INFO("first difference at " << first << ": " << (first < a.size() ? a[first] : 0.0f) << " vs "
                                  << (first < a.size() ? b[first] : 0.0f));
      CHECK(first == a.size());
    }
}

TEST_CASE("diff_volume hand-derived values") {
  // C=2, G=1 (mean of both channels), D=2, one row of 3: FL = [[1,2,3],[5,6,7]], FR = [[0,1,4],[2,2,2]].
  // d=0: ((1-0)+(5-2))/2=2, ((2-1)+(6-2))/2=2.5, ((3-4)+(7-2))/2=2;  d=1: x=0 -> 0,
  // x=1: ((2-0)+(6-2))/2=3, x=2: ((3-1)+(7-2))/2=3.5.
  auto& ctx = dvt::ctx();
  auto tl = ctx.from_host({1, 2, 3, 5, 6, 7}, {2, 1, 3}, "fl");
  auto tr = ctx.from_host({0, 1, 4, 2, 2, 2}, {2, 1, 3}, "fr");
  auto tout = ctx.tensor({1, 2, 1, 3}, "vol");
  ops::diff_volume(ctx, tl, tr, nullptr, tout);
  DVT_CHECK_CLOSE(ctx.to_host(tout), std::vector<double>({2, 2.5, 2, 0, 3, 3.5}), 1e-7, 0.0);
}

TEST_CASE("diff_volume rejects bad shapes") {
  auto& ctx = dvt::ctx();
  auto fl = ctx.tensor({12, 4, 5}, "fl"), fr = ctx.tensor({12, 4, 5}, "fr"), fr_bad = ctx.tensor({12, 4, 6}, "fr");
  auto out = ctx.tensor({3, 2, 4, 5}, "vol"), out_bad = ctx.tensor({5, 2, 4, 5}, "vol");
  auto att_bad = ctx.tensor({3, 4, 4}, "att");
  CHECK_THROWS_AS(ops::diff_volume(ctx, fl, fr_bad, nullptr, out), dvanet::InputError);
  CHECK_THROWS_AS(ops::diff_volume(ctx, fl, fr, nullptr, out_bad), dvanet::InputError);  // 12 % 5 != 0
  CHECK_THROWS_AS(ops::diff_volume(ctx, fl, fr, &att_bad, out), dvanet::InputError);
}

// PyTorch fixtures: tests/data/ops/diff_volume_*/ (left, right (1,C,H,W); out (1,G,D,H,W) float64).
TEST_CASE("diff_volume against the PyTorch fixtures") {
  auto& ctx = dvt::ctx();
  for (const std::string cs : {"diff_volume_c20_g5_d7", "diff_volume_c128_g32_d6", "diff_volume_c8_g2_d9_wide"}) {
    INFO("fixture " << cs);
    const std::string dir = "ops/" + cs + "/";
    const std::string params = dvt::data_path(dir + "params.txt");
    REQUIRE(dvt::param(params, "op") == "diff_volume");
    const int C = std::stoi(dvt::param(params, "channels")), G = std::stoi(dvt::param(params, "groups")),
              D = std::stoi(dvt::param(params, "disparities")), h = std::stoi(dvt::param(params, "height")),
              w = std::stoi(dvt::param(params, "width"));
    auto tl = ctx.from_host(dvanet::io::read_npy_f32(dvt::data_path(dir + "left.npy")), {C, h, w}, "left");
    auto tr = ctx.from_host(dvanet::io::read_npy_f32(dvt::data_path(dir + "right.npy")), {C, h, w}, "right");
    auto tout = ctx.tensor({G, D, h, w}, "vol");
    ops::diff_volume(ctx, tl, tr, nullptr, tout);
    const auto expect = dvanet::io::read_npy(dvt::data_path(dir + "out.npy"));
    REQUIRE(expect.numel() == int64_t(tout.numel()));
    DVT_CHECK_CLOSE(ctx.to_host(tout), expect.data, 1e-6, 1e-6);
  }
}

// The channel attention's convention in the network (docs/design.md, "Channel attention"): the
// difference volume is multiplied by sigmoid(f_att), one factor per (group, y, x), broadcast over
// d. The library fuses the multiply into diff_volume (its `att` input is the sigmoid, computed by
// the activation kernel); this checks that convention, sigmoid kernel included, against PyTorch's
// channel_attention_multiply fixture (volume (1,6,5,7,9), f_att (1,6,7,9), out float64).
TEST_CASE("channel attention multiply: sigmoid(f_att) broadcast over d, against the PyTorch fixture") {
  auto& ctx = dvt::ctx();
  const std::string dir = "ops/channel_attention_multiply/";
  REQUIRE(dvt::param(dvt::data_path(dir + "params.txt"), "op") == "channel_attention_multiply");
  const auto vol = dvanet::io::read_npy(dvt::data_path(dir + "volume.npy"));
  const auto fatt = dvanet::io::read_npy_f32(dvt::data_path(dir + "f_att.npy"));
  const auto want = dvanet::io::read_npy(dvt::data_path(dir + "out.npy"));
  const int G = 6, D = 5, h = 7, w = 9;
  REQUIRE(vol.numel() == int64_t(G) * D * h * w);
  REQUIRE(fatt.size() == size_t(G) * h * w);
  auto tf = ctx.from_host(fatt, {G, h, w}, "f_att");
  auto ts = ctx.tensor({G, h, w}, "sigmoid");
  ops::activation(ctx, tf, ts, ops::Act::Sigmoid, "sigmoid");
  const auto s = ctx.to_host(ts);
  std::vector<double> got(vol.data.size());
  for (int g = 0; g < G; ++g)
    for (int d = 0; d < D; ++d)
      for (int y = 0; y < h; ++y)
        for (int x = 0; x < w; ++x) {
          const size_t i = dvt::idx4(g, d, y, x, D, h, w);
          got[i] = vol.data[i] * double(s[dvt::idx3(g, y, x, h, w)]);
        }
  // float32 sigmoid (a few ulp) times O(1) values: measured max |diff| 1.5e-7 (2026-12-15, PoCL 3.1); bar 3e-7
  DVT_CHECK_CLOSE(got, want.data, 3e-7, 0.0);
}
