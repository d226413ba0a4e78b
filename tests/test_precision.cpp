// Precision::FP16 (half storage of the volumes and the 3D weights, float arithmetic; docs/design.md,
// "Precision"): the host conversion, half tensors, and every op with a half variant against the CPU
// references of reference_ops.hpp on odd shapes. The references get the inputs and weights rounded
// to half (dvt::round_half: what the device stores), so what remains is the rounding of the output
// to half (at most 2^-11 = 4.9e-4 relative, measured: rtol 1e-3 below) plus float accumulation,
// plus, where an op stores intermediates in half (attention's qkv and heads), their rounding: that
// part is in atol, set from measurement (the measured value beside each bar). The PoCL crash of
// vload_half8 at unaligned row offsets (softmax_d, Winograd's residual) is covered by the odd widths.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <string>
#include <vector>

#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

using dvanet::ops::Act;
namespace ops = dvanet::ops;
namespace rt = dvanet::rt;

namespace {

constexpr double kRtol = 1e-3;  // the output's rounding to half: 2^-11 = 4.9e-4 relative, x2

std::unique_ptr<rt::Context> g_hctx;  // released at the end of the run (dvt::at_run_end)
rt::Context& hctx() {
  auto& c = g_hctx;
  if (!c) {
    auto s = dvt::settings();
    s.precision = dvanet::Precision::FP16;
    s.ops.conv3d_path = dvanet::Conv3dPath::Auto;
    c = dvt::make_context(s);
    dvt::at_run_end([] { g_hctx.reset(); });
  }
  return *c;
}

// |got - ref| <= atol + kRtol * |ref| elementwise; reports the atol the data needed (the measured
// error written beside each bar below is this value).
void check_half(const std::vector<float>& got, const std::vector<double>& ref, double atol, const std::string& what) {
  double need = 0;
  for (size_t i = 0; i < ref.size() && i < got.size(); ++i)
    need = std::max(need, std::fabs(double(got[i]) - ref[i]) - kRtol * std::fabs(ref[i]));
  MESSAGE(what << ": atol needed " << need << " (bar " << atol << ")");
  DVT_CHECK_CLOSE(got, ref, atol, kRtol);
}

// Round to nearest: a half store of a float result is within half a unit in the last place (of
// half, at |ref|) of the exact value, plus `slack` * |ref| for the float arithmetic before it. kRtol
// (1e-3, about two half ulps) cannot tell that from a store that rounds toward zero (up to one
// ulp, all on one side); this can. Returns the number of elements beyond the bound.
size_t half_rounding_misses(const std::vector<float>& got, const std::vector<double>& ref, double slack) {
  size_t miss = 0;
  for (size_t i = 0; i < ref.size() && i < got.size(); ++i) {
    const double a = std::fabs(ref[i]);
    const int e = a > 0 ? std::max(std::ilogb(a), -14) : -14;  // below 2^-14: subnormal spacing 2^-24
    const double half_ulp = std::ldexp(1.0, e - 11);
    if (!(std::fabs(double(got[i]) - ref[i]) <= half_ulp + slack * a)) ++miss;
  }
  return miss;
}

struct Conv {
  int cin, cout, D, H, W, k, s;
  Act act;
  bool residual;
};

// One conv3d layer in fp16 on hctx(); returns the output and leaves the launch in last_launch().
std::vector<float> conv3d_half(const Conv& c, unsigned seed, std::vector<double>* ref) {
  auto& ctx = hctx();
  const auto in = dvt::round_half(dvt::randn(size_t(c.cin) * c.D * c.H * c.W, seed));
  const auto w = dvt::round_half(dvt::randn(size_t(c.cout) * c.cin * c.k * c.k * c.k, seed + 1, 0.2f));
  const auto b = dvt::randn(size_t(c.cout), seed + 2, 0.5f);
  int Do, Ho, Wo;
  std::vector<float> res;
  const int Dq = ops::conv_out(c.D, c.k, c.s), Hq = ops::conv_out(c.H, c.k, c.s), Wq = ops::conv_out(c.W, c.k, c.s);
  if (c.residual) res = dvt::round_half(dvt::randn(size_t(c.cout) * Dq * Hq * Wq, seed + 3));
  *ref = dvt::conv3d_ref(in, c.cin, c.D, c.H, c.W, w, b, c.cout, c.k, c.s, c.act, c.residual ? &res : nullptr, Do, Ho,
                         Wo);
  auto cw = ops::conv3d_weights(ctx, w, b, c.cout, c.cin, c.k, c.s, "test.fp16.conv3d");
  REQUIRE(cw.half);
  auto tin = ctx.from_host(in, {c.cin, c.D, c.H, c.W}, "in", rt::DType::F16);
  auto tout = ctx.tensor({c.cout, Do, Ho, Wo}, "out", rt::DType::F16);
  rt::Tensor tres;
  if (c.residual) tres = ctx.from_host(res, {c.cout, Do, Ho, Wo}, "res", rt::DType::F16);
  ops::conv3d(ctx, tin, tout, cw, c.act, c.residual ? &tres : nullptr);
  return ctx.to_host(tout);
}

uint16_t bits(float f) { return rt::float_to_half(f); }

}  // namespace

