// conv3d vs a naive CPU reference (double accumulation) on odd shapes: k 1 and 3, stride 1 and 2,
// every activation, with and without residual, output channel counts that exercise every tile
// width (partial channel blocks) and widths that exercise the x border path.
// Tolerance: |gpu - ref| <= 2e-5 + 1e-4 * |ref| (float32 accumulation over <= 27*64 terms).
#include <doctest/doctest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

using dvanet::ops::Act;
namespace ops = dvanet::ops;

namespace {

using dvt::conv3d_ref;

struct Case {
  int cin, cout, D, H, W, k, s;
  Act act;
  bool residual;
};

// atol_rms > 0: the absolute tolerance becomes 2e-5 + atol_rms * rms(ref) (Winograd F(4), whose
// transforms carry factors up to 8 per axis and round at the scale of the whole output).
void run_case(const Case& c, unsigned seed, double atol_rms = 0.0) {
  auto& ctx = dvt::ctx();
  const auto in = dvt::randn(size_t(c.cin) * c.D * c.H * c.W, seed);
  const auto w = dvt::randn(size_t(c.cout) * c.cin * c.k * c.k * c.k, seed + 1, 0.2f);
  const auto b = dvt::randn(size_t(c.cout), seed + 2, 0.5f);
  int Do, Ho, Wo;
  const std::vector<int> oshape = {c.cout, ops::conv_out(c.D, c.k, c.s), ops::conv_out(c.H, c.k, c.s),
                                   ops::conv_out(c.W, c.k, c.s)};
  std::vector<float> res;
  if (c.residual) res = dvt::randn(size_t(oshape[0]) * oshape[1] * oshape[2] * oshape[3], seed + 3);
  const auto ref = conv3d_ref(in, c.cin, c.D, c.H, c.W, w, b, c.cout, c.k, c.s, c.act, c.residual ? &res : nullptr,
                              Do, Ho, Wo);
  REQUIRE(std::vector<int>{c.cout, Do, Ho, Wo} == oshape);

  auto cw = ops::conv3d_weights(ctx, w, b, c.cout, c.cin, c.k, c.s, "test.conv3d");
  auto tin = ctx.from_host(in, {c.cin, c.D, c.H, c.W}, "in");
  auto tout = ctx.tensor(oshape, "out");
  dvanet::rt::Tensor tres;
  if (c.residual) tres = ctx.from_host(res, oshape, "res");
  ops::conv3d(ctx, tin, tout, cw, c.act, c.residual ? &tres : nullptr);
  const auto got = ctx.to_host(tout);
  INFO("cin " << c.cin << " cout " << c.cout << " in " << c.D << "x" << c.H << "x" << c.W << " k " << c.k << " s "
              << c.s << " act " << int(c.act) << " residual " << c.residual);
  double rms = 0;
  for (double v : ref) rms += v * v;
  rms = std::sqrt(rms / double(std::max<size_t>(1, ref.size())));
  DVT_CHECK_CLOSE(got, ref, 2e-5 + atol_rms * rms, 1e-4);
}

}  // namespace

// The cases are chosen to need few distinct programs (PoCL builds each (k, stride, tile) variant
// once, about 2 s of CPU): cout 7 uses the 4-channel tile on every device.
TEST_CASE("conv3d k3 and k1, stride 1 and 2, every activation, odd shapes") {
  const Act acts[] = {Act::None, Act::ReLU, Act::LeakyReLU, Act::SiLU, Act::Sigmoid};
  unsigned seed = 10;
  for (Act a : acts) {
    for (int s : {1, 2}) {
      run_case({5, 7, 5, 7, 13, 3, s, a, false}, seed += 10);
      run_case({5, 7, 5, 7, 13, 1, s, a, false}, seed += 10);
    }
  }
}

TEST_CASE("conv3d with residual (added before the activation)") {
  run_case({5, 7, 5, 7, 13, 3, 1, Act::ReLU, true}, 101);
  run_case({5, 7, 6, 9, 11, 3, 2, Act::LeakyReLU, true}, 102);
  run_case({7, 5, 3, 5, 9, 1, 1, Act::ReLU, true}, 103);
  run_case({4, 6, 3, 6, 11, 3, 1, Act::None, true}, 104);
}

TEST_CASE("conv3d x border path: widths 1 to 4 and wide rows") {
  for (int W : {1, 2, 3, 4, 17, 40}) {
    run_case({3, 5, 3, 3, W, 3, 1, Act::None, false}, 500 + W);
    run_case({3, 5, 3, 3, W, 3, 2, Act::None, false}, 600 + W);
  }
}

TEST_CASE("conv3d at network channel counts (wide tiles, partial channel blocks)") {
  run_case({32, 32, 4, 6, 10, 3, 1, Act::ReLU, false}, 700);
  run_case({32, 64, 4, 6, 10, 3, 2, Act::ReLU, true}, 701);
  run_case({64, 64, 2, 3, 5, 3, 1, Act::LeakyReLU, false}, 702);
  run_case({16, 20, 3, 7, 13, 3, 1, Act::SiLU, true}, 703);  // 20 = one full and one partial 16-block
  run_case({6, 17, 3, 5, 13, 3, 2, Act::None, false}, 704);
  run_case({32, 1, 4, 6, 10, 3, 1, Act::None, false}, 705);  // classifier: 32 -> 1
  run_case({8, 3, 3, 5, 13, 3, 1, Act::ReLU, true}, 706);
  run_case({9, 9, 3, 5, 13, 3, 1, Act::None, false}, 707);
}

