// Every OpenCL kernel of the library on tiny shapes, against double-precision CPU references
// written from the op contracts in src/ops/ops.hpp (not from the kernels).
//
// Two roles:
//   - a unit test on the default device (PoCL), like every tests/test_*.cpp;
//   - the `oclgrind_kernels` CTest test (label `oclgrind`, tests/CMakeLists.txt) runs this same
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
#include <cmath>
#include <cstdlib>
#include <memory>
#include <string>
#include <vector>

#include "ops/ops.hpp"
#include "test_util.hpp"

namespace ops = dvanet::ops;
using dvanet::ops::Act;
using dvanet::rt::Tensor;
using Vd = std::vector<double>;
using Vf = std::vector<float>;

namespace {

// This file's own context (not dvt::ctx()), released when the test run ends, before main()
// returns: under oclgrind an OpenCL call from a static destructor crashes, because oclgrind's
// runtime keeps per-thread state that exit() destroys before static objects
// ("corrupted double-linked list" at exit otherwise).
std::unique_ptr<dvanet::rt::Context>& context_holder() {
  static std::unique_ptr<dvanet::rt::Context> c;
  return c;
}
dvanet::rt::Context& C() {
  auto& c = context_holder();
  if (!c) c = dvt::make_context();
  return *c;
}
struct ReleaseContextAtEnd : doctest::IReporter {
  explicit ReleaseContextAtEnd(const doctest::ContextOptions&) {}
  void report_query(const doctest::QueryData&) override {}
  void test_run_start() override {}
  void test_run_end(const doctest::TestRunStats&) override { context_holder().reset(); }
  void test_case_start(const doctest::TestCaseData&) override {}
  void test_case_reenter(const doctest::TestCaseData&) override {}
  void test_case_end(const doctest::CurrentTestCaseStats&) override {}
  void test_case_exception(const doctest::TestCaseException&) override {}
  void subcase_start(const doctest::SubcaseSignature&) override {}
  void subcase_end() override {}
  void log_assert(const doctest::AssertData&) override {}
  void log_message(const doctest::MessageData&) override {}
  void test_case_skipped(const doctest::TestCaseData&) override {}
};
DOCTEST_REGISTER_LISTENER("release_cl_context", 1, ReleaseContextAtEnd);

double act_ref(double v, Act a) {
  switch (a) {
    case Act::None: return v;
    case Act::ReLU: return v > 0 ? v : 0;
    case Act::LeakyReLU: return v >= 0 ? v : 0.01 * v;
    case Act::SiLU: return v / (1 + std::exp(-v));
    case Act::Sigmoid: return 1 / (1 + std::exp(-v));
  }
  return v;
}

const char* act_name(Act a) {
  switch (a) {
    case Act::None: return "none";
    case Act::ReLU: return "relu";
    case Act::LeakyReLU: return "leaky";
    case Act::SiLU: return "silu";
    case Act::Sigmoid: return "sigmoid";
  }
  return "?";
}


// ---------------------------------------------------------------- 2D references

// out = act(conv(in * scale) + bias + residual); PyTorch weight [cout, cin/groups, k, k], pad (k-1)/2.
Vd conv2d_ref(const Vf& in, int cin, int H, int W, const Vf& w, const Vf& bias, int cout, int k, int s, int groups,
              Act act, const Vf* res, const Vf* scale) {
  const int p = (k - 1) / 2, Ho = ops::conv_out(H, k, s), Wo = ops::conv_out(W, k, s);
  const int cpg = cin / groups, opg = cout / groups;
  Vd out(size_t(cout) * Ho * Wo);
  for (int co = 0; co < cout; ++co) {
    const int g = co / opg;
    for (int y = 0; y < Ho; ++y)
      for (int x = 0; x < Wo; ++x) {
        double acc = bias[co];
        for (int cl = 0; cl < cpg; ++cl) {
          const int ci = g * cpg + cl;
          const double sc = scale ? (*scale)[ci] : 1.0;
          for (int ky = 0; ky < k; ++ky)
            for (int kx = 0; kx < k; ++kx) {
              const int iy = y * s - p + ky, ix = x * s - p + kx;
              if (iy < 0 || iy >= H || ix < 0 || ix >= W) continue;
              acc += double(w[((size_t(co) * cpg + cl) * k + ky) * k + kx]) * double(in[dvt::idx3(ci, iy, ix, H, W)]) * sc;
            }
        }
        const size_t o = dvt::idx3(co, y, x, Ho, Wo);
        if (res) acc += (*res)[o];
        out[o] = act_ref(acc, act);
      }
  }
  return out;
}

// Bilinear, align_corners=True, source coordinates computed in float as the op documents.
double bilinear_at(const Vf& in, int c, int h, int w, float sy, float sx, int y, int x) {
  const float fy = sy * float(y), fx = sx * float(x);
  const int y0 = int(fy), x0 = int(fx), y1 = std::min(y0 + 1, h - 1), x1 = std::min(x0 + 1, w - 1);
  const double ly = double(fy) - y0, lx = double(fx) - x0;
  auto at = [&](int yy, int xx) { return double(in[dvt::idx3(c, yy, xx, h, w)]); };
  return (1 - ly) * ((1 - lx) * at(y0, x0) + lx * at(y0, x1)) + ly * ((1 - lx) * at(y1, x0) + lx * at(y1, x1));
}
float ac(int n_in, int n_out) { return n_out > 1 ? float(n_in - 1) / float(n_out - 1) : 0.0f; }

// ---------------------------------------------------------------- 3D references

Vd conv3d_ref(const Vf& in, int cin, int D, int H, int W, const Vf& w, const Vf& bias, int cout, int k, int s, Act act,
              const Vf* res) {
  const int p = (k - 1) / 2, Do = ops::conv_out(D, k, s), Ho = ops::conv_out(H, k, s), Wo = ops::conv_out(W, k, s);
  Vd out(size_t(cout) * Do * Ho * Wo);
  for (int co = 0; co < cout; ++co)
    for (int z = 0; z < Do; ++z)
      for (int y = 0; y < Ho; ++y)
        for (int x = 0; x < Wo; ++x) {
          double acc = bias.empty() ? 0.0 : bias[co];
          for (int ci = 0; ci < cin; ++ci)
            for (int kz = 0; kz < k; ++kz)
              for (int ky = 0; ky < k; ++ky)
                for (int kx = 0; kx < k; ++kx) {
                  const int iz = z * s - p + kz, iy = y * s - p + ky, ix = x * s - p + kx;
                  if (iz < 0 || iz >= D || iy < 0 || iy >= H || ix < 0 || ix >= W) continue;
                  acc += double(w[(((size_t(co) * cin + ci) * k + kz) * k + ky) * k + kx]) *
                         double(in[dvt::idx4(ci, iz, iy, ix, D, H, W)]);
                }
          const size_t o = dvt::idx4(co, z, y, x, Do, Ho, Wo);
          if (res) acc += (*res)[o];
          out[o] = act_ref(acc, act);
        }
  return out;
}

// ConvTranspose3d k3 s2 p1 output_padding 1, weight [cin, cout, 3, 3, 3]: out index = 2 * in - 1 + k.
Vd deconv3d_ref(const Vf& in, int cin, int D, int H, int W, const Vf& w, const Vf& bias, int cout, Act act,
                const Vf* res) {
  const int Do = 2 * D, Ho = 2 * H, Wo = 2 * W;
  Vd out(size_t(cout) * Do * Ho * Wo, 0.0);
  for (int ci = 0; ci < cin; ++ci)
    for (int co = 0; co < cout; ++co)
      for (int z = 0; z < D; ++z)
        for (int y = 0; y < H; ++y)
          for (int x = 0; x < W; ++x)
            for (int kz = 0; kz < 3; ++kz)
              for (int ky = 0; ky < 3; ++ky)
                for (int kx = 0; kx < 3; ++kx) {
                  const int oz = 2 * z - 1 + kz, oy = 2 * y - 1 + ky, ox = 2 * x - 1 + kx;
                  if (oz < 0 || oz >= Do || oy < 0 || oy >= Ho || ox < 0 || ox >= Wo) continue;
                  out[dvt::idx4(co, oz, oy, ox, Do, Ho, Wo)] +=
                      double(in[dvt::idx4(ci, z, y, x, D, H, W)]) *
                      double(w[(((size_t(ci) * cout + co) * 3 + kz) * 3 + ky) * 3 + kx]);
                }
  for (int co = 0; co < cout; ++co)
    for (size_t i = 0; i < size_t(Do) * Ho * Wo; ++i) {
      const size_t o = size_t(co) * Do * Ho * Wo + i;
      double v = out[o] + (bias.empty() ? 0.0 : bias[co]);
      if (res) v += (*res)[o];
      out[o] = act_ref(v, act);
    }
  return out;
}

// docs/design.md, "Windowed attention": zero-padded token grid (H, W up to multiples of 4), 4x4x4
// windows of tokens in (d, h, w) order, per head softmax(q k^T / sqrt(hd) + mask) v where the mask
// adds -1000 between a padded and a real token only when both pads are non-zero; crop; final1x1.
Vd attention_ref(const Vf& in, int C, int D, int H, int W, const Vf& qw, const Vf& qb, const Vf& fw, const Vf& fb) {
  const int heads = 16, hd = C / heads;
  const int Hp = (H + 3) / 4 * 4, Wp = (W + 3) / 4 * 4;
  const bool mask = Hp > H && Wp > W;
  auto x_at = [&](int c, int z, int y, int x) { return (y < H && x < W) ? double(in[dvt::idx4(c, z, y, x, D, H, W)]) : 0.0; };
  Vd heads_out(size_t(C) * D * H * W, 0.0);
  for (int wz = 0; wz < D / 4; ++wz)
    for (int wy = 0; wy < Hp / 4; ++wy)
      for (int wx = 0; wx < Wp / 4; ++wx) {
        int tz[64], ty[64], tx[64];
        for (int t = 0; t < 64; ++t) {
          tz[t] = wz * 4 + t / 16;
          ty[t] = wy * 4 + (t / 4) % 4;
          tx[t] = wx * 4 + t % 4;
        }
        Vd qkv(size_t(64) * 3 * C);
        for (int t = 0; t < 64; ++t)
          for (int o = 0; o < 3 * C; ++o) {
            double s = qb[o];
            for (int c = 0; c < C; ++c) s += double(qw[size_t(o) * C + c]) * x_at(c, tz[t], ty[t], tx[t]);
            qkv[size_t(t) * 3 * C + o] = s;
          }
        for (int h = 0; h < heads; ++h)
          for (int i = 0; i < 64; ++i) {
            if (ty[i] >= H || tx[i] >= W) continue;  // cropped away
            double l[64], mx = -1e300;
            const bool pi = ty[i] >= H || tx[i] >= W;
            for (int j = 0; j < 64; ++j) {
              double dot = 0;
              for (int e = 0; e < hd; ++e) dot += qkv[size_t(i) * 3 * C + h * hd + e] * qkv[size_t(j) * 3 * C + C + h * hd + e];
              l[j] = dot / std::sqrt(double(hd));
              const bool pj = ty[j] >= H || tx[j] >= W;
              if (mask && pi != pj) l[j] -= 1000.0;
              mx = std::max(mx, l[j]);
            }
            double sum = 0;
            for (int j = 0; j < 64; ++j) sum += (l[j] = std::exp(l[j] - mx));
            for (int e = 0; e < hd; ++e) {
              double a = 0;
              for (int j = 0; j < 64; ++j) a += l[j] * qkv[size_t(j) * 3 * C + 2 * C + h * hd + e];
              heads_out[dvt::idx4(h * hd + e, tz[i], ty[i], tx[i], D, H, W)] = a / sum;
            }
          }
      }
  Vd out(size_t(C) * D * H * W);
  const size_t n = size_t(D) * H * W;
  for (int co = 0; co < C; ++co)
    for (size_t i = 0; i < n; ++i) {
      double s = fb[co];
      for (int c = 0; c < C; ++c) s += double(fw[size_t(co) * C + c]) * heads_out[size_t(c) * n + i];
      out[size_t(co) * n + i] = s;
    }
  return out;
}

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
  const Vd ref = conv2d_ref(x, c.cin, c.H, c.W, w, b, c.cout, c.k, c.s, c.groups, c.act, c.residual ? &r : nullptr,
                            c.scale ? &sc : nullptr);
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
  const bool cpu = C().limits().is_cpu;
  const std::pair<int, int> other = cpu ? std::make_pair(1, 4) : std::make_pair(8, 1);
  for (const std::pair<int, int> vec : {std::make_pair(0, 0), other}) {
    dvt::ScopedOps e(C(), [&](dvanet::rt::OpSettings& o) {
      o.conv2d_vw = vec.first;
      o.conv2d_xv = vec.second;
    });
    INFO("conv2d tile " << (vec.first ? std::to_string(vec.first) + "," + std::to_string(vec.second)
                                      : std::string("(device default)")));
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
    const int HW = cs.H * cs.W;
    Vd mean(cs.c, 0.0), hid(cs.sq), ref(cs.c);
    for (int c = 0; c < cs.c; ++c) {
      for (int i = 0; i < HW; ++i) mean[c] += x[size_t(c) * HW + i];
      mean[c] /= HW;
    }
    for (int j = 0; j < cs.sq; ++j) {
      double s = b1[j];
      for (int c = 0; c < cs.c; ++c) s += double(w1[size_t(j) * cs.c + c]) * mean[c];
      hid[j] = act_ref(s, Act::SiLU);
    }
    for (int c = 0; c < cs.c; ++c) {
      double s = b2[c];
      for (int j = 0; j < cs.sq; ++j) s += double(w2[size_t(c) * cs.sq + j]) * hid[j];
      ref[c] = act_ref(s, Act::Sigmoid);
    }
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
    Vd ref(size_t(cs.c) * cs.H * cs.W);
    for (int c = 0; c < cs.c; ++c)
      for (int y = 0; y < cs.H; ++y)
        for (int xx = 0; xx < cs.W; ++xx)
          ref[dvt::idx3(c, y, xx, cs.H, cs.W)] = bilinear_at(x, c, cs.h, cs.w, ac(cs.h, cs.H), ac(cs.w, cs.W), y, xx);
    INFO("upsample " << cs.c << "x" << cs.h << "x" << cs.w << " -> " << cs.H << "x" << cs.W);
    DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 2e-5, 1e-5);
  }
  // depth: Z = sum_c softmax_c(up(F)) * c / (C - 1)
  const int Cc = 5, h = 3, w = 4, H = 12, W = 16;
  const Vf f = dvt::randn(size_t(Cc) * h * w, 47, 2.0f);
  Tensor tf = ctx.from_host(f, {Cc, h, w}, "fatt");
  Tensor tz = ctx.tensor({H, W}, "depth");
  ops::depth_regression(ctx, tf, tz);
  Vd ref(size_t(H) * W);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      double v[Cc], m = -1e300, s = 0, z = 0;
      for (int c = 0; c < Cc; ++c) m = std::max(m, v[c] = bilinear_at(f, c, h, w, ac(h, H), ac(w, W), y, x));
      for (int c = 0; c < Cc; ++c) s += (v[c] = std::exp(v[c] - m));
      for (int c = 0; c < Cc; ++c) z += v[c] / s * c / (Cc - 1);
      ref[size_t(y) * W + x] = z;
    }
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
    Vd ref(size_t(G) * D * h * w, 0.0);
    const int cpg = Cc / G;
    for (int g = 0; g < G; ++g)
      for (int d = 0; d < D; ++d)
        for (int y = 0; y < h; ++y)
          for (int x = d; x < w; ++x) {
            double s = 0;
            for (int c = g * cpg; c < (g + 1) * cpg; ++c)
              s += double(fl[dvt::idx3(c, y, x, h, w)]) - double(fr[dvt::idx3(c, y, x - d, h, w)]);
            s /= cpg;
            if (with_att) s *= att[dvt::idx3(g, y, x, h, w)];
            ref[dvt::idx4(g, d, y, x, D, h, w)] = s;
          }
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
                  conv3d_ref(x, c.cin, c.D, c.H, c.W, w, b, c.cout, c.k, c.s, c.act, c.residual ? &r : nullptr), 2e-5,
                  1e-4);
}
}  // namespace