TEST_CASE("fp16: host conversion rounds to nearest even, keeps inf/NaN, saturates to inf, subnormals") {
  CHECK(bits(0.0f) == 0x0000);
  CHECK(bits(-0.0f) == 0x8000);
  CHECK(bits(1.0f) == 0x3c00);
  CHECK(bits(-2.0f) == 0xc000);
  CHECK(bits(0.5f) == 0x3800);
  CHECK(bits(65504.0f) == 0x7bff);              // the largest half
  CHECK(bits(65519.0f) == 0x7bff);              // below the midpoint to 65536
  CHECK(bits(65520.0f) == 0x7c00);              // the midpoint: ties to even = infinity
  CHECK(bits(1e9f) == 0x7c00);
  CHECK(bits(-INFINITY) == 0xfc00);
  CHECK((bits(NAN) & 0x7c00) == 0x7c00);
  CHECK((bits(NAN) & 0x03ff) != 0);
  CHECK(bits(1.0f + std::ldexp(1.0f, -11)) == 0x3c00);      // tie, even below
  CHECK(bits(1.0f + 3 * std::ldexp(1.0f, -11)) == 0x3c02);  // tie, even above
  CHECK(bits(1.0f + std::ldexp(1.0f, -11) + std::ldexp(1.0f, -20)) == 0x3c01);
  CHECK(bits(std::ldexp(1.0f, -14)) == 0x0400);             // the smallest normal
  CHECK(bits(std::ldexp(1.0f, -24)) == 0x0001);             // the smallest subnormal
  CHECK(bits(std::ldexp(1.0f, -25)) == 0x0000);             // tie to even: zero
  CHECK(bits(1.5f * std::ldexp(1.0f, -25)) == 0x0001);
  CHECK(bits(3 * std::ldexp(1.0f, -25)) == 0x0002);         // tie between 1 and 2 units: even
  CHECK(rt::half_to_float(0x3555) == 0.333251953125f);
  // Every finite half survives the round trip exactly.
  int bad = 0;
  for (uint32_t h = 0; h < 0x10000; ++h) {
    if ((h & 0x7c00) == 0x7c00 && (h & 0x3ff)) continue;  // NaN
    if (rt::float_to_half(rt::half_to_float(uint16_t(h))) != h) ++bad;
  }
  CHECK(bad == 0);
}

TEST_CASE("fp16: half tensors hold two bytes an element and convert on upload and download") {
  auto& ctx = hctx();
  const std::vector<float> v = {1.0f, -3.14159f, 1e-6f, 70000.0f, 0.1f, 2049.0f, -0.0f};
  auto t = ctx.from_host(v, {7}, "half", rt::DType::F16);
  CHECK(t.half());
  CHECK(t.buf.bytes() == 14);
  const auto back = ctx.to_host(t);
  const auto want = dvt::round_half(v);
  REQUIRE(back.size() == want.size());
  for (size_t i = 0; i < v.size(); ++i) CHECK(std::memcmp(&back[i], &want[i], 4) == 0);
  CHECK(back[1] == -3.140625f);
  CHECK(std::isinf(back[3]));
  CHECK(back[5] == 2048.0f);  // 2049 is a tie between 2048 and 2050: even
  auto f = ctx.from_host(v, {7}, "float");
  CHECK(!f.half());
  CHECK(f.buf.bytes() == 28);
}

