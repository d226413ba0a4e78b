// Every OpenCL kernel of the library on tiny shapes, against the double-precision CPU references of
// reference_ops.hpp (written from the op contracts in src/ops/ops.hpp, not from the kernels; the op
// tests use the same ones).
//
// Two roles:
//   - a unit test on the default device (PoCL), like every tests/test_*.cpp;
//   - the `oclgrind_kernels_uninit` and `oclgrind_gpu_*` CTest tests (label `oclgrind`, tests/CMakeLists.txt) run this same
//     executable under `oclgrind --check-api --data-races --uninitialized`, a strict interpreter of
//     the OpenCL standard: out-of-bounds accesses, uninitialized reads, data races, divergent
//     barriers and API misuse fail that test, and the values must still meet the tolerances below,
//     i.e. the kernels rely on the standard and not on PoCL's behaviour. Oclgrind reports a device
//     that is not a CPU, so it runs the GPU variants of the launch geometry and register tiles, which
//     the PoCL run does not cover; the PoCL run covers the CPU variants. Each op's PoCL-side test also
//     forces the other conv2d vector variant (OpSettings::conv2d_vw/xv) here, so both runs see both.
//
// Shapes are chosen to hit edge cases the larger op tests may not: output-channel counts that do not
// fill a register tile, widths that are not a multiple of the pixel tile, planes smaller than the
// work-group, a single window, a 1-plane upsampling. Tolerances are the op tests' parity tolerances.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

namespace ops = dvanet::ops;
using dvanet::ops::Act;
using dvanet::rt::Tensor;
using Vd = std::vector<double>;
using Vf = std::vector<float>;

namespace {

// This file's own context (not dvt::ctx()), released when the test run ends (dvt::at_run_end).
std::unique_ptr<dvanet::rt::Context>& context_holder() {
  static std::unique_ptr<dvanet::rt::Context> c;
  return c;
}
dvanet::rt::Context& C() {
  auto& c = context_holder();
  if (!c) {
    c = dvt::make_context();
    dvt::at_run_end([] { context_holder().reset(); });
  }
  return *c;
}

using dvt::act_name;
using dvt::act_ref;

// ---------------------------------------------------------------- conv2d cases

struct Conv2dCase {
  int cin, cout, H, W, k, s, groups;
  Act act;
  bool residual, scale;
};

void run_conv2d(const Conv2dCase& c, unsigned seed) {
  auto& ctx = C();
  const int Ho = ops::conv_out(c.H, c.k, c.s), Wo = ops::conv_out(c.W, c.k, c.s);
  const Vf x = dvt::randn(size_t(c.cin) * c.H * c.W, seed);
  const Vf w = dvt::randn(size_t(c.cout) * (c.cin / c.groups) * c.k * c.k, seed + 1, 0.3f);
  const Vf b = dvt::randn(size_t(c.cout), seed + 2, 0.5f);
  const Vf r = dvt::randn(size_t(c.cout) * Ho * Wo, seed + 3);
  Vf sc = dvt::randn(size_t(c.cin), seed + 4, 0.5f);
  for (auto& v : sc) v = 1.0f / (1.0f + std::exp(-v));  // SE factors in (0, 1)
  const std::string name = "k" + std::to_string(c.k) + "s" + std::to_string(c.s) + "g" + std::to_string(c.groups);
  const auto cw = ops::conv2d_weights(ctx, w, b, c.cout, c.cin, c.k, c.s, c.groups, name);
  Tensor tin = ctx.from_host(x, {c.cin, c.H, c.W}, "in");
  Tensor tres = ctx.from_host(r, {c.cout, Ho, Wo}, "res");
  Tensor tsc = ctx.from_host(sc, {c.cin}, "scale");
  Tensor tout = ctx.tensor({c.cout, Ho, Wo}, "out");
  ops::conv2d(ctx, tin, tout, cw, c.act, c.residual ? &tres : nullptr, c.scale ? &tsc : nullptr);
  const Vd ref = dvt::conv2d_ref(x, c.cin, c.H, c.W, w, b, c.cout, c.k, c.s, c.groups, c.act,
                                 c.residual ? &r : nullptr, c.scale ? &sc : nullptr);
  INFO("conv2d " << name << " " << c.cin << "->" << c.cout << " " << c.H << "x" << c.W << " act " << std::string(act_name(c.act))
                 << std::string(c.residual ? " +res" : "") << std::string(c.scale ? " *scale" : ""));
  DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 2e-5, 1e-4);
}