TEST_CASE("small: conv3d k1 / k3, stride 1 / 2, residual, partial channel tiles") {
  unsigned seed = 300;
  for (const Conv3dCase c : {Conv3dCase{3, 5, 3, 4, 5, 3, 1, Act::ReLU, true}, Conv3dCase{4, 17, 4, 5, 6, 3, 2, Act::LeakyReLU, false},
                             Conv3dCase{6, 1, 2, 3, 7, 1, 1, Act::LeakyReLU, false}, Conv3dCase{5, 1, 3, 3, 9, 3, 1, Act::None, false},
                             Conv3dCase{8, 16, 2, 2, 3, 1, 1, Act::None, true}, Conv3dCase{2, 4, 5, 3, 2, 3, 2, Act::ReLU, false}})
    run_conv3d(c, seed += 10);
}

TEST_CASE("small: conv3d Winograd F(2x2x2,3x3x3): 16 channels (default path), forced 4-wide blocks, borders") {
  run_conv3d(Conv3dCase{3, 16, 3, 3, 11, 3, 1, Act::ReLU, true}, 360);  // W 11: a partial 8-wide row store
  dvt::ScopedOps e(C(), [](dvanet::rt::OpSettings& o) { o.conv3d_path = dvanet::rt::Conv3dPath::Winograd; });
  run_conv3d(Conv3dCase{2, 5, 2, 3, 3, 3, 1, Act::SiLU, false}, 370);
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
  unsigned seed = 400;
  for (const Case c : {Case{4, 3, 2, 2, 3, Act::ReLU, true}, Case{8, 5, 1, 3, 2, Act::None, false},
                       Case{3, 17, 2, 1, 3, Act::ReLU, true}}) {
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
                    deconv3d_ref(x, c.cin, c.D, c.H, c.W, w, b, c.cout, c.act, c.residual ? &r : nullptr), 2e-5, 1e-4);
  }
}

