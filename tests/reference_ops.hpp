// Plain CPU references of the ops of src/ops/ops.hpp: the ground truth of the op tests
// (test_conv2d, test_conv3d, test_deconv3d, test_se, test_elementwise, test_attention,
// test_diff_volume, test_regression, test_upsample2d, test_tuning and test_kernels_small, which also
// runs them under oclgrind). Written from the op contracts and PyTorch's definitions, never from the
// kernels: one output element at a time, its terms in the textbook order, every sum in double, no
// tiling, packing or reuse. Shapes are C order, batch 1: {C,H,W} and {C,D,H,W}.
#pragma once
#include <algorithm>
#include <cmath>
#include <string>
#include <vector>

#include "ops/ops.hpp"
#include "test_util.hpp"

namespace dvt {

using RefVec = std::vector<double>;
using InVec = std::vector<float>;

// ---------------------------------------------------------------- activations

inline double act_ref(double v, dvanet::ops::Act a) {
  using dvanet::ops::Act;
  switch (a) {
    case Act::None: return v;
    case Act::ReLU: return v > 0 ? v : 0;
    case Act::LeakyReLU: return v >= 0 ? v : 0.01 * v;
    case Act::SiLU: return v / (1 + std::exp(-v));
    case Act::Sigmoid: return 1 / (1 + std::exp(-v));
  }
  return v;
}

// The fixtures' spelling of an activation (params.txt "act=").
inline const char* act_name(dvanet::ops::Act a) {
  using dvanet::ops::Act;
  switch (a) {
    case Act::None: return "none";
    case Act::ReLU: return "relu";
    case Act::LeakyReLU: return "leaky";
    case Act::SiLU: return "silu";
    case Act::Sigmoid: return "sigmoid";
  }
  return "?";
}
inline dvanet::ops::Act parse_act(const std::string& a) {
  using dvanet::ops::Act;
  for (Act x : {Act::ReLU, Act::LeakyReLU, Act::SiLU, Act::Sigmoid})
    if (a == act_name(x)) return x;
  REQUIRE_MESSAGE(a == "none", "unknown act " << a);
  return Act::None;
}

// ---------------------------------------------------------------- convolutions

// Output size of a convolution with padding (k-1)/2: floor((n + 2p - k) / s) + 1.
inline int conv_out_ref(int n, int k, int s) { return (n + 2 * ((k - 1) / 2) - k) / s + 1; }

// PyTorch Conv2d, weight [cout][cin/groups][k][k], padding (k-1)/2, of the input times `scale` (one
// factor per input channel, the SE scale; none when null), + bias (none when empty) [+ residual],
// then the activation: {cin,H,W} -> {cout,Ho,Wo}.
inline RefVec conv2d_ref(const InVec& in, int cin, int H, int W, const InVec& w, const InVec& bias, int cout, int k,
                         int s, int groups, dvanet::ops::Act act, const InVec* res = nullptr,
                         const InVec* scale = nullptr) {
  const int p = (k - 1) / 2, Ho = conv_out_ref(H, k, s), Wo = conv_out_ref(W, k, s);
  const int cig = cin / groups, cog = cout / groups;
  RefVec out(size_t(cout) * Ho * Wo);
  for (int co = 0; co < cout; ++co) {
    const int g = co / cog;
    for (int y = 0; y < Ho; ++y)
      for (int x = 0; x < Wo; ++x) {
        double acc = bias.empty() ? 0.0 : bias[co];
        for (int cl = 0; cl < cig; ++cl) {
          const int ci = g * cig + cl;
          for (int ky = 0; ky < k; ++ky)
            for (int kx = 0; kx < k; ++kx) {
              const int iy = y * s + ky - p, ix = x * s + kx - p;
              if (iy < 0 || iy >= H || ix < 0 || ix >= W) continue;
              double v = in[idx3(ci, iy, ix, H, W)];
              if (scale) v *= (*scale)[ci];
              acc += v * w[((size_t(co) * cig + cl) * k + ky) * k + kx];
            }
        }
        const size_t o = idx3(co, y, x, Ho, Wo);
        if (res) acc += (*res)[o];
        out[o] = act_ref(acc, act);
      }
  }
  return out;
}

// PyTorch Conv3d, weight [cout][cin][k][k][k], padding (k-1)/2, + bias (none when empty)
// [+ residual], then the activation: {cin,D,H,W} -> {cout,Do,Ho,Wo} (the output size is returned in
// Do, Ho, Wo).
inline RefVec conv3d_ref(const InVec& in, int cin, int D, int H, int W, const InVec& w, const InVec& bias, int cout,
                         int k, int s, dvanet::ops::Act act, const InVec* res, int& Do, int& Ho, int& Wo) {
  const int p = (k - 1) / 2;
  Do = conv_out_ref(D, k, s);
  Ho = conv_out_ref(H, k, s);
  Wo = conv_out_ref(W, k, s);
  RefVec out(size_t(cout) * Do * Ho * Wo);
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
                         double(in[idx4(ci, iz, iy, ix, D, H, W)]);
                }
          const size_t o = idx4(co, z, y, x, Do, Ho, Wo);
          if (res) acc += (*res)[o];
          out[o] = act_ref(acc, act);
        }
  return out;
}
inline RefVec conv3d_ref(const InVec& in, int cin, int D, int H, int W, const InVec& w, const InVec& bias, int cout,
                         int k, int s, dvanet::ops::Act act, const InVec* res = nullptr) {
  int Do, Ho, Wo;
  return conv3d_ref(in, cin, D, H, W, w, bias, cout, k, s, act, res, Do, Ho, Wo);
}