const Conv2dCase kConv2dCases[] = {
    // dense: cout not a multiple of the 8-channel tile, widths not a multiple of the pixel tile
    {3, 5, 5, 11, 3, 1, 1, Act::SiLU, true, true},
    {4, 9, 7, 9, 5, 2, 1, Act::LeakyReLU, false, false},
    {2, 3, 6, 8, 7, 1, 1, Act::ReLU, false, true},
    {3, 8, 9, 10, 9, 1, 1, Act::SiLU, false, false},  // the first layer's geometry
    {3, 4, 7, 6, 9, 2, 1, Act::None, true, false},
    {3, 5, 4, 21, 3, 1, 1, Act::SiLU, true, true},  // wide enough for interior 8- and 12-pixel tiles
    // depthwise k3..k9, stride 1 and 2
    {6, 6, 5, 9, 3, 1, 6, Act::SiLU, false, false},
    {5, 5, 8, 7, 5, 2, 5, Act::SiLU, false, true},
    {3, 3, 9, 6, 7, 1, 3, Act::ReLU, true, false},
    {4, 4, 6, 11, 9, 2, 4, Act::None, false, false},
    // pointwise (the MBConv expand / project 1x1s, with the SE scale and the residual)
    {7, 13, 3, 5, 1, 1, 1, Act::None, true, true},
    {5, 6, 1, 1, 1, 1, 1, Act::SiLU, false, false},
    // 1x1 stride 2 (dense path)
    {4, 3, 5, 7, 1, 2, 1, Act::SiLU, false, false},
};

}  // namespace

// ================================================================ runtime

TEST_CASE("small: runtime_test kernel over a rounded-up range; fill_zero") {
  auto& ctx = C();
  cl_kernel k = ctx.kernel("runtime_test", "add_scaled", "-DSCALE=3.0f");
  const int n = 37;
  auto a = ctx.from_host(Vf(n, 1.0f), {n}, "a");
  auto b = ctx.from_host(Vf(n, 2.0f), {n}, "b");
  auto out = ctx.tensor({n}, "out");
  dvanet::rt::set_args(k, "add_scaled", a, b, out, n);
  ctx.launch(k, {size_t(n)}, {16}, "add_scaled 37");
  const Vf v = ctx.to_host(out);
  for (int i = 0; i < n; ++i) CHECK(v[i] == doctest::Approx(7.0f));
  ctx.fill_zero(out.buf, "zero");
  CHECK(ctx.to_host(out) == Vf(n, 0.0f));
}

// ================================================================ elementwise

TEST_CASE("small: activation, every Act, out of place and in place") {
  auto& ctx = C();
  Vf x = dvt::randn(67, 11, 4.0f);
  for (float v : {0.0f, -0.0f, 88.0f, -88.0f, 1e4f, -1e4f}) x.push_back(v);
  const int n = int(x.size());
  for (Act a : {Act::None, Act::ReLU, Act::LeakyReLU, Act::SiLU, Act::Sigmoid}) {
    Vd r(x.size());
    for (size_t i = 0; i < x.size(); ++i) r[i] = act_ref(x[i], a);
    auto tin = ctx.from_host(x, {n}, "in");
    auto tout = ctx.tensor({n}, "out");
    ops::activation(ctx, tin, tout, a, "act");
    INFO("act " << std::string(act_name(a)));
    DVT_CHECK_CLOSE(ctx.to_host(tout), r, 1e-6, 2e-6);
    ops::activation(ctx, tin, tin, a, "act in place");
    DVT_CHECK_CLOSE(ctx.to_host(tin), r, 1e-6, 2e-6);
  }
}

// ================================================================ 2D