TEST_CASE("small: windowed attention, masked and unmasked windows") {
  auto& ctx = C();
  struct Case {
    int c, D, H, W;
  };
  // C 128 (head dim 8, the network's) on one window with both pads (mask on); C 32 (head dim 2) on
  // two windows with a right pad only (mask off) and on an unpadded window.
  for (const Case cs : {Case{128, 4, 3, 2}, Case{32, 4, 4, 6}, Case{32, 4, 4, 4}}) {
    const int Cc = cs.c;
    const Vf x = dvt::randn(size_t(Cc) * cs.D * cs.H * cs.W, 61 + cs.W);
    const Vf qw = dvt::randn(size_t(3) * Cc * Cc, 62, 0.12f), qb = dvt::randn(size_t(3) * Cc, 63, 0.3f);
    const Vf fw = dvt::randn(size_t(Cc) * Cc, 64, 0.09f), fb = dvt::randn(size_t(Cc), 65, 0.2f);
    const auto aw = ops::attention_weights(ctx, qw, qb, fw, fb, Cc, "att");
    Tensor tin = ctx.from_host(x, {Cc, cs.D, cs.H, cs.W}, "in");
    Tensor tout = ctx.tensor({Cc, cs.D, cs.H, cs.W}, "out");
    ops::attention_block(ctx, tin, tout, aw);
    INFO("attention C " << Cc << " " << cs.D << "x" << cs.H << "x" << cs.W);
    DVT_CHECK_CLOSE(ctx.to_host(tout), attention_ref(x, Cc, cs.D, cs.H, cs.W, qw, qb, fw, fb), 2e-5, 1e-4);
  }
}