namespace {
const Conv kDirectCases[] = {
    {5, 7, 5, 7, 13, 3, 1, Act::ReLU, false},   {5, 7, 5, 7, 13, 3, 2, Act::LeakyReLU, true},
    {5, 7, 5, 7, 13, 1, 1, Act::SiLU, true},    {7, 5, 3, 5, 9, 1, 2, Act::Sigmoid, false},
    {32, 32, 3, 5, 11, 3, 1, Act::None, true},  {32, 1, 4, 3, 7, 3, 1, Act::None, false},
    {64, 64, 3, 4, 9, 3, 2, Act::ReLU, false},
};

// kDirectCases on the direct path with the mapping {map, stage, head} (OpSettings::conv3d_*).
void direct_half_cases(rt::Conv3dMap map, rt::Toggle stage, rt::Toggle head) {
  INFO("map " << int(map) << " stage " << int(stage) << " head " << int(head));
  dvt::ScopedOps direct(hctx(), [=](rt::OpSettings& o) {
    o.conv3d_path = dvanet::Conv3dPath::Direct;
    o.conv3d_map = map;
    o.conv3d_stage = stage;
    o.conv3d_head = head;
  });
  unsigned seed = 5000;
  for (const auto& c : kDirectCases) {
    std::vector<double> ref;
    const auto got = conv3d_half(c, seed += 10, &ref);
    CHECK(hctx().last_launch().find("winograd") == std::string::npos);
    check_half(got, ref, 2e-6, "conv3d direct " + std::to_string(c.cin) + "->" + std::to_string(c.cout));  // measured 1.1e-6
  }
}
}  // namespace

// The device's own choices (row mapping on CPUs; on GPUs the interleaved one, staged where local
// memory is dedicated, the head kernel for 32 -> 1). The GPU-shaped oclgrind run leaves this case
// out (tests/CMakeLists.txt): on that GPU-type device these choices are the next case's two variants.
TEST_CASE("fp16 conv3d direct on the device default mapping: k 1 and 3, stride 1 and 2, activations, residual, odd shapes") {
  direct_half_cases(rt::Conv3dMap::Auto, rt::Toggle::Auto, rt::Toggle::Auto);
}

// The interleaved mapping (cl/conv3d_interleaved.cl) with staging off and the head kernel for the
// 32 -> 1 case, and with staging on and the head kernel off: half loads there too.
TEST_CASE("fp16 conv3d direct on the interleaved mapping: staging off + head kernel, staging on") {
  direct_half_cases(rt::Conv3dMap::Interleaved, rt::Toggle::Off, rt::Toggle::On);
  direct_half_cases(rt::Conv3dMap::Interleaved, rt::Toggle::On, rt::Toggle::Off);
}