TEST_CASE("small: conv2d dense, depthwise, pointwise, strided; both vector variants") {
  // The device's own variant, then the other family: scalar lanes (VW=1, the GPU tiles) on a CPU,
  // 8-wide vectors on anything else.
  // Then the other variant of the dense kernel with the device's tiles (CPUs: pixel vectors, VW 8;
  // elsewhere the channel-vector CPU kernel, -DCHV=1, so that oclgrind checks it too).
  const bool cpu = C().limits().is_cpu;
  const std::pair<int, int> other = cpu ? std::make_pair(1, 4) : std::make_pair(8, 1);
  using dvanet::rt::DenseMap;
  const DenseMap other_dense = cpu ? DenseMap::Pixels : DenseMap::Channels;
  for (const auto& [vec, dense] : {std::make_pair(std::make_pair(0, 0), DenseMap::Auto), std::make_pair(other, DenseMap::Auto),
                                   std::make_pair(std::make_pair(0, 0), other_dense)}) {
    dvt::ScopedOps e(C(), [&, vec = vec, dense = dense](dvanet::rt::OpSettings& o) {
      o.conv2d_vw = vec.first;
      o.conv2d_xv = vec.second;
      o.conv2d_dense_map = dense;
    });
    INFO("conv2d tile " << (vec.first ? std::to_string(vec.first) + "," + std::to_string(vec.second)
                                      : std::string("(device default)"))
                        << " dense map " << int(dense));
    unsigned seed = 100;
    for (const auto& c : kConv2dCases) run_conv2d(c, seed += 10);
  }
}

TEST_CASE("small: squeeze-excite, planes smaller and larger than the work-group") {
  auto& ctx = C();
  struct Case {
    int c, sq, H, W;
  };
  for (const Case cs : {Case{12, 3, 5, 7}, Case{20, 5, 10, 13}, Case{8, 2, 1, 1}}) {
    const Vf x = dvt::randn(size_t(cs.c) * cs.H * cs.W, 31 + cs.c);
    const Vf w1 = dvt::randn(size_t(cs.sq) * cs.c, 32, 0.4f), b1 = dvt::randn(size_t(cs.sq), 33, 0.2f);
    const Vf w2 = dvt::randn(size_t(cs.c) * cs.sq, 34, 0.4f), b2 = dvt::randn(size_t(cs.c), 35, 0.2f);
    const auto sw = ops::se_weights(ctx, w1, b1, w2, b2, cs.c, cs.sq, "se");
    Tensor tin = ctx.from_host(x, {cs.c, cs.H, cs.W}, "in");
    Tensor ts = ctx.tensor({cs.c}, "scale");
    ops::squeeze_excite(ctx, tin, ts, sw);
    const Vd ref = dvt::squeeze_excite_ref(x, cs.c, cs.H * cs.W, w1, b1, w2, b2, cs.sq);
    INFO("SE c " << cs.c << " sq " << cs.sq << " " << cs.H << "x" << cs.W);
    DVT_CHECK_CLOSE(ctx.to_host(ts), ref, 2e-6, 1e-5);
  }
}

TEST_CASE("small: bilinear upsampling (align_corners) and depth regression") {
  auto& ctx = C();
  struct Case {
    int c, h, w, H, W;
  };
  for (const Case cs : {Case{3, 2, 3, 5, 7}, Case{2, 1, 1, 4, 4}, Case{1, 3, 4, 12, 16}}) {
    const Vf x = dvt::randn(size_t(cs.c) * cs.h * cs.w, 41 + cs.H);
    Tensor tin = ctx.from_host(x, {cs.c, cs.h, cs.w}, "in");
    Tensor tout = ctx.tensor({cs.c, cs.H, cs.W}, "out");
    ops::upsample_bilinear(ctx, tin, tout, "up");
    const Vd ref = dvt::upsample_bilinear_ref(x, cs.c, cs.h, cs.w, cs.H, cs.W);
    INFO("upsample " << cs.c << "x" << cs.h << "x" << cs.w << " -> " << cs.H << "x" << cs.W);
    DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 2e-5, 1e-5);
  }
  // depth: Z = sum_c softmax_c(up(F)) * c / (C - 1)
  const int Cc = 5, h = 3, w = 4, H = 12, W = 16;
  const Vf f = dvt::randn(size_t(Cc) * h * w, 47, 2.0f);
  Tensor tf = ctx.from_host(f, {Cc, h, w}, "fatt");
  Tensor tz = ctx.tensor({H, W}, "depth");
  ops::depth_regression(ctx, tf, tz);
  const Vd ref = dvt::depth_regression_ref(f, Cc, h, w, H, W);
  DVT_CHECK_CLOSE(ctx.to_host(tz), ref, 2e-5, 1e-5);
}