TEST_CASE("conv3d is deterministic and rejects bad shapes") {
  auto& ctx = dvt::ctx();
  const int cin = 6, cout = 9, D = 4, H = 5, W = 7;
  const auto in = dvt::randn(size_t(cin) * D * H * W, 900);
  const auto w = dvt::randn(size_t(cout) * cin * 27, 901, 0.2f);
  auto cw = ops::conv3d_weights(ctx, w, {}, cout, cin, 3, 1, "det");
  auto tin = ctx.from_host(in, {cin, D, H, W}, "in");
  auto a = ctx.tensor({cout, D, H, W}, "a");
  auto b = ctx.tensor({cout, D, H, W}, "b");
  ops::conv3d(ctx, tin, a, cw, Act::SiLU);
  ops::conv3d(ctx, tin, b, cw, Act::SiLU);
  const auto ha = ctx.to_host(a), hb = ctx.to_host(b);
  CHECK(ha == hb);
  // The zero bias of a layer without bias: compare with an explicit zero bias through the reference.
  int Do, Ho, Wo;
  const auto ref = conv3d_ref(in, cin, D, H, W, w, {}, cout, 3, 1, Act::SiLU, nullptr, Do, Ho, Wo);
  DVT_CHECK_CLOSE(ha, ref, 2e-5, 1e-4);

  auto wrong = ctx.tensor({cout, D, H, W + 1}, "wrong");
  CHECK_THROWS_AS(ops::conv3d(ctx, tin, wrong, cw, Act::None), dvanet::InputError);
  auto bad_in = ctx.tensor({cin + 1, D, H, W}, "bad_in");
  CHECK_THROWS_AS(ops::conv3d(ctx, bad_in, a, cw, Act::None), dvanet::InputError);
  auto bad_res = ctx.tensor({cout, D, H, W - 1}, "bad_res");
  CHECK_THROWS_AS(ops::conv3d(ctx, tin, a, cw, Act::None, &bad_res), dvanet::InputError);
  CHECK_THROWS_AS(ops::conv3d_weights(ctx, w, {}, cout, cin, 5, 1, "k5"), dvanet::InputError);
  CHECK_THROWS_AS(ops::conv3d_weights(ctx, std::vector<float>(10), {}, cout, cin, 3, 1, "short"), dvanet::InputError);
}

// ---- PyTorch fixtures (tests/data/ops/conv3d_*, see tests/data/README.md): Conv3d (no bias) ->
// [BN eval] -> act; float64 expected outputs. BN is folded here in double (w*g/sqrt(v+eps),
// beta - mean*g/sqrt(v+eps)), rounded once to float.
namespace {
std::string fx(const std::string& c, const std::string& f) { return dvt::op_fixture(c, f); }

std::vector<int> drop_batch(const std::vector<int64_t>& s) {
  REQUIRE(s.size() >= 2);
  REQUIRE(s[0] == 1);
  return std::vector<int>(s.begin() + 1, s.end());
}
}  // namespace

namespace {
// One PyTorch fixture of tests/data/ops/ through ops::conv3d (BN folded here, in double).
void run_fixture(const std::string& name) {
  auto& ctx = dvt::ctx();
  INFO("fixture " << name);
  const std::string params = fx(name, "params.txt");
  const int cin = std::stoi(dvt::param(params, "cin")), cout = std::stoi(dvt::param(params, "cout"));
  const int k = std::stoi(dvt::param(params, "kernel")), s = std::stoi(dvt::param(params, "stride"));
  const Act act = dvt::parse_act(dvt::param(params, "act"));
  std::vector<int64_t> xs, ws;
  const auto x = dvanet::io::read_npy_f32(fx(name, "x.npy"), &xs);
  const auto w = dvanet::io::read_npy_f32(fx(name, "weight.npy"), &ws);
  REQUIRE(ws == std::vector<int64_t>{cout, cin, k, k, k});
  std::vector<float> wf(w.size()), bf(size_t(cout), 0.0f);
  if (dvt::param(params, "bn") == "1") {
    const double eps = std::stod(dvt::param(params, "bn_eps"));
    const auto g = dvanet::io::read_npy_f32(fx(name, "bn_gamma.npy"));
    const auto be = dvanet::io::read_npy_f32(fx(name, "bn_beta.npy"));
    const auto mu = dvanet::io::read_npy_f32(fx(name, "bn_mean.npy"));
    const auto var = dvanet::io::read_npy_f32(fx(name, "bn_var.npy"));
    const size_t per = w.size() / cout;
    for (int co = 0; co < cout; ++co) {
      const double f = double(g[co]) / std::sqrt(double(var[co]) + eps);
      for (size_t i = 0; i < per; ++i) wf[co * per + i] = float(double(w[co * per + i]) * f);
      bf[co] = float(double(be[co]) - double(mu[co]) * f);
    }
  } else {
    wf = w;
  }
  const auto expected = dvanet::io::read_npy(fx(name, "out.npy"));
  const auto oshape = drop_batch(expected.shape);
  auto cw = ops::conv3d_weights(ctx, wf, bf, cout, cin, k, s, name);
  auto tin = ctx.from_host(x, drop_batch(xs), "x");
  auto tout = ctx.tensor(oshape, "out");
  ops::conv3d(ctx, tin, tout, cw, act);
  DVT_CHECK_CLOSE(ctx.to_host(tout), expected.data, 2e-5, 1e-4);
}
}  // namespace

TEST_CASE("conv3d matches the PyTorch fixtures") {
  for (const char* name : {"conv3d_k3_s1_relu", "conv3d_k3_s2_relu", "conv3d_k1_s1_bn", "conv3d_k3_s1_leaky",
                           "conv3d_k3_s1_nobn_cout1"})
    run_fixture(name);
}

// ---- The im2col3d + CLBlast SGEMM path (Conv3dPath::CLBlast) against the same references. ----
namespace rt = dvanet::rt;
namespace {
// Selects the conv3d path of the shared context for one scope; restores the previous one at its end
// (also on a failed REQUIRE).
struct Conv3dPathGuard : dvt::ScopedOps {
  explicit Conv3dPathGuard(rt::Conv3dPath p) : ScopedOps([p](rt::OpSettings& o) { o.conv3d_path = p; }) {}
};

}  // namespace