TEST_CASE("fp16 conv3d Winograd F(2), F(4) and F(2) chunked vs the reference") {
  dvt::ScopedOps wino(hctx(), [](rt::OpSettings& o) { o.conv3d_path = dvanet::Conv3dPath::Winograd; });
  const Conv cases[] = {
      {13, 40, 3, 5, 13, 3, 1, Act::ReLU, false},
      {20, 37, 2, 3, 9, 3, 1, Act::SiLU, true},
      {32, 32, 5, 6, 11, 3, 1, Act::LeakyReLU, true},
      {64, 64, 2, 3, 5, 3, 1, Act::None, false},
  };
  for (int variant = 0; variant < 3; ++variant) {
    const char* name = variant == 0 ? "winograd F(2)" : variant == 1 ? "winograd F(4)" : "winograd F(2) chunked";
    dvt::ScopedOps v(hctx(), [&](rt::OpSettings& o) {
      o.winograd_m = variant == 1 ? 4 : 2;
      if (variant == 2) o.local_mem_limit = 32768;
    });
    unsigned seed = 6000 + 100 * variant;
    for (const auto& c : cases) {
      std::vector<double> ref;
      const auto got = conv3d_half(c, seed += 10, &ref);
      INFO(name << " " << c.cin << "->" << c.cout << ": " << hctx().last_launch());
      // F(4) falls back to F(2) where its block does not fit the local memory (Intel's 256 KB at
      // 64 -> 64, oclgrind's 32 KB everywhere); with 512 KB (PoCL) every case runs F(4).
      const std::string& launch = hctx().last_launch();
      if (variant == 1 && hctx().limits().local_mem < 512 * 1024)
        CHECK(launch.find("winograd F(") != std::string::npos);
      else
        CHECK(launch.find(name) != std::string::npos);
      // U stays float32 (cl/conv3d_winograd.cl): float rounding of the transforms only. Measured
      // 3.3e-6 F(2), 3.3e-5 F(4) (its larger transform factors), 1.3e-6 chunked.
      const double bar = variant == 0 ? 7e-6 : variant == 1 ? 7e-5 : 3e-6;
      check_half(got, ref, bar, std::string(name) + " " + std::to_string(c.cin) + "->" + std::to_string(c.cout));
    }
  }
}

TEST_CASE("fp16 deconv3d vs the reference (odd shapes, residual, in-place residual)") {
  auto& ctx = hctx();
  struct D3 {
    int cin, cout, D, H, W;
    Act act;
    bool residual;
  };
  const D3 cases[] = {{5, 7, 2, 3, 5, Act::ReLU, false}, {16, 9, 3, 2, 7, Act::None, true}, {128, 64, 1, 2, 3, Act::ReLU, true}};
  unsigned seed = 7000;
  for (const auto& c : cases) {
    seed += 10;
    const auto in = dvt::round_half(dvt::randn(size_t(c.cin) * c.D * c.H * c.W, seed));
    const auto w = dvt::round_half(dvt::randn(size_t(c.cin) * c.cout * 27, seed + 1, 0.2f));
    const auto b = dvt::randn(size_t(c.cout), seed + 2, 0.5f);
    const std::vector<int> oshape = {c.cout, 2 * c.D, 2 * c.H, 2 * c.W};
    std::vector<float> res;
    if (c.residual) res = dvt::round_half(dvt::randn(size_t(c.cout) * 8 * c.D * c.H * c.W, seed + 3));
    const auto ref = dvt::deconv3d_ref(in, c.cin, c.D, c.H, c.W, w, b, c.cout, c.act, c.residual ? &res : nullptr);
    auto cw = ops::deconv3d_weights(ctx, w, b, c.cin, c.cout, "test.fp16.deconv3d");
    auto tin = ctx.from_host(in, {c.cin, c.D, c.H, c.W}, "in", rt::DType::F16);
    // The residual in place (the hourglass's conv6): out holds it before the call.
    auto tout = c.residual ? ctx.from_host(res, oshape, "out", rt::DType::F16) : ctx.tensor(oshape, "out", rt::DType::F16);
    ops::deconv3d(ctx, tin, tout, cw, c.act, c.residual ? &tout : nullptr);
    check_half(ctx.to_host(tout), ref, 1e-6, "deconv3d " + std::to_string(c.cin) + "->" + std::to_string(c.cout));  // measured 0
  }
}