TEST_CASE("small: group-wise difference volume, with and without the attention multiply") {
  auto& ctx = C();
  const int Cc = 8, G = 4, D = 5, h = 3, w = 6;
  const Vf fl = dvt::randn(size_t(Cc) * h * w, 51), fr = dvt::randn(size_t(Cc) * h * w, 52);
  const Vf att = dvt::randn(size_t(G) * h * w, 53);
  Tensor tl = ctx.from_host(fl, {Cc, h, w}, "fl"), tr = ctx.from_host(fr, {Cc, h, w}, "fr");
  Tensor ta = ctx.from_host(att, {G, h, w}, "att");
  for (bool with_att : {false, true}) {
    Tensor tout = ctx.tensor({G, D, h, w}, "vol");
    ops::diff_volume(ctx, tl, tr, with_att ? &ta : nullptr, tout);
    const Vd ref = dvt::diff_volume_ref(fl, fr, with_att ? &att : nullptr, Cc, G, D, h, w);
    INFO("with_att " << with_att);
    DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 1e-6, 1e-6);
  }
}

// ================================================================ 3D

namespace {
struct Conv3dCase {
  int cin, cout, D, H, W, k, s;
  Act act;
  bool residual;
};
void run_conv3d(const Conv3dCase& c, unsigned seed) {
  auto& ctx = C();
  const int Do = ops::conv_out(c.D, c.k, c.s), Ho = ops::conv_out(c.H, c.k, c.s), Wo = ops::conv_out(c.W, c.k, c.s);
  const Vf x = dvt::randn(size_t(c.cin) * c.D * c.H * c.W, seed);
  const Vf w = dvt::randn(size_t(c.cout) * c.cin * c.k * c.k * c.k, seed + 1, 0.2f);
  const Vf b = dvt::randn(size_t(c.cout), seed + 2, 0.3f);
  const Vf r = dvt::randn(size_t(c.cout) * Do * Ho * Wo, seed + 3);
  const auto cw = ops::conv3d_weights(ctx, w, b, c.cout, c.cin, c.k, c.s, "c3");
  Tensor tin = ctx.from_host(x, {c.cin, c.D, c.H, c.W}, "in");
  Tensor tres = ctx.from_host(r, {c.cout, Do, Ho, Wo}, "res");
  Tensor tout = ctx.tensor({c.cout, Do, Ho, Wo}, "out");
  ops::conv3d(ctx, tin, tout, cw, c.act, c.residual ? &tres : nullptr);
  INFO("conv3d " << c.cin << "->" << c.cout << " " << c.D << "x" << c.H << "x" << c.W << " k" << c.k << " s" << c.s);
  DVT_CHECK_CLOSE(ctx.to_host(tout),
                  dvt::conv3d_ref(x, c.cin, c.D, c.H, c.W, w, b, c.cout, c.k, c.s, c.act, c.residual ? &r : nullptr),
                  2e-5, 1e-4);
}
}  // namespace

// The mappings of the direct kernel (cl/conv3d_rows.cl LINEAR, cl/conv3d_interleaved.cl): the device's default (rows on
// CPUs, interleaved on GPUs), then linear, and rows where it is not the default.
TEST_CASE("small: conv3d k1 / k3, stride 1 / 2, residual, partial channel tiles; row and linear mapping") {
  using dvanet::rt::Conv3dMap;
  std::vector<Conv3dMap> maps = {Conv3dMap::Auto, Conv3dMap::Linear};
  if (!C().limits().is_cpu) maps.push_back(Conv3dMap::Rows);
  for (Conv3dMap map : maps) {
    dvt::ScopedOps e(C(), [map](dvanet::rt::OpSettings& o) { o.conv3d_map = map; });
    unsigned seed = 300;
    for (const Conv3dCase c : {Conv3dCase{3, 5, 3, 4, 5, 3, 1, Act::ReLU, true}, Conv3dCase{4, 17, 4, 5, 6, 3, 2, Act::LeakyReLU, false},
                               Conv3dCase{6, 1, 2, 3, 7, 1, 1, Act::LeakyReLU, false}, Conv3dCase{5, 1, 3, 3, 9, 3, 1, Act::None, false},
                               Conv3dCase{8, 16, 2, 2, 3, 1, 1, Act::None, true}, Conv3dCase{2, 4, 5, 3, 2, 3, 2, Act::ReLU, false}})
      run_conv3d(c, seed += 10);
  }
}