// The GPU mapping of the direct kernel (cl/conv3d_rows.cl, LINEAR=1: (row, x tile) indexed linearly,
// branch-free x borders), forced on this device: the cases above (every k, stride, border width,
// channel count) at the same tolerance, and bit-identical to the row mapping (the same arithmetic in
// the same order; only the indexing and the border reads differ).
TEST_CASE("conv3d direct kernel, linear mapping: odd shapes, borders, bit-identical to rows") {
  auto& ctx = dvt::ctx();
  dvt::ScopedOps direct([](rt::OpSettings& o) {
    o.conv3d_path = rt::Conv3dPath::Direct;
    o.conv3d_map = rt::Conv3dMap::Linear;
    o.conv3d_head = rt::Toggle::Off;  // the 32 -> 1 case below on this mapping too
  });
  unsigned seed = 3000;
  for (int s : {1, 2}) {
    run_case({5, 7, 5, 7, 13, 3, s, Act::LeakyReLU, s == 1}, seed += 10);
    run_case({5, 7, 5, 7, 13, 1, s, Act::SiLU, false}, seed += 10);
    for (int W : {1, 2, 3, 4, 17, 40}) run_case({3, 5, 3, 3, W, 3, s, Act::None, false}, seed += 10);
  }
  run_case({32, 32, 4, 6, 10, 3, 1, Act::ReLU, true}, 3100);
  run_case({32, 64, 4, 6, 10, 3, 2, Act::ReLU, true}, 3101);
  run_case({16, 20, 3, 7, 13, 3, 1, Act::SiLU, true}, 3102);
  run_case({32, 1, 4, 6, 10, 3, 1, Act::None, false}, 3103);
  CHECK(ctx.last_launch().find(" linear") != std::string::npos);

  const int cin = 6, cout = 9, D = 3, H = 5, W = 11;
  const auto in = dvt::randn(size_t(cin) * D * H * W, 3200);
  const auto w = dvt::randn(size_t(cout) * cin * 27, 3201, 0.2f);
  auto tin = ctx.from_host(in, {cin, D, H, W}, "in");
  for (int s : {1, 2}) {
    const std::vector<int> shape = {cout, ops::conv_out(D, 3, s), ops::conv_out(H, 3, s), ops::conv_out(W, 3, s)};
    auto run = [&](rt::Conv3dMap map) {
      dvt::ScopedOps m([map](rt::OpSettings& o) { o.conv3d_map = map; });
      // Uploaded under the mapping: the weights carry the plan resolved then (ops/layer_plan.hpp).
      const auto cw = ops::conv3d_weights(ctx, w, {}, cout, cin, 3, s, "map");
      auto tout = ctx.tensor(shape, "out");
      ops::conv3d(ctx, tin, tout, cw, Act::ReLU, nullptr);
      return ctx.to_host(tout);
    };
    const auto rows = run(rt::Conv3dMap::Rows);
    CHECK(ctx.last_launch().find(" linear") == std::string::npos);
    CHECK(run(rt::Conv3dMap::Linear) == rows);
  }
  rt::OpSettings bad = ctx.settings().ops;
  bad.conv3d_map = rt::Conv3dMap(4);
  CHECK_THROWS_AS(ctx.set_op_settings(bad), dvanet::InputError);
}

// The interleaved mapping (cl/conv3d_interleaved.cl; issue 21 point 2), forced on this device with
// and without the local-memory staging and with several work-groups {LW, LC}: odd shapes, every k and
// stride, border widths (a group's XT = LW*XB positions wider than the row, rows of 1 to 4, a partial
// last group), partial channel blocks, residual; at the tolerance of the file and bit-identical to
// the row mapping (each output's products are added in the same order: ci, kz, ky, kx; staged zeros
// outside the volume add exact zeros).
TEST_CASE("conv3d direct kernel, interleaved mapping: staging off and on, work-groups, bit-identical to rows") {
  auto& ctx = dvt::ctx();
  struct Plan {
    rt::Toggle stage;
    int lw, lc;
  };
  const rt::Toggle off = rt::Toggle::Off, on = rt::Toggle::On;
  for (const Plan p : {Plan{off, 0, 0}, Plan{on, 0, 0}, Plan{on, 4, 2}, Plan{off, 3, 1}}) {
    INFO("stage " << (p.stage == on ? "on" : "off") << " local " << p.lw << "x" << p.lc);
    dvt::ScopedOps direct([p](rt::OpSettings& o) {
      o.conv3d_path = rt::Conv3dPath::Direct;
      o.conv3d_map = rt::Conv3dMap::Interleaved;
      o.conv3d_head = rt::Toggle::Off;  // the Cout 1 case below on this mapping too
      o.conv3d_stage = p.stage;
      o.conv3d_lw = p.lw;
      o.conv3d_lc = p.lc;
    });
    unsigned seed = 3300;
    for (int s : {1, 2}) {
      run_case({5, 7, 5, 7, 13, 3, s, Act::LeakyReLU, s == 1}, seed += 10);
      run_case({5, 7, 5, 7, 13, 1, s, Act::SiLU, false}, seed += 10);
      for (int W : {1, 2, 4, 17, 40}) run_case({3, 5, 3, 3, W, 3, s, Act::None, false}, seed += 10);
    }
    run_case({32, 32, 4, 6, 10, 3, 1, Act::ReLU, true}, 3400);
    run_case({32, 64, 4, 6, 10, 3, 2, Act::ReLU, true}, 3401);
    run_case({16, 20, 3, 7, 13, 3, 1, Act::SiLU, true}, 3402);
    run_case({9, 1, 4, 6, 37, 3, 1, Act::None, false}, 3403);  // classifier-like, Cin not a multiple of CIC
    CHECK(ctx.last_launch().find(" interleaved") != std::string::npos);
  }

  const int cin = 6, cout = 9, D = 3, H = 5, W = 23;
  const auto in = dvt::randn(size_t(cin) * D * H * W, 3500);
  const auto w = dvt::randn(size_t(cout) * cin * 27, 3501, 0.2f);
  auto tin = ctx.from_host(in, {cin, D, H, W}, "in");
  for (int s : {1, 2}) {
    const std::vector<int> shape = {cout, ops::conv_out(D, 3, s), ops::conv_out(H, 3, s), ops::conv_out(W, 3, s)};
    auto run = [&](rt::Conv3dMap map, rt::Toggle stage) {
      dvt::ScopedOps m([map, stage](rt::OpSettings& o) {
        o.conv3d_path = rt::Conv3dPath::Direct;
        o.conv3d_map = map;
        o.conv3d_stage = stage;
      });
      const auto cw = ops::conv3d_weights(ctx, w, {}, cout, cin, 3, s, "map");  // planned under these settings
      auto tout = ctx.tensor(shape, "out");
      ops::conv3d(ctx, tin, tout, cw, Act::ReLU, nullptr);
      return ctx.to_host(tout);
    };
    const auto rows = run(rt::Conv3dMap::Rows, rt::Toggle::Auto);
    CHECK(run(rt::Conv3dMap::Interleaved, off) == rows);
    CHECK(run(rt::Conv3dMap::Interleaved, on) == rows);
  }
  rt::OpSettings bad = ctx.settings().ops;
  bad.conv3d_lw = 0;
  bad.conv3d_lc = 3;
  CHECK_THROWS_AS(ctx.set_op_settings(bad), dvanet::InputError);
  bad.conv3d_lc = 0;
  bad.conv3d_stage = rt::Toggle(3);
  CHECK_THROWS_AS(ctx.set_op_settings(bad), dvanet::InputError);
}