// PyTorch ConvTranspose3d k3 s2 p1 output_padding 1, weight [cin][cout][3][3][3], written as a
// SCATTER (each input voxel adds its 27 taps at o = 2*i - 1 + t, the definition of a transposed
// convolution, independent of the gather the kernel uses), + bias (none when empty) [+ residual],
// then the activation: {cin,D,H,W} -> {cout,2D,2H,2W}.
inline RefVec deconv3d_ref(const InVec& in, int cin, int D, int H, int W, const InVec& w, const InVec& bias, int cout,
                           dvanet::ops::Act act, const InVec* res = nullptr) {
  const int Do = 2 * D, Ho = 2 * H, Wo = 2 * W;
  RefVec out(size_t(cout) * Do * Ho * Wo, 0.0);
  for (int ci = 0; ci < cin; ++ci)
    for (int z = 0; z < D; ++z)
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          const double v = in[idx4(ci, z, y, x, D, H, W)];
          for (int co = 0; co < cout; ++co)
            for (int tz = 0; tz < 3; ++tz)
              for (int ty = 0; ty < 3; ++ty)
                for (int tx = 0; tx < 3; ++tx) {
                  const int oz = 2 * z - 1 + tz, oy = 2 * y - 1 + ty, ox = 2 * x - 1 + tx;
                  if (oz < 0 || oz >= Do || oy < 0 || oy >= Ho || ox < 0 || ox >= Wo) continue;
                  out[idx4(co, oz, oy, ox, Do, Ho, Wo)] += v * w[(((size_t(ci) * cout + co) * 3 + tz) * 3 + ty) * 3 + tx];
                }
        }
  for (int co = 0; co < cout; ++co)
    for (size_t i = 0; i < size_t(Do) * Ho * Wo; ++i) {
      const size_t o = size_t(co) * Do * Ho * Wo + i;
      double s = out[o] + (bias.empty() ? 0.0 : bias[co]);
      if (res) s += (*res)[o];
      out[o] = act_ref(s, act);
    }
  return out;
}

// ---------------------------------------------------------------- 2D ops

// Squeeze-excite: scale{C} = sigmoid(fc2(SiLU(fc1(mean_hw(in))))); in {C,HW}, fc1 [sq][C] + b1,
// fc2 [C][sq] + b2.
inline RefVec squeeze_excite_ref(const InVec& in, int C, int HW, const InVec& w1, const InVec& b1, const InVec& w2,
                                 const InVec& b2, int sq) {
  RefVec mean(C), hid(sq), out(C);
  for (int c = 0; c < C; ++c) {
    double s = 0;
    for (int i = 0; i < HW; ++i) s += in[size_t(c) * HW + i];
    mean[c] = s / HW;
  }
  for (int j = 0; j < sq; ++j) {
    double s = b1[j];
    for (int c = 0; c < C; ++c) s += double(w1[size_t(j) * C + c]) * mean[c];
    hid[j] = s / (1 + std::exp(-s));
  }
  for (int c = 0; c < C; ++c) {
    double s = b2[c];
    for (int j = 0; j < sq; ++j) s += double(w2[size_t(c) * sq + j]) * hid[j];
    out[c] = 1 / (1 + std::exp(-s));
  }
  return out;
}