// The interleaved mapping (cl/conv3d_interleaved.cl), staging in local memory off and on: under
// oclgrind this checks the staged segment's bounds and its barriers (GPU-shaped runs: the limits'
// work-group sizes), a group wider than the row and a partial last group.
TEST_CASE("small: conv3d interleaved mapping, staging off / on: k1 / k3, stride 1 / 2, borders, residual") {
  for (dvanet::rt::Toggle stage : {dvanet::rt::Toggle::Off, dvanet::rt::Toggle::On}) {
    dvt::ScopedOps e(C(), [stage](dvanet::rt::OpSettings& o) {
      o.conv3d_path = dvanet::rt::Conv3dPath::Direct;
      o.conv3d_map = dvanet::rt::Conv3dMap::Interleaved;
      o.conv3d_head = dvanet::rt::Toggle::Off;
      o.conv3d_stage = stage;
    });
    unsigned seed = 340;
    for (const Conv3dCase c : {Conv3dCase{3, 5, 3, 4, 5, 3, 1, Act::ReLU, true}, Conv3dCase{4, 17, 4, 5, 6, 3, 2, Act::LeakyReLU, false},
                               Conv3dCase{5, 1, 3, 3, 41, 3, 1, Act::None, false}, Conv3dCase{8, 16, 2, 2, 3, 1, 1, Act::None, true},
                               Conv3dCase{2, 4, 5, 3, 37, 3, 2, Act::ReLU, false}})
      run_conv3d(c, seed += 10);
    CHECK(C().last_launch().find(" interleaved") != std::string::npos);
  }
}

// The Cout == 1 head kernel (cl/conv3d_head.cl) with 4 channel slices: its local-memory tree and
// barriers under oclgrind.
TEST_CASE("small: conv3d head kernel (Cout 1), 4 channel slices: k3 / k1, stride 1 / 2, borders, residual") {
  dvt::ScopedOps e(C(), [](dvanet::rt::OpSettings& o) {
    o.conv3d_path = dvanet::rt::Conv3dPath::Direct;
    o.conv3d_head = dvanet::rt::Toggle::On;
    o.conv3d_lw = 8;
    o.conv3d_lc = 4;
  });
  unsigned seed = 350;
  for (const Conv3dCase c : {Conv3dCase{7, 1, 3, 4, 19, 3, 1, Act::None, true}, Conv3dCase{5, 1, 3, 3, 9, 3, 2, Act::ReLU, false},
                             Conv3dCase{3, 1, 2, 3, 5, 1, 1, Act::Sigmoid, false}})
    run_conv3d(c, seed += 10);
  CHECK(C().last_launch().find(" head") != std::string::npos);
}

TEST_CASE("small: conv3d Winograd F(2x2x2,3x3x3): 16 channels (default path), forced 4-wide blocks, borders") {
  run_conv3d(Conv3dCase{3, 16, 3, 3, 11, 3, 1, Act::ReLU, true}, 360);  // W 11: a partial 8-wide row store
  dvt::ScopedOps e(C(), [](dvanet::rt::OpSettings& o) { o.conv3d_path = dvanet::rt::Conv3dPath::Winograd; });
  run_conv3d(Conv3dCase{2, 5, 2, 3, 3, 3, 1, Act::SiLU, false}, 370);
}