// An explicit work-group {LW, LC} (DVANET_CONV3D_LOCAL, or a tuning file's `layer` line) on the row
// and linear mappings: any size gives the same values (the global range is rounded up to it and the
// kernel guards), including one wider than the row and one with more channel blocks than the layer;
// and the per-layer table's local size reaches the launch.
TEST_CASE("conv3d direct kernel, row and linear mappings: explicit work-groups") {
  auto& ctx = dvt::ctx();
  for (rt::Conv3dMap map : {rt::Conv3dMap::Rows, rt::Conv3dMap::Linear})
    for (const auto& l : {std::pair<int, int>{4, 2}, std::pair<int, int>{32, 1}, std::pair<int, int>{3, 5}}) {
      INFO("map " << int(map) << " local " << l.first << "x" << l.second);
      dvt::ScopedOps o([&](rt::OpSettings& s) {
        s.conv3d_path = rt::Conv3dPath::Direct;
        s.conv3d_map = map;
        s.conv3d_lw = l.first;
        s.conv3d_lc = l.second;
      });
      run_case({5, 7, 5, 7, 13, 3, 1, Act::LeakyReLU, true}, 3800);
      run_case({6, 17, 3, 5, 13, 3, 2, Act::None, false}, 3801);
    }
  const rt::Tuning saved = ctx.tuning();
  rt::Tuning t = saved;
  t.layers = {{rt::layer_key("conv3d", 5, 7, 3, 1), {rt::LayerPath::Direct, 4, 8, 2, 2}}};
  ctx.set_tuning(t);
  dvt::ScopedOps o([](rt::OpSettings& s) { s.conv3d_map = rt::Conv3dMap::Interleaved; });
  run_case({5, 7, 5, 7, 13, 3, 1, Act::ReLU, false}, 3802);
  ctx.set_tuning(saved);
}

// The dedicated Cout == 1 kernel (cl/conv3d_head.cl; issue 21 point 3): input channels split over
// LC slices of the work-group and summed by a fixed-order tree in local memory. Odd channel counts
// (slices of unequal length, Cin below LC), k 1 and 3, stride 1 and 2, borders, residual; at the
// file's tolerance, and the same bits at every run (no atomics).
TEST_CASE("conv3d 32 -> 1 head kernel: channel slices 1, 2, 4, 8, odd shapes, deterministic") {
  auto& ctx = dvt::ctx();
  struct Plan {
    int lw, lc, xb;
  };
  for (const Plan p : {Plan{0, 0, 0}, Plan{8, 1, 4}, Plan{4, 2, 3}, Plan{8, 4, 8}, Plan{3, 8, 2}}) {
    INFO("local " << p.lw << "x" << p.lc << " xb " << p.xb);
    dvt::ScopedOps head([p](rt::OpSettings& o) {
      o.conv3d_path = rt::Conv3dPath::Direct;
      o.conv3d_head = rt::Toggle::On;
      o.conv3d_lw = p.lw;
      o.conv3d_lc = p.lc;
      if (p.xb) {
        o.conv3d_cob = 1;
        o.conv3d_xb = p.xb;
      }
    });
    unsigned seed = 3600;
    for (int s : {1, 2}) {
      run_case({32, 1, 4, 6, 37, 3, s, Act::None, false}, seed += 10);
      run_case({5, 1, 3, 5, 13, 3, s, Act::LeakyReLU, true}, seed += 10);
      run_case({7, 1, 3, 4, 9, 1, s, Act::Sigmoid, false}, seed += 10);
      for (int W : {1, 2, 17}) run_case({3, 1, 3, 3, W, 3, s, Act::None, false}, seed += 10);
    }
    CHECK(ctx.last_launch().find(" head") != std::string::npos);
  }
  dvt::ScopedOps head([](rt::OpSettings& o) {
    o.conv3d_path = rt::Conv3dPath::Direct;
    o.conv3d_head = rt::Toggle::On;
    o.conv3d_lw = 8;
    o.conv3d_lc = 4;
  });
  const int cin = 32, D = 4, H = 5, W = 41;
  const auto in = dvt::randn(size_t(cin) * D * H * W, 3700);
  const auto w = dvt::randn(size_t(cin) * 27, 3701, 0.2f);
  auto tin = ctx.from_host(in, {cin, D, H, W}, "in");
  auto cw = ops::conv3d_weights(ctx, w, {}, 1, cin, 3, 1, "head");
  auto run = [&] {
    auto tout = ctx.tensor({1, D, H, W}, "out");
    ops::conv3d(ctx, tin, tout, cw, Act::None, nullptr);
    return ctx.to_host(tout);
  };
  const auto first = run();
  CHECK(run() == first);
  rt::OpSettings bad = ctx.settings().ops;
  bad.conv3d_head = rt::Toggle(3);
  CHECK_THROWS_AS(ctx.set_op_settings(bad), dvanet::InputError);
}