TEST_CASE("small: softmax over disparity times the volume") {
  auto& ctx = C();
  const int Cc = 3, D = 5, H = 3, W = 7;
  const Vf x = dvt::randn(size_t(Cc) * D * H * W, 71), a = dvt::randn(size_t(D) * H * W, 72, 3.0f);
  Tensor tin = ctx.from_host(x, {Cc, D, H, W}, "in"), ta = ctx.from_host(a, {1, D, H, W}, "att");
  Tensor tout = ctx.tensor({Cc, D, H, W}, "out");
  ops::softmax_d_multiply(ctx, tin, ta, tout, "sm");
  Vd ref(x.size());
  for (int y = 0; y < H; ++y)
    for (int xx = 0; xx < W; ++xx) {
      double m = -1e300, s = 0;
      for (int d = 0; d < D; ++d) m = std::max(m, double(a[dvt::idx3(d, y, xx, H, W)]));
      for (int d = 0; d < D; ++d) s += std::exp(a[dvt::idx3(d, y, xx, H, W)] - m);
      for (int c = 0; c < Cc; ++c)
        for (int d = 0; d < D; ++d)
          ref[dvt::idx4(c, d, y, xx, D, H, W)] =
              double(x[dvt::idx4(c, d, y, xx, D, H, W)]) * std::exp(a[dvt::idx3(d, y, xx, H, W)] - m) / s;
    }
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
    Vd ref(size_t(Cc) * D * H * W);
    const float sz = ac(d, D);
    for (int c = 0; c < Cc; ++c)
      for (int z = 0; z < D; ++z) {
        const float fz = sz * float(z);
        const int z0 = int(fz), z1 = std::min(z0 + 1, d - 1);
        const double lz = double(fz) - z0;
        for (int y = 0; y < H; ++y)
          for (int xx = 0; xx < W; ++xx) {
            Vf p0(x.begin() + long(size_t(c * d + z0) * h * w), x.begin() + long(size_t(c * d + z0 + 1) * h * w));
            Vf p1(x.begin() + long(size_t(c * d + z1) * h * w), x.begin() + long(size_t(c * d + z1 + 1) * h * w));
            ref[dvt::idx4(c, z, y, xx, D, H, W)] =
                (1 - lz) * bilinear_at(p0, 0, h, w, ac(h, H), ac(w, W), y, xx) +
                lz * bilinear_at(p1, 0, h, w, ac(h, H), ac(w, W), y, xx);
          }
      }
    DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 1e-5, 1e-5);
  }
  // regression: logits {1,4,3,5} -> {16,12,20}, softmax over d, sum d * P
  const int DL = 4, h = 3, w = 5, maxdisp = 16, H = 12, W = 20;
  const Vf lg = dvt::randn(size_t(DL) * h * w, 82, 3.0f);
  Tensor tl = ctx.from_host(lg, {1, DL, h, w}, "logits");
  Vd rdisp(size_t(H) * W), rprob(size_t(maxdisp) * H * W);
  const float sz = ac(DL, maxdisp);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      double b[DL], v[maxdisp], m = -1e300, s = 0, ds = 0;
      for (int k = 0; k < DL; ++k) b[k] = bilinear_at(lg, k, h, w, ac(h, H), ac(w, W), y, x);
      for (int d = 0; d < maxdisp; ++d) {
        const float fz = sz * float(d);
        const int z0 = int(fz), z1 = std::min(z0 + 1, DL - 1);
        const double lz = double(fz) - z0;
        m = std::max(m, v[d] = (1 - lz) * b[z0] + lz * b[z1]);
      }
      for (int d = 0; d < maxdisp; ++d) s += (v[d] = std::exp(v[d] - m));
      for (int d = 0; d < maxdisp; ++d) {
        ds += d * v[d] / s;
        rprob[dvt::idx3(d, y, x, H, W)] = v[d] / s;
      }
      rdisp[size_t(y) * W + x] = ds;
    }
  for (bool with_prob : {true, false}) {
    Tensor td = ctx.tensor({H, W}, "disp");
    Tensor tp = ctx.tensor({maxdisp, H, W}, "prob");
    ops::disparity_regression(ctx, tl, maxdisp, td, with_prob ? &tp : nullptr, "reg");
    INFO("with_prob " << with_prob);
    DVT_CHECK_CLOSE(ctx.to_host(td), rdisp, 2e-4, 1e-5);
    if (with_prob) DVT_CHECK_CLOSE(ctx.to_host(tp), rprob, 1e-6, 1e-4);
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