// The kernel a GPU with 24 KB of local memory runs for this layer (its whole block needs 38-46 KB):
// 13 input channels in chunks of 4 (a 1-channel last chunk), 20 output channels in chunks of 16.
TEST_CASE("small: conv3d Winograd F(2) chunked (local memory limited to 24 KB): partial chunks") {
  dvt::ScopedOps e(C(), [](dvanet::rt::OpSettings& o) {
    o.conv3d_path = dvanet::rt::Conv3dPath::Winograd;
    o.local_mem_limit = 24576;
  });
  run_conv3d(Conv3dCase{13, 20, 3, 4, 11, 3, 1, Act::LeakyReLU, true}, 390);
  CHECK(C().last_launch().find("winograd F(2) chunked") != std::string::npos);
}

TEST_CASE("small: conv3d Winograd F(4x4x4,3x3x3) (winograd_m = 4): a partial tile in every axis") {
  dvt::ScopedOps e(C(), [](dvanet::rt::OpSettings& o) {
    o.conv3d_path = dvanet::rt::Conv3dPath::Winograd;
    o.winograd_m = 4;
  });
  // 1 -> 4 channels: the F(4) block (216 x 4 x (1 + 4) floats, 17 KB) fits oclgrind's 32 KB. The
  // F(4) roundings stay far below this tolerance at 1 input channel.
  run_conv3d(Conv3dCase{1, 4, 5, 6, 19, 3, 1, Act::ReLU, true}, 380);
}

TEST_CASE("small: the CLBlast paths (im2col + SGEMM + bias/activation) of conv2d and conv3d") {
  {
    dvt::ScopedOps e(C(), [](dvanet::rt::OpSettings& o) { o.conv2d_path = dvanet::rt::Conv2dPath::CLBlast; });
    unsigned seed = 700;
    for (const Conv2dCase& c : {Conv2dCase{3, 5, 5, 11, 3, 1, 1, Act::SiLU, true, true},
                                Conv2dCase{4, 9, 7, 9, 5, 2, 1, Act::LeakyReLU, false, false},
                                Conv2dCase{7, 13, 3, 5, 1, 1, 1, Act::None, true, true}})
      run_conv2d(c, seed += 10);
  }
  {
    dvt::ScopedOps e(C(), [](dvanet::rt::OpSettings& o) { o.conv3d_path = dvanet::rt::Conv3dPath::CLBlast; });
    unsigned seed = 800;
    for (const Conv3dCase c : {Conv3dCase{3, 5, 3, 4, 5, 3, 1, Act::ReLU, true}, Conv3dCase{4, 17, 4, 5, 6, 3, 2, Act::LeakyReLU, false},
                               Conv3dCase{8, 16, 2, 2, 3, 1, 1, Act::None, true}})
      run_conv3d(c, seed += 10);
  }
}

TEST_CASE("small: deconv3d (ConvTranspose3d k3 s2 p1 op1), residual, partial channel tiles") {
  auto& ctx = C();
  struct Case {
    int cin, cout, D, H, W;
    Act act;
    bool residual;
  };
  // The device's tile, then the other device type's (CPUs 8 x 8, GPUs 8 x 4) and an odd XB/2 (16 x 6):
  // the parity-class kernel's copies for 1, 2 and 4 tap pairs, with and without the masked last tile.
  const bool cpu = ctx.limits().is_cpu;
  unsigned seed = 400;
  for (const std::pair<int, int> tile : {std::make_pair(0, 0), cpu ? std::make_pair(8, 4) : std::make_pair(8, 8),
                                         std::make_pair(16, 6)}) {
    dvt::ScopedOps e(ctx, [&](dvanet::rt::OpSettings& o) {
      o.conv3d_cob = tile.first;
      o.conv3d_xb = tile.second;
    });
    INFO("deconv3d tile " << tile.first << "x" << tile.second << " (0x0: the device's)");
    for (const Case c : {Case{4, 3, 2, 2, 3, Act::ReLU, true}, Case{8, 5, 1, 3, 2, Act::None, false},
                         Case{3, 17, 2, 1, 3, Act::ReLU, true}, Case{5, 9, 2, 3, 5, Act::None, true}}) {
      seed += 10;
      const Vf x = dvt::randn(size_t(c.cin) * c.D * c.H * c.W, seed);
      const Vf w = dvt::randn(size_t(c.cin) * c.cout * 27, seed + 1, 0.2f);
      const Vf b = dvt::randn(size_t(c.cout), seed + 2, 0.3f);
      const Vf r = dvt::randn(size_t(c.cout) * 8 * c.D * c.H * c.W, seed + 3);
      const auto cw = ops::deconv3d_weights(ctx, w, b, c.cin, c.cout, "dc3");
      Tensor tin = ctx.from_host(x, {c.cin, c.D, c.H, c.W}, "in");
      Tensor tres = ctx.from_host(r, {c.cout, 2 * c.D, 2 * c.H, 2 * c.W}, "res");
      Tensor tout = ctx.tensor({c.cout, 2 * c.D, 2 * c.H, 2 * c.W}, "out");
      ops::deconv3d(ctx, tin, tout, cw, c.act, c.residual ? &tres : nullptr);
      INFO("deconv3d " << c.cin << "->" << c.cout << " " << c.D << "x" << c.H << "x" << c.W);
      DVT_CHECK_CLOSE(ctx.to_host(tout),
                      dvt::deconv3d_ref(x, c.cin, c.D, c.H, c.W, w, b, c.cout, c.act, c.residual ? &r : nullptr), 2e-5,
                      1e-4);
    }
  }
}