TEST_CASE("conv3d CLBlast path (Conv3dPath::CLBlast): odd shapes, k 1 and 3, stride 1 and 2, residual, acts") {
  Conv3dPathGuard path(rt::Conv3dPath::CLBlast);
  const Act acts[] = {Act::None, Act::ReLU, Act::LeakyReLU, Act::SiLU, Act::Sigmoid};
  unsigned seed = 1010;
  for (Act a : acts) {
    for (int s : {1, 2}) {
      run_case({5, 7, 5, 7, 13, 3, s, a, false}, seed += 10);
      run_case({5, 7, 5, 7, 13, 1, s, a, false}, seed += 10);  // k1 s1: the input is the GEMM's B directly
    }
  }
  run_case({5, 7, 5, 7, 13, 3, 1, Act::ReLU, true}, 1101);
  run_case({5, 7, 6, 9, 11, 3, 2, Act::LeakyReLU, true}, 1102);
  run_case({7, 5, 3, 5, 9, 1, 1, Act::ReLU, true}, 1103);
  run_case({7, 5, 3, 5, 9, 1, 2, Act::SiLU, true}, 1104);
  run_case({4, 6, 3, 6, 11, 3, 1, Act::None, true}, 1105);
  for (int W : {1, 2, 3, 17}) run_case({3, 5, 3, 3, W, 3, 2, Act::None, false}, 1200 + W);
  run_case({32, 32, 4, 6, 10, 3, 1, Act::ReLU, false}, 1300);
  run_case({32, 64, 4, 6, 10, 3, 2, Act::ReLU, true}, 1301);
  run_case({16, 20, 3, 7, 13, 3, 1, Act::SiLU, true}, 1302);
  run_case({32, 1, 4, 6, 10, 3, 1, Act::None, false}, 1303);  // classifier: 32 -> 1
}

TEST_CASE("conv3d CLBlast path: PyTorch fixture, in-place residual, weights without its copy, a bad path") {
  {
    Conv3dPathGuard path(rt::Conv3dPath::CLBlast);
    run_fixture("conv3d_k3_s2_relu");
  }
  auto& ctx = dvt::ctx();
  const int cin = 4, cout = 4, D = 3, H = 4, W = 5;
  const auto in = dvt::randn(size_t(cin) * D * H * W, 1400);
  const auto w = dvt::randn(size_t(cout) * cin * 27, 1401, 0.2f);
  const auto res = dvt::randn(size_t(cout) * D * H * W, 1402);
  auto tin = ctx.from_host(in, {cin, D, H, W}, "in");
  {
    // residual == out: the GEMM would overwrite the residual, so this call of a CLBlast-route layer
    // keeps the direct kernel.
    Conv3dPathGuard path(rt::Conv3dPath::CLBlast);
    auto cw = ops::conv3d_weights(ctx, w, {}, cout, cin, 3, 1, "inplace");
    REQUIRE(cw.plan.route == ops::Conv3dRoute::CLBlast);
    auto tout = ctx.from_host(res, {cout, D, H, W}, "out");
    ops::conv3d(ctx, tin, tout, cw, Act::ReLU, &tout);
    CHECK(ctx.last_launch().find("bias_act") == std::string::npos);
    int Do, Ho, Wo;
    const auto ref = conv3d_ref(in, cin, D, H, W, w, {}, cout, 3, 1, Act::ReLU, &res, Do, Ho, Wo);
    DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 2e-5, 1e-4);
  }
  {
    // The plan is resolved at upload and travels with the weights: weights uploaded under the
    // direct path hold only the packed layout (no unused PyTorch copy) and run the direct kernel
    // under a later CLBlast setting, bit for bit as before it; weights whose plan asks for the GEMM
    // without holding its copy are refused, naming the layer, instead of reading past the buffer.
    auto packed = [&] {
      Conv3dPathGuard direct(rt::Conv3dPath::Direct);
      return ops::conv3d_weights(ctx, w, {}, cout, cin, 3, 1, "packed only");
    }();
    CHECK(packed.plan.route == ops::Conv3dRoute::Direct);
    CHECK_FALSE(packed.plan.gemm_copy);
    auto t_direct = ctx.tensor({cout, D, H, W}, "out");
    ops::conv3d(ctx, tin, t_direct, packed, Act::None);
    const auto direct_out = ctx.to_host(t_direct);
    Conv3dPathGuard path(rt::Conv3dPath::CLBlast);
    auto tout = ctx.tensor({cout, D, H, W}, "out");
    ops::conv3d(ctx, tin, tout, packed, Act::None);
    CHECK(ctx.last_launch().find("bias_act") == std::string::npos);
    CHECK(ctx.to_host(tout) == direct_out);
    const size_t packed_bytes = packed.weight.bytes();
    ops::ConvWeights forged = std::move(packed);
    forged.plan.route = ops::Conv3dRoute::CLBlast;
    forged.plan.gemm_copy = true;
    try {
      ops::conv3d(ctx, tin, tout, forged, Act::None);
      FAIL("no exception");
    } catch (const dvanet::InputError& e) {
      CHECK(std::string(e.what()).find("packed only") != std::string::npos);
    }
    const auto with_copy = ops::conv3d_weights(ctx, w, {}, cout, cin, 3, 1, "with copy");
    CHECK(with_copy.plan.route == ops::Conv3dRoute::CLBlast);
    CHECK(with_copy.weight.bytes() == packed_bytes + size_t(cout) * cin * 27 * sizeof(float));
  }
  {
    // Not a path (the environment's spelling, DVANET_CONV3D=gemm, is refused by rt::settings_for,
    // tests/test_runtime.cpp).
    rt::OpSettings bad = ctx.settings().ops;
    bad.conv3d_path = static_cast<rt::Conv3dPath>(9);
    CHECK_THROWS_AS(ctx.set_op_settings(bad), dvanet::InputError);
  }
}