namespace {
// The attention block in fp16 at C channels (head dim C / 16) on two windows each: along W with no
// pad (mask off), along D with both pads (mask on); |got - ref| <= atol + kRtol * |ref|.
void half_attention_cases(int C, double atol) {
  auto& ctx = hctx();
  struct A3 {
    int D, H, W;
  };
  unsigned seed = 7500 + C;
  for (const A3& a : {A3{4, 4, 8}, A3{8, 3, 2}}) {
    seed += 10;
    const auto in = dvt::round_half(dvt::randn(size_t(C) * a.D * a.H * a.W, seed));
    const auto qw = dvt::round_half(dvt::randn(size_t(3) * C * C, seed + 1, 0.12f));
    const auto qb = dvt::randn(size_t(3) * C, seed + 2, 0.3f);
    const auto fw = dvt::round_half(dvt::randn(size_t(C) * C, seed + 3, 0.09f));
    const auto fb = dvt::randn(size_t(C), seed + 4, 0.2f);
    const auto ref = dvt::attention_ref(in, C, a.D, a.H, a.W, qw, qb, fw, fb);
    auto aw = ops::attention_weights(ctx, qw, qb, fw, fb, C, "test.fp16.attention");
    CHECK(aw.half);
    auto tin = ctx.from_host(in, {C, a.D, a.H, a.W}, "in", rt::DType::F16);
    auto tout = ctx.tensor({C, a.D, a.H, a.W}, "out", rt::DType::F16);
    ops::attention_block(ctx, tin, tout, aw);
    check_half(ctx.to_host(tout), ref, atol,
               "attention C " + std::to_string(C) + " " + std::to_string(a.D) + "x" + std::to_string(a.H) + "x" + std::to_string(a.W));
  }
}
}  // namespace

// qkv and the heads' outputs are stored in half as well: measured 1.55e-3 (C 128, these shapes).
TEST_CASE("fp16 attention block at head dim 8 (the network's) vs the reference: mask on and off") {
  half_attention_cases(128, 3.5e-3);
}

// The same kernels at C 32 (head dim 2; -DHD sets only trip counts): the GPU-shaped oclgrind run
// checks this case and leaves out the one above (its 128 -> 384 qkv projection is most of that run).
// Measured 1.1e-4 (PoCL and Intel's runtime).
TEST_CASE("fp16 attention block at head dim 2 vs the reference: mask on and off") { half_attention_cases(32, 2.5e-4); }

TEST_CASE("fp16 difference volume, softmax_d_multiply, regression and trilinear upsampling") {
  auto& ctx = hctx();
  const int C = 16, G = 4, D = 6, h = 5, w = 11;
  const auto fl = dvt::randn(size_t(C) * h * w, 8001), fr = dvt::randn(size_t(C) * h * w, 8002);
  const auto att = dvt::randn(size_t(G) * h * w, 8003);
  {
    auto tl = ctx.from_host(fl, {C, h, w}, "fl"), tr = ctx.from_host(fr, {C, h, w}, "fr"), ta = ctx.from_host(att, {G, h, w}, "att");
    auto out = ctx.tensor({G, D, h, w}, "vol", rt::DType::F16);
    ops::diff_volume(ctx, tl, tr, &ta, out);
    const auto ref = dvt::diff_volume_ref(fl, fr, &att, C, G, D, h, w);
    const auto got = ctx.to_host(out);
    check_half(got, ref, 1e-7, "diff_volume");  // only the output rounding: measured 0
    // ... rounded to nearest: within half a half-ulp (the float sum and scaling before the store:
    // about 1e-7 relative)
    CHECK(half_rounding_misses(got, ref, 1e-6) == 0);
  }
  {
    const int Cv = 5, Dv = 7, H = 3, W = 13;  // W: a full vector of 8 lanes and a partial one
    const auto in = dvt::round_half(dvt::randn(size_t(Cv) * Dv * H * W, 8010));
    const auto lg = dvt::round_half(dvt::randn(size_t(Dv) * H * W, 8011, 2.0f));
    auto tin = ctx.from_host(in, {Cv, Dv, H, W}, "in", rt::DType::F16);
    auto tatt = ctx.from_host(lg, {1, Dv, H, W}, "att", rt::DType::F16);
    const auto ref = dvt::softmax_d_multiply_ref(in, lg, Cv, Dv, H, W);
    ops::softmax_d_multiply(ctx, tin, tatt, tin, "test.fp16.softmax");  // in place, as C_tda
    check_half(ctx.to_host(tin), ref, 1e-7, "softmax_d_multiply");  // measured 2.5e-8
  }
  {
    const int d = 6, lh = 4, lw = 7, maxdisp = 24, H = 16, W = 28;
    const auto lg = dvt::round_half(dvt::randn(size_t(d) * lh * lw, 8020, 3.0f));
    auto tl = ctx.from_host(lg, {1, d, lh, lw}, "logits", rt::DType::F16);
    auto td = ctx.tensor({H, W}, "disp"), tp = ctx.tensor({maxdisp, H, W}, "prob");
    ops::disparity_regression(ctx, tl, maxdisp, td, &tp);
    std::vector<double> disp, prob;
    dvt::disparity_regression_ref(lg, d, lh, lw, maxdisp, H, W, disp, prob);
    // Float32 outputs from half logits: float arithmetic only (measured 1.9e-6 px, 1.2e-7).
    DVT_CHECK_CLOSE(ctx.to_host(td), disp, 1e-5, 1e-5);
    DVT_CHECK_CLOSE(ctx.to_host(tp), prob, 1e-6, 1e-5);
    auto up = ctx.tensor({1, maxdisp, H, W}, "up");
    ops::upsample_trilinear(ctx, tl, up, "test.fp16.up");
    DVT_CHECK_CLOSE(ctx.to_host(up), dvt::upsample_trilinear_ref(lg, 1, d, lh, lw, maxdisp, H, W), 1e-5, 1e-5);  // measured 9.5e-7
  }
}