// The attention block (qkv 1x1 conv3d, cl/attention.cl's windows, final 1x1) on the shapes of `cases`.
static void attention_cases(std::initializer_list<std::array<int, 4>> cases) {
  auto& ctx = C();
  for (const auto& cs : cases) {
    const int Cc = cs[0], D = cs[1], H = cs[2], W = cs[3];
    const Vf x = dvt::randn(size_t(Cc) * D * H * W, 61 + W);
    const Vf qw = dvt::randn(size_t(3) * Cc * Cc, 62, 0.12f), qb = dvt::randn(size_t(3) * Cc, 63, 0.3f);
    const Vf fw = dvt::randn(size_t(Cc) * Cc, 64, 0.09f), fb = dvt::randn(size_t(Cc), 65, 0.2f);
    const auto aw = ops::attention_weights(ctx, qw, qb, fw, fb, Cc, "att");
    Tensor tin = ctx.from_host(x, {Cc, D, H, W}, "in");
    Tensor tout = ctx.tensor({Cc, D, H, W}, "out");
    ops::attention_block(ctx, tin, tout, aw);
    INFO("attention C " << Cc << " " << D << "x" << H << "x" << W);
    DVT_CHECK_CLOSE(ctx.to_host(tout), dvt::attention_ref(x, Cc, D, H, W, qw, qb, fw, fb), 2e-5, 1e-4);
  }
}

// Two cases, so that the costly oclgrind runs (uninitialized values, races; tests/CMakeLists.txt) can
// leave out the second: its qkv projection (128 -> 384 channels over a padded window) made it most of
// their work, and head dim 8 runs the same kernel code as head dim 2 with longer loops (the -DHD
// option sets only trip counts); oclgrind_attention_hd8 runs it alone with the bounds checks.
// C 32 (head dim 2) on one window with both pads (mask on), on two windows with a right pad only
// (mask off) and on an unpadded window.
TEST_CASE("small: windowed attention at head dim 2: masked and unmasked windows") {
  attention_cases({{32, 4, 3, 2}, {32, 4, 4, 6}, {32, 4, 4, 4}});
}

// C 128 (head dim 8, the network's) on one window with both pads (mask on).
TEST_CASE("small: windowed attention at head dim 8: a masked window") { attention_cases({{128, 4, 3, 2}}); }

TEST_CASE("small: softmax over disparity times the volume") {
  auto& ctx = C();
  const int Cc = 3, D = 5, H = 3, W = 7;
  const Vf x = dvt::randn(size_t(Cc) * D * H * W, 71), a = dvt::randn(size_t(D) * H * W, 72, 3.0f);
  Tensor tin = ctx.from_host(x, {Cc, D, H, W}, "in"), ta = ctx.from_host(a, {1, D, H, W}, "att");
  Tensor tout = ctx.tensor({Cc, D, H, W}, "out");
  ops::softmax_d_multiply(ctx, tin, ta, tout, "sm");
  const Vd ref = dvt::softmax_d_multiply_ref(x, a, Cc, D, H, W);
  DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 1e-6, 1e-5);
}