// ---- Winograd F(2x2x2,3x3x3) (cl/conv3d_winograd.cl): the default for k3 s1 layers with >= 16 output
// channels; Conv3dPath::Winograd forces it for every k3 s1 layer (k1 and stride 2 stay direct).
// Same tolerance as the direct kernel: the transforms add a few roundings per term, far below 1e-4.
TEST_CASE("conv3d Winograd path (Conv3dPath::Winograd): odd shapes, every activation, residual, borders") {
  Conv3dPathGuard path(rt::Conv3dPath::Winograd);
  const Act acts[] = {Act::None, Act::ReLU, Act::LeakyReLU, Act::SiLU, Act::Sigmoid};
  unsigned seed = 2000;
  for (Act a : acts) run_case({5, 7, 5, 7, 13, 3, 1, a, false}, seed += 10);  // 7 channels: 4-wide blocks
  run_case({5, 7, 5, 7, 13, 3, 1, Act::ReLU, true}, 2101);
  run_case({4, 6, 3, 6, 11, 3, 1, Act::None, true}, 2102);
  // Tiles cut by every border: odd and even D, H, W down to 1, rows of fewer tiles than a work-group.
  for (int W : {1, 2, 3, 4, 5, 9, 17, 40}) run_case({3, 5, 3, 3, W, 3, 1, Act::None, false}, 2200 + W);
  run_case({3, 5, 1, 1, 9, 3, 1, Act::None, false}, 2301);
  run_case({3, 5, 2, 1, 1, 3, 1, Act::ReLU, true}, 2302);
  run_case({3, 5, 1, 4, 2, 3, 1, Act::None, false}, 2303);
  // Network channel counts: full resolution 32, hourglass 64 and 128, partial 16-blocks, 32 -> 1.
  run_case({32, 32, 5, 6, 11, 3, 1, Act::ReLU, false}, 2400);
  run_case({64, 64, 2, 3, 5, 3, 1, Act::LeakyReLU, true}, 2401);
  run_case({128, 128, 3, 2, 9, 3, 1, Act::ReLU, false}, 2402);
  run_case({16, 20, 3, 7, 13, 3, 1, Act::SiLU, true}, 2403);
  run_case({32, 1, 4, 6, 10, 3, 1, Act::None, false}, 2404);
  // Layers without a Winograd form run the direct kernel under this setting.
  run_case({5, 7, 5, 7, 13, 3, 2, Act::ReLU, false}, 2500);
  run_case({5, 7, 5, 7, 13, 1, 1, Act::ReLU, true}, 2501);
}

TEST_CASE("conv3d Winograd path: in-place residual, PyTorch fixtures, determinism") {
  auto& ctx = dvt::ctx();
  {
    Conv3dPathGuard path(rt::Conv3dPath::Winograd);
    for (const char* name : {"conv3d_k3_s1_relu", "conv3d_k3_s1_leaky", "conv3d_k3_s1_nobn_cout1"}) run_fixture(name);
  }
  const int cin = 16, cout = 16, D = 3, H = 5, W = 7;
  const auto in = dvt::randn(size_t(cin) * D * H * W, 2600);
  const auto w = dvt::randn(size_t(cout) * cin * 27, 2601, 0.2f);
  const auto res = dvt::randn(size_t(cout) * D * H * W, 2602);
  auto cw = ops::conv3d_weights(ctx, w, {}, cout, cin, 3, 1, "inplace");
  auto tin = ctx.from_host(in, {cin, D, H, W}, "in");
  int Do, Ho, Wo;
  const auto ref = conv3d_ref(in, cin, D, H, W, w, {}, cout, 3, 1, Act::ReLU, &res, Do, Ho, Wo);
  auto tout = ctx.from_host(res, {cout, D, H, W}, "out");
  ops::conv3d(ctx, tin, tout, cw, Act::ReLU, &tout);  // default path: Winograd (16 channels)
  const auto first = ctx.to_host(tout);
  DVT_CHECK_CLOSE(first, ref, 2e-5, 1e-4);
  ctx.upload(tout.buf, res.data(), res.size() * sizeof(float), "out");
  ops::conv3d(ctx, tin, tout, cw, Act::ReLU, &tout);
  CHECK(ctx.to_host(tout) == first);
  // The default really is the Winograd kernel: its roundings differ from the direct kernel's.
  CHECK(cw.plan.route == ops::Conv3dRoute::Winograd);
  Conv3dPathGuard path(rt::Conv3dPath::Direct);
  const auto cw_direct = ops::conv3d_weights(ctx, w, {}, cout, cin, 3, 1, "inplace");  // planned direct
  CHECK(cw_direct.plan.route == ops::Conv3dRoute::Direct);
  CHECK_FALSE(cw_direct.wino);  // no Winograd weights on the direct route
  ctx.upload(tout.buf, res.data(), res.size() * sizeof(float), "out");
  ops::conv3d(ctx, tin, tout, cw_direct, Act::ReLU, &tout);
  const auto direct = ctx.to_host(tout);
  DVT_CHECK_CLOSE(direct, ref, 2e-5, 1e-4);
  CHECK(direct != first);
}