TEST_CASE("fp16: a layer refuses tensors of the other precision, and the CLBlast conv3d path") {
  auto& ctx = hctx();
  const auto w = dvt::randn(size_t(4) * 4 * 27, 9001, 0.2f), b = dvt::randn(4, 9002);
  auto cw = ops::conv3d_weights(ctx, w, b, 4, 4, 3, 1, "test.fp16.mix");
  auto f32 = ctx.tensor({4, 3, 3, 3}, "f32");
  auto f16 = ctx.tensor({4, 3, 3, 3}, "f16", rt::DType::F16);
  auto out16 = ctx.tensor({4, 3, 3, 3}, "out16", rt::DType::F16);
  const std::string e = dvt::error_of([&] { ops::conv3d(ctx, f32, out16, cw, Act::None); });
  CHECK(e.find("test.fp16.mix") != std::string::npos);
  CHECK(e.find("precision mismatch") != std::string::npos);
  CHECK_THROWS_AS(ops::conv3d(ctx, f16, f32, cw, Act::None), dvanet::InputError);
  auto dw = ops::deconv3d_weights(ctx, w, b, 4, 4, "test.fp16.mixdeconv");
  auto big = ctx.tensor({4, 6, 6, 6}, "big");
  CHECK_THROWS_AS(ops::deconv3d(ctx, f16, big, dw, Act::None), dvanet::InputError);
  {
    dvt::ScopedOps clb(ctx, [](rt::OpSettings& o) { o.conv3d_path = dvanet::Conv3dPath::CLBlast; });
    const auto cwc = ops::conv3d_weights(ctx, w, b, 4, 4, 3, 1, "test.fp16.clblast");  // planned on that route
    REQUIRE(cwc.plan.route == ops::Conv3dRoute::CLBlast);
    const std::string c = dvt::error_of([&] { ops::conv3d(ctx, f16, out16, cwc, Act::None); });
    CHECK(c.find("clblast") != std::string::npos);
    CHECK(c.find("fp16") != std::string::npos);
  }
  // A float32 context's weights refuse half tensors.
  auto cw32 = ops::conv3d_weights(dvt::ctx(), w, b, 4, 4, 3, 1, "test.fp32.mix");
  CHECK(!cw32.half);
  auto h16 = dvt::ctx().tensor({4, 3, 3, 3}, "h16", rt::DType::F16);
  auto o32 = dvt::ctx().tensor({4, 3, 3, 3}, "o32");
  CHECK_THROWS_AS(ops::conv3d(dvt::ctx(), h16, o32, cw32, Act::None), dvanet::InputError);
}

// Releasing the fp16 context releases its buffers (the run's end does this too: dvt::at_run_end).
TEST_CASE("fp16: the half context is released before exit, with its buffers") {
  const long before = rt::live_mem_objects();
  hctx();
  g_hctx.reset();
  CHECK(rt::live_mem_objects() <= before);
}