TEST_CASE("small: trilinear upsampling and the fused disparity regression") {
  auto& ctx = C();
  // trilinear {2,3,2,3} -> {2,7,5,9}
  {
    const int Cc = 2, d = 3, h = 2, w = 3, D = 7, H = 5, W = 9;
    const Vf x = dvt::randn(size_t(Cc) * d * h * w, 81);
    Tensor tin = ctx.from_host(x, {Cc, d, h, w}, "in");
    Tensor tout = ctx.tensor({Cc, D, H, W}, "out");
    ops::upsample_trilinear(ctx, tin, tout, "tri");
    const Vd ref = dvt::upsample_trilinear_ref(x, Cc, d, h, w, D, H, W);
    DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 1e-5, 1e-5);
  }
  // regression: logits {1,4,3,5} -> {16,12,20}, softmax over d, sum d * P
  const int DL = 4, h = 3, w = 5, maxdisp = 16, H = 12, W = 20;
  const Vf lg = dvt::randn(size_t(DL) * h * w, 82, 3.0f);
  Tensor tl = ctx.from_host(lg, {1, DL, h, w}, "logits");
  Vd rdisp, rprob;
  dvt::disparity_regression_ref(lg, DL, h, w, maxdisp, H, W, rdisp, rprob);
  for (bool with_prob : {true, false}) {
    Tensor td = ctx.tensor({H, W}, "disp");
    Tensor tp = ctx.tensor({maxdisp, H, W}, "prob");
    Tensor tc = ctx.tensor({H, W}, "conf");
    // The confidence output rides along without the probabilities (the kernel's other branch).
    ops::disparity_regression(ctx, tl, maxdisp, td, with_prob ? &tp : nullptr, "reg", with_prob ? nullptr : &tc);
    INFO("with_prob " << with_prob);
    const auto d = ctx.to_host(td);
    DVT_CHECK_CLOSE(d, rdisp, 2e-4, 1e-5);
    if (with_prob) DVT_CHECK_CLOSE(ctx.to_host(tp), rprob, 1e-6, 1e-4);
    if (!with_prob) DVT_CHECK_CLOSE(ctx.to_host(tc), dvt::confidence_ref(rprob, d, maxdisp, H, W), 5e-7, 5e-6);  // as test_regression
  }
}

// The canary of the oclgrind runs (tests/CMakeLists.txt: oclgrind_canary, WILL_FAIL). Skipped in
// every normal run; the canary test runs it alone with --no-skip under oclgrind, which must report
// the out-of-bounds read below ("Invalid read"). If "oclgrind" were a pass-through to the normal
// driver, nothing would be reported, the case would pass and the WILL_FAIL test would fail: the
// oclgrind tests prove that they ran under oclgrind. The kernel is built from source here with the
// plain OpenCL API, so the canary does not depend on any program of the library.
TEST_CASE("oclgrind canary: a deliberate out-of-bounds read" * doctest::skip()) {
  auto& c = C();
  const char* src =
      "__kernel void canary(__global const float* a, __global float* out, int n) {\n"
      "  const int i = get_global_id(0);\n"
      "  if (i < n) out[i] = a[i + 1];  /* reads a[n]: one past the end */\n"
      "}\n";
  cl_int err = CL_SUCCESS;
  cl_program p = clCreateProgramWithSource(c.context(), 1, &src, nullptr, &err);
  REQUIRE(err == CL_SUCCESS);
  cl_device_id dev = c.device();
  REQUIRE(clBuildProgram(p, 1, &dev, "", nullptr, nullptr) == CL_SUCCESS);
  cl_kernel k = clCreateKernel(p, "canary", &err);
  REQUIRE(err == CL_SUCCESS);
  const int n = 16;
  Tensor a = c.from_host(Vf(n, 1.0f), {n}, "canary a");
  Tensor out = c.tensor({n}, "canary out");
  dvanet::rt::set_args(k, "canary", a, out, n);
  c.launch(k, {size_t(n)}, {}, "canary");
  c.finish("canary");
  clReleaseKernel(k);
  clReleaseProgram(p);
  MESSAGE("canary kernel ran on platform " << c.info().platform);
}