// ---- Winograd F(2) for small local memories (conv3d_wino_chunked): what a GPU with 32 or 48 KB of
// local memory runs for the layers whose whole block does not fit. OpSettings::local_mem_limit makes
// this device plan as such a GPU would. The chunks accumulate the input channels in the same order
// as the whole-block kernel, so both give bit-identical results (checked); against the reference the
// F(2) tolerance (2e-5 + 1e-4 |ref|). Every case's whole block needs more than 47 KB, so the chunked
// kernel must run under both limits (checked by the launch's name).
TEST_CASE("conv3d Winograd F(2) chunked (local memory 32 KB / 48 KB): partial chunks, borders, network shapes") {
  auto& ctx = dvt::ctx();
  Conv3dPathGuard path(rt::Conv3dPath::Winograd);
  struct C3 {
    int cin, cout, D, H, W;
    Act act;
    bool residual;
  };
  const C3 cases[] = {
      {13, 40, 3, 5, 13, Act::ReLU, false},     // a partial input chunk, a partial output chunk
      {20, 37, 2, 3, 9, Act::SiLU, true},       // residual, 37 = partial channel block
      {33, 17, 3, 4, 5, Act::LeakyReLU, false}, // 33 input channels: a 1-channel last chunk
      {48, 1, 4, 6, 10, Act::None, false},      // a classifier head (32 -> 1 shape, wider input)
      {32, 32, 5, 6, 11, Act::ReLU, false},     // full-resolution aggregation layer
      {64, 64, 2, 3, 5, Act::LeakyReLU, true},  // hourglass level 1
      {128, 128, 3, 2, 9, Act::ReLU, false},    // hourglass level 2
      {32, 32, 1, 1, 1, Act::None, true},       // one voxel
      {32, 32, 3, 3, 17, Act::Sigmoid, false},  // a row of 9 tiles: a partial work-group of tiles
  };
  unsigned seed = 2700;
  for (const auto& c : cases) {
    seed += 10;
    const auto in = dvt::randn(size_t(c.cin) * c.D * c.H * c.W, seed);
    const auto w = dvt::randn(size_t(c.cout) * c.cin * 27, seed + 1, 0.2f);
    const auto b = dvt::randn(size_t(c.cout), seed + 2, 0.5f);
    const std::vector<int> shape = {c.cout, c.D, c.H, c.W};
    std::vector<float> res;
    if (c.residual) res = dvt::randn(size_t(c.cout) * c.D * c.H * c.W, seed + 3);
    int Do, Ho, Wo;
    const auto ref = conv3d_ref(in, c.cin, c.D, c.H, c.W, w, b, c.cout, 3, 1, c.act, c.residual ? &res : nullptr, Do, Ho, Wo);
    auto cw = ops::conv3d_weights(ctx, w, b, c.cout, c.cin, 3, 1, "test.smalllocal");
    REQUIRE(cw.plan.wino.m == 2);
    auto tin = ctx.from_host(in, {c.cin, c.D, c.H, c.W}, "in");
    rt::Tensor tres;
    if (c.residual) tres = ctx.from_host(res, shape, "res");
    // Each run uploads the weights again, so that they are planned under the limit set then.
    auto run = [&] {
      const auto cwr = ops::conv3d_weights(ctx, w, b, c.cout, c.cin, 3, 1, "test.smalllocal");
      auto tout = ctx.tensor(shape, "out");
      ops::conv3d(ctx, tin, tout, cwr, c.act, c.residual ? &tres : nullptr);
      return ctx.to_host(tout);
    };
    INFO("cin " << c.cin << " cout " << c.cout << " in " << c.D << "x" << c.H << "x" << c.W);
    // Compared with the whole-block kernel in its gpu layout (the chunked kernel's): the cpu layout
    // applies SiLU / sigmoid per element, not per row vector, which may differ in the last bit.
    dvt::ScopedOps gpu_layout([](rt::OpSettings& o) { o.winograd_layout = rt::WinogradLayout::Gpu; });
    const auto whole = run();
    REQUIRE(ctx.last_launch().find("winograd F(2)") != std::string::npos);
    // Where the whole block (64 x 4 x (cin + cout padded) floats) fits the device's local memory less
    // 1 KB (PoCL: always; Intel's 256 KB: not at 128 -> 128, where even the uncapped run is chunked),
    // the whole-block kernel runs, and the chunks must equal it (below).
    const int cob = cw.plan.wino.cob, coutp = (c.cout + cob - 1) / cob * cob;
    const uint64_t lm = ctx.limits().local_mem;
    const bool whole_fits = uint64_t(64) * 4 * uint64_t(c.cin + coutp) * 4 + 1024 <= lm;
    const bool whole_ran = ctx.last_launch().find("chunked") == std::string::npos;
    CHECK(whole_ran == whole_fits);
    for (uint64_t lm : {uint64_t(32768), uint64_t(49152)}) {
      INFO("local memory limit " << lm);
      dvt::ScopedOps cap([lm](rt::OpSettings& o) { o.local_mem_limit = lm; });
      const auto got = run();
      CHECK(ctx.last_launch().find("winograd F(2) chunked") != std::string::npos);
      DVT_CHECK_CLOSE(got, ref, 2e-5, 1e-4);
      // The chunked kernel's transforms work on one tile per work-item (scalars) where the whole
      // block's work on 4-tile vectors: the same operations in the same order, so equal bit for bit,
      // but for SiLU and sigmoid, whose exp differs per element and per vector in the last bits
      // (measured on PoCL, AMD EPYC 2026-12-24: max |diff| 3.0e-8 SiLU, 1.2e-7 sigmoid, 3 and 13 of
      // the outputs; bar 2.5e-7).
      if (whole_ran && (c.act == Act::SiLU || c.act == Act::Sigmoid)) DVT_CHECK_CLOSE(got, whole, 2.5e-7, 0.0);
      else if (whole_ran) CHECK(got == whole);
      DVT_CHECK_CLOSE(whole, ref, 2e-5, 1e-4);
    }
  }
  // Below what even one chunk needs (4 + 16 channels: 20 KB), the layer runs the direct kernel.
  dvt::ScopedOps tiny([](rt::OpSettings& o) { o.local_mem_limit = 8192; });
  run_case({32, 32, 3, 4, 7, 3, 1, Act::ReLU, false}, 2790);
  CHECK(ctx.last_launch().find("winograd") == std::string::npos);
}

// F(4x4x4, 3x3x3), opt-in (winograd_m = 4): the same cases; tolerance 2e-5 + 1.5e-4 * rms(ref)
// absolute + 1e-4 relative (measured worst: 8e-5 * rms on these cases).
namespace {
struct WinoMGuard : dvt::ScopedOps {
  WinoMGuard() : ScopedOps([](rt::OpSettings& o) { o.winograd_m = 4; }) {}
};
}  // namespace