// Group-wise difference volume: V(g,d,y,x) = mean_{c in g}(FL(c,y,x) - FR(c,y,x-d)) for x >= d, 0
// otherwise, times att(g,y,x) when att is given. FL, FR {C,h,w}, att {G,h,w} -> {G,D,h,w}.
inline RefVec diff_volume_ref(const InVec& fl, const InVec& fr, const InVec* att, int C, int G, int D, int h, int w) {
  const int cpg = C / G;
  RefVec out(size_t(G) * D * h * w, 0.0);
  for (int g = 0; g < G; ++g)
    for (int d = 0; d < D; ++d)
      for (int y = 0; y < h; ++y)
        for (int x = d; x < w; ++x) {
          double s = 0;
          for (int c = g * cpg; c < (g + 1) * cpg; ++c)
            s += double(fl[idx3(c, y, x, h, w)]) - double(fr[idx3(c, y, x - d, h, w)]);
          s /= cpg;
          if (att) s *= (*att)[idx3(g, y, x, h, w)];
          out[idx4(g, d, y, x, D, h, w)] = s;
        }
  return out;
}

// align_corners=True: output index `dst` of `n_out` samples reads source coordinate
// dst * (n_in - 1) / (n_out - 1) (0 for a single output), computed in double, between the taps i0 and
// i1 with weights l0 and l1.
struct Tap {
  int i0, i1;
  double l0, l1;
};
inline Tap align_corners_tap(int dst, int n_in, int n_out) {
  const double src = n_out > 1 ? double(dst) * (n_in - 1) / (n_out - 1) : 0.0;
  Tap t;
  t.i0 = std::min(int(std::floor(src)), n_in - 1);
  t.i1 = std::min(t.i0 + 1, n_in - 1);
  t.l1 = src - t.i0;
  t.l0 = 1 - t.l1;
  return t;
}

// Bilinear align_corners value at (y, x) of the H x W upsampling of channel c of in {C,h,w}.
inline double bilinear_ref(const InVec& in, int c, int h, int w, int y, int x, int H, int W) {
  const Tap ty = align_corners_tap(y, h, H), tx = align_corners_tap(x, w, W);
  auto at = [&](int yy, int xx) { return double(in[idx3(c, yy, xx, h, w)]); };
  const double top = tx.l0 * at(ty.i0, tx.i0) + tx.l1 * at(ty.i0, tx.i1);
  const double bot = tx.l0 * at(ty.i1, tx.i0) + tx.l1 * at(ty.i1, tx.i1);
  return ty.l0 * top + ty.l1 * bot;
}

// upsample_bilinear (align_corners): {C,h,w} -> {C,H,W}.
inline RefVec upsample_bilinear_ref(const InVec& in, int C, int h, int w, int H, int W) {
  RefVec out(size_t(C) * H * W);
  for (int c = 0; c < C; ++c)
    for (int y = 0; y < H; ++y)
      for (int x = 0; x < W; ++x) out[idx3(c, y, x, H, W)] = bilinear_ref(in, c, h, w, y, x, H, W);
  return out;
}

// depth_regression: Z(y,x) = sum_c softmax_c(up(F))(c,y,x) * c/(C-1), up = bilinear align_corners
// {C,h,w} -> {H,W}; the softmax subtracts the maximum first.
inline RefVec depth_regression_ref(const InVec& f, int C, int h, int w, int H, int W) {
  RefVec out(size_t(H) * W), v(C);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      double m = -1e300;
      for (int c = 0; c < C; ++c) m = std::max(m, v[c] = bilinear_ref(f, c, h, w, y, x, H, W));
      double den = 0, num = 0;
      for (int c = 0; c < C; ++c) {
        const double e = std::exp(v[c] - m);
        den += e;
        num += e * c / (C - 1);
      }
      out[size_t(y) * W + x] = num / den;
    }
  return out;
}

// ---------------------------------------------------------------- 3D ops