TEST_CASE("conv3d Winograd F(4) (winograd_m = 4): odd shapes, activations, residual, borders") {
  WinoMGuard m4;
  Conv3dPathGuard path(rt::Conv3dPath::Winograd);
  const double k = 1.5e-4;
  unsigned seed = 3000;
  for (Act a : {Act::None, Act::ReLU, Act::SiLU}) run_case({5, 7, 5, 7, 13, 3, 1, a, false}, seed += 10, k);
  run_case({5, 7, 5, 7, 13, 3, 1, Act::LeakyReLU, true}, 3101, k);
  for (int W : {1, 3, 4, 5, 9, 16, 17, 40}) run_case({3, 5, 3, 3, W, 3, 1, Act::None, false}, 3200 + W, k);
  run_case({3, 5, 1, 1, 9, 3, 1, Act::None, false}, 3301, k);
  run_case({3, 5, 5, 6, 2, 3, 1, Act::ReLU, true}, 3302, k);
  run_case({32, 32, 9, 6, 19, 3, 1, Act::ReLU, false}, 3400, k);
  run_case({64, 64, 4, 5, 9, 3, 1, Act::LeakyReLU, true}, 3401, k);
  run_case({128, 128, 3, 2, 9, 3, 1, Act::ReLU, false}, 3402, k);  // too big for F(4) on PoCL: F(2)
  run_case({16, 20, 3, 7, 13, 3, 1, Act::SiLU, true}, 3403, k);
  auto& ctx = dvt::ctx();
  auto cw = ops::conv3d_weights(ctx, dvt::randn(size_t(32) * 32 * 27, 3500), {}, 32, 32, 3, 1, "m4");
  if (ctx.limits().local_mem >= 230000) CHECK(cw.plan.wino.m == 4);
  rt::OpSettings bad = ctx.settings().ops;
  bad.winograd_m = 3;
  CHECK_THROWS_AS(ctx.set_op_settings(bad), dvanet::InputError);
  CHECK(ctx.settings().ops.winograd_m == 4);  // unchanged
}

TEST_CASE("conv3d direct path at the Winograd layers' shapes (Conv3dPath::Direct)") {
  Conv3dPathGuard path(rt::Conv3dPath::Direct);
  run_case({32, 32, 5, 6, 11, 3, 1, Act::ReLU, false}, 2700);
  run_case({64, 64, 2, 3, 5, 3, 1, Act::LeakyReLU, true}, 2701);
  run_case({16, 20, 3, 7, 13, 3, 1, Act::SiLU, true}, 2702);
}

// The whole-block Winograd kernel's two work-item layouts (OpSettings::winograd_layout; cpu: channel
// lanes in the transforms, four input channels per work-item; gpu: one channel per work-item): the
// same operations per value in the same order, so bit-identical outputs (checked; for SiLU and sigmoid
// only within the tolerance: the cpu layout evaluates exp per element, the gpu layout per row vector),
// both against the reference within the F(2) / F(4) tolerances; shapes with input channels not a
// multiple of 4 (the single-channel tail of the cpu layout), partial channel blocks, every border,
// residual in place.
static double dvt_mean_sq(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x * x;
  return s / double(std::max<size_t>(1, v.size()));
}

TEST_CASE("conv3d Winograd cpu and gpu layouts: bit-identical, F(2) and F(4), odd channel counts, borders") {
  auto& ctx = dvt::ctx();
  Conv3dPathGuard path(rt::Conv3dPath::Winograd);
  struct S {
    int cin, cout, D, H, W;
  };
  unsigned seed = 5000;
  const Act acts[] = {Act::LeakyReLU, Act::SiLU, Act::None, Act::Sigmoid, Act::ReLU, Act::LeakyReLU};
  for (int m : {2, 4})
    for (int i = 0; i < 6; ++i) {
      const S sh = std::vector<S>{S{5, 7, 5, 7, 13}, S{7, 20, 3, 6, 11}, S{32, 32, 5, 6, 19}, S{9, 1, 4, 5, 9},
                                  S{4, 16, 1, 1, 3}, S{33, 17, 3, 4, 40}}[size_t(i)];
      const Act act = acts[i];
      INFO("m " << m << " cin " << sh.cin << " cout " << sh.cout << " in " << sh.D << "x" << sh.H << "x" << sh.W);
      dvt::ScopedOps mg([m](rt::OpSettings& o) { o.winograd_m = m; });
      const auto in = dvt::randn(size_t(sh.cin) * sh.D * sh.H * sh.W, ++seed);
      const auto w = dvt::randn(size_t(sh.cout) * sh.cin * 27, ++seed, 0.2f);
      const auto b = dvt::randn(size_t(sh.cout), ++seed);
      const auto res = dvt::randn(size_t(sh.cout) * sh.D * sh.H * sh.W, ++seed);
      auto cw = ops::conv3d_weights(ctx, w, b, sh.cout, sh.cin, 3, 1, "layout");
      auto tin = ctx.from_host(in, {sh.cin, sh.D, sh.H, sh.W}, "in");
      int Do, Ho, Wo;
      const auto ref = conv3d_ref(in, sh.cin, sh.D, sh.H, sh.W, w, b, sh.cout, 3, 1, act, &res, Do, Ho, Wo);
      auto run = [&](rt::WinogradLayout layout) {
        dvt::ScopedOps lg([layout](rt::OpSettings& o) { o.winograd_layout = layout; });
        const auto cwl = ops::conv3d_weights(ctx, w, b, sh.cout, sh.cin, 3, 1, "layout");  // planned with `layout`
        auto tout = ctx.from_host(res, {sh.cout, sh.D, sh.H, sh.W}, "out");
        ops::conv3d(ctx, tin, tout, cwl, act, &tout);
        return ctx.to_host(tout);
      };
      const auto cpu = run(rt::WinogradLayout::Cpu);
      const bool whole = ctx.last_launch().find(" cpu layout") != std::string::npos;
      const auto gpu = run(rt::WinogradLayout::Gpu);
      CHECK(ctx.last_launch().find(" cpu layout") == std::string::npos);
      // The chunked kernel (small local memories) has one layout only.
      if (whole && act != Act::SiLU && act != Act::Sigmoid) CHECK(cpu == gpu);
      if (whole) CHECK(ctx.last_launch().find("winograd F(") != std::string::npos);
      DVT_CHECK_CLOSE(gpu, ref, cw.plan.wino.m == 4 ? 2e-5 + 1.5e-4 * std::sqrt(dvt_mean_sq(ref)) : 2e-5, 1e-4);
      DVT_CHECK_CLOSE(cpu, ref, cw.plan.wino.m == 4 ? 2e-5 + 1.5e-4 * std::sqrt(dvt_mean_sq(ref)) : 2e-5, 1e-4);
    }
  rt::OpSettings bad = ctx.settings().ops;
  bad.winograd_layout = rt::WinogradLayout(3);
  CHECK_THROWS_AS(ctx.set_op_settings(bad), dvanet::InputError);
}