// upsample_trilinear (align_corners): {C,d,h,w} -> {C,D,H,W}.
inline RefVec upsample_trilinear_ref(const InVec& in, int C, int d, int h, int w, int D, int H, int W) {
  RefVec out(size_t(C) * D * H * W);
  for (int c = 0; c < C; ++c)
    for (int z = 0; z < D; ++z) {
      const Tap tz = align_corners_tap(z, d, D);
      for (int y = 0; y < H; ++y) {
        const Tap ty = align_corners_tap(y, h, H);
        for (int x = 0; x < W; ++x) {
          const Tap tx = align_corners_tap(x, w, W);
          double s = 0;
          const int zs[2] = {tz.i0, tz.i1}, ys[2] = {ty.i0, ty.i1}, xs[2] = {tx.i0, tx.i1};
          const double lz[2] = {tz.l0, tz.l1}, ly[2] = {ty.l0, ty.l1}, lx[2] = {tx.l0, tx.l1};
          for (int a = 0; a < 2; ++a)
            for (int b = 0; b < 2; ++b)
              for (int e = 0; e < 2; ++e) s += lz[a] * ly[b] * lx[e] * in[idx4(c, zs[a], ys[b], xs[e], d, h, w)];
          out[idx4(c, z, y, x, D, H, W)] = s;
        }
      }
    }
  return out;
}

// disparity_regression: logits {1,d,h,w} -> trilinear (align_corners) {maxdisp,H,W} -> softmax over
// the disparities (maximum subtracted first) -> prob {maxdisp,H,W}, disp{H,W} = sum_k k * P(k).
inline void disparity_regression_ref(const InVec& logits, int d, int h, int w, int maxdisp, int H, int W, RefVec& disp,
                                     RefVec& prob) {
  const auto up = upsample_trilinear_ref(logits, 1, d, h, w, maxdisp, H, W);
  disp.assign(size_t(H) * W, 0.0);
  prob.assign(size_t(maxdisp) * H * W, 0.0);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      double mx = -1e300;
      for (int k = 0; k < maxdisp; ++k) mx = std::max(mx, up[idx3(k, y, x, H, W)]);
      double sum = 0;
      for (int k = 0; k < maxdisp; ++k) sum += std::exp(up[idx3(k, y, x, H, W)] - mx);
      double ds = 0;
      for (int k = 0; k < maxdisp; ++k) {
        const double p = std::exp(up[idx3(k, y, x, H, W)] - mx) / sum;
        prob[idx3(k, y, x, H, W)] = p;
        ds += k * p;
      }
      disp[size_t(y) * W + x] = ds;
    }
}

// Confidence of the regression: at each pixel, the sum of prob(k) over the integers k in [0, maxdisp)
// with |k - disp(y,x)| <= 2 (disp: the disparity the window is centred on, e.g. the device's own).
template <class DispVec>
inline RefVec confidence_ref(const RefVec& prob, const DispVec& disp, int maxdisp, int H, int W) {
  RefVec c(size_t(H) * W, 0.0);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      const double dh = disp[size_t(y) * W + x];
      for (int k = 0; k < maxdisp; ++k)
        if (std::abs(k - dh) <= 2.0) c[size_t(y) * W + x] += prob[idx3(k, y, x, H, W)];
    }
  return c;
}

// softmax_d_multiply: out(c,d,y,x) = in(c,d,y,x) * softmax_d(att)(d,y,x); in {C,D,H,W}, att {1,D,H,W}.
inline RefVec softmax_d_multiply_ref(const InVec& in, const InVec& att, int C, int D, int H, int W) {
  RefVec out(in.size());
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) {
      double mx = -1e300, sum = 0;
      for (int d = 0; d < D; ++d) mx = std::max(mx, double(att[idx3(d, y, x, H, W)]));
      for (int d = 0; d < D; ++d) sum += std::exp(att[idx3(d, y, x, H, W)] - mx);
      for (int c = 0; c < C; ++c)
        for (int d = 0; d < D; ++d)
          out[idx4(c, d, y, x, D, H, W)] = in[idx4(c, d, y, x, D, H, W)] * std::exp(att[idx3(d, y, x, H, W)] - mx) / sum;
    }
  return out;
}

// Windowed attention (docs/design.md, "Windowed attention"), following the original code's steps
// literally: zero-pad H and W to multiples of 4, a padded-flag image built the way the original code
// builds it (every token flagged when only one pad is non-zero, so the mask vanishes), 4x4x4 windows
// of tokens in (d, h, w) order with w fastest, the qkv Linear [3C][C], per head (16 heads of C/16)
// softmax(q k^T * hd^-0.5 + mask) v with -1000 between tokens of different flags, window reverse,
// crop, final1x1 [C][C]. `mode` forces the mask on (flags: the padded tokens) or off, for tests that
// check the original decision matters. {C,D,H,W} -> {C,D,H,W}.
enum class MaskMode { Original, ForceMask, ForceNoMask };
inline RefVec attention_ref(const InVec& in, int C, int D, int H, int W, const InVec& qkv_w, const InVec& qkv_b,
                            const InVec& final_w, const InVec& final_b, MaskMode mode = MaskMode::Original) {
  const int heads_n = 16, hd = C / heads_n;
  const int Hp = (H + 3) / 4 * 4, Wp = (W + 3) / 4 * 4;
  const int pad_b = Hp - H, pad_r = Wp - W;
  // Padded-flag image of the original code.
  std::vector<int> flag(size_t(Hp) * Wp, 0);
  bool use_mask = false;
  if (pad_b > 0 || pad_r > 0) {
    for (int y = 0; y < Hp; ++y)
      for (int x = 0; x < Wp; ++x) {
        int f;
        if (pad_b > 0 && pad_r > 0)
          f = (y >= Hp - pad_b || x >= Wp - pad_r) ? 1 : 0;
        else
          f = 1;  // one pad only: the original marks every token as padded
        flag[size_t(y) * Wp + x] = f;
      }
    use_mask = true;
  }
  if (mode == MaskMode::ForceMask) {
    for (int y = 0; y < Hp; ++y)
      for (int x = 0; x < Wp; ++x) flag[size_t(y) * Wp + x] = (y >= H || x >= W) ? 1 : 0;
    use_mask = true;
  }
  if (mode == MaskMode::ForceNoMask) use_mask = false;

  auto xin = [&](int c, int d, int y, int x) -> double {
    return (y < H && x < W) ? double(in[idx4(c, d, y, x, D, H, W)]) : 0.0;
  };
  const double scale = std::pow(double(hd), -0.5);
  RefVec heads(size_t(C) * D * Hp * Wp, 0.0);  // attention output before final1x1, padded grid
  for (int wd = 0; wd < D / 4; ++wd)
    for (int wh = 0; wh < Hp / 4; ++wh)
      for (int ww = 0; ww < Wp / 4; ++ww) {
        // the window's 64 tokens, (d, h, w) order with w fastest
        int tz[64], ty[64], tx[64];
        for (int i = 0; i < 64; ++i) {
          tz[i] = wd * 4 + i / 16;
          ty[i] = wh * 4 + (i / 4) % 4;
          tx[i] = ww * 4 + i % 4;
        }
        // qkv for the window: [64][3C]
        RefVec qkv(size_t(64) * 3 * C);
        for (int i = 0; i < 64; ++i)
          for (int o = 0; o < 3 * C; ++o) {
            double s = qkv_b[o];
            for (int c = 0; c < C; ++c) s += double(qkv_w[size_t(o) * C + c]) * xin(c, tz[i], ty[i], tx[i]);
            qkv[size_t(i) * 3 * C + o] = s;
          }
        for (int h = 0; h < heads_n; ++h)
          for (int i = 0; i < 64; ++i) {
            double logit[64], mx = -1e300;
            for (int j = 0; j < 64; ++j) {
              double dot = 0;
              for (int e = 0; e < hd; ++e)
                dot += qkv[size_t(i) * 3 * C + 0 * C + h * hd + e] * qkv[size_t(j) * 3 * C + 1 * C + h * hd + e];
              double l = dot * scale;
              if (use_mask && flag[size_t(ty[i]) * Wp + tx[i]] != flag[size_t(ty[j]) * Wp + tx[j]]) l += -1000.0;
              logit[j] = l;
              mx = std::max(mx, l);
            }
            double sum = 0;
            for (int j = 0; j < 64; ++j) sum += (logit[j] = std::exp(logit[j] - mx));
            for (int e = 0; e < hd; ++e) {
              double acc = 0;
              for (int j = 0; j < 64; ++j) acc += logit[j] / sum * qkv[size_t(j) * 3 * C + 2 * C + h * hd + e];
              heads[idx4(h * hd + e, tz[i], ty[i], tx[i], D, Hp, Wp)] = acc;
            }
          }
      }
  // crop, then final1x1
  RefVec out(size_t(C) * D * H * W);
  for (int co = 0; co < C; ++co)
    for (int d = 0; d < D; ++d)
      for (int y = 0; y < H; ++y)
        for (int x = 0; x < W; ++x) {
          double s = final_b[co];
          for (int c = 0; c < C; ++c) s += double(final_w[size_t(co) * C + c]) * heads[idx4(c, d, y, x, D, Hp, Wp)];
          out[idx4(co, d, y, x, D, H, W)] = s;
        }
  return out;
}

}  // namespace dvt
