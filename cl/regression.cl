// Trilinear upsampling (align_corners=True) and the fused disparity regression.
// Source coordinates follow PyTorch: src = scale * dst with scale = (in - 1) / (out - 1) in float
// (0 when out == 1), i0 = floor(src), i1 = min(i0 + 1, in - 1), weights l1 = src - i0, l0 = 1 - l1.
// -DDV_HALF=1: the low-resolution input (in, logits) is stored as half (common.cl); outputs stay float.
#include "common.cl"

// Source sample i0 of destination coordinate dst at scale s (PyTorch's, above), the next one *i1
// (clamped to n - 1) and its weight *l1. For a run that is a window of a larger frame (a tile of
// tiled inference), dst and s are the frame's (dst counted from the frame's origin, s from the
// frame's sizes) and o is the window's first source sample: the weights are the frame's own, bit for
// bit, and the samples are clamped to the window's [0, n - 1] (only a window's margin, which tiled
// inference discards, reaches past it). A whole-frame run passes o = 0.
static inline __attribute__((always_inline)) int src_sample(float s, int dst, int o, int n, int* i1, float* l1) {
  const float f = s * (float)dst;
  const int g = (int)f;
  *l1 = f - (float)g;
  const int i0 = clamp(g - o, 0, n - 1);
  *i1 = i0 + (i0 < n - 1 ? 1 : 0);
  return i0;
}

// Bilinear value of plane p from its elements at offsets o00 (row y0, column x0), o01 (y0, x1),
// o10 (y1, x0) and o11 (y1, x1) with the row weights ly0, ly1 and column weights lx0, lx1.
static inline __attribute__((always_inline)) float bilerp(__global const DV_T* p, int o00, int o01, int o10, int o11,
                                                       float ly0, float ly1, float lx0, float lx1) {
  return ly0 * (lx0 * DV_LD(p, o00) + lx1 * DV_LD(p, o01)) + ly1 * (lx0 * DV_LD(p, o10) + lx1 * DV_LD(p, o11));
}

// {C,d,h,w} -> {C,D,H,W}. Global range {W, H, C*D}.
__kernel void upsample_trilinear(__global const DV_T* restrict in, __global float* restrict out, int C, int d,
                                 int h, int w, int D, int H, int W, float sz, float sy, float sx) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
  const int cz = get_global_id(2);
  if (x >= W || y >= H || cz >= C * D) return;
  const int c = cz / D;
  const int z = cz - c * D;
  int z1, y1, x1;
  float lz1, ly1, lx1;
  const int z0 = src_sample(sz, z, 0, d, &z1, &lz1), y0 = src_sample(sy, y, 0, h, &y1, &ly1);
  const int x0 = src_sample(sx, x, 0, w, &x1, &lx1);
  const float lz0 = 1.0f - lz1, ly0 = 1.0f - ly1, lx0 = 1.0f - lx1;
  __global const DV_T* p0 = in + (c * d + z0) * h * w;
  __global const DV_T* p1 = in + (c * d + z1) * h * w;
  const int o00 = y0 * w + x0, o01 = y0 * w + x1, o10 = y1 * w + x0, o11 = y1 * w + x1;
  const float a = bilerp(p0, o00, o01, o10, o11, ly0, ly1, lx0, lx1);
  const float b = bilerp(p1, o00, o01, o10, o11, ly0, ly1, lx0, lx1);
  out[(cz * H + y) * W + x] = lz0 * a + lz1 * b;
}

// Fused regression: logits {1,DL,h,w} -> trilinear (align_corners) to {maxdisp,H,W} on the fly ->
// softmax over disparity (max-subtracted) -> disp(y,x) = sum_d d * P(d); prob {maxdisp,H,W} when
// write_prob; conf {H,W} when write_conf: the probability mass of the integer planes d with
// |d - disp| <= 2 (at most 5 planes, recomputed from the interpolated logits of the pixel's lane). Each work-item computes XV consecutive pixels of a row as the lanes of one vector
// (the disparity interpolation is the same for all of them, so the exponentials vectorize).
// The output is the window [oy, oy + H) x [ox, ox + W) of a frame whose scales are sy, sx and whose
// source samples start at (so_y, so_x) (src_sample; 0s and the run's own scales for a whole frame).
// Global range {ceil(W/XV), H}. Options: -DDL=<low-res planes> -DXV=1|4|8, -DSTREAM=1 (GPUs, XV 1:
// the planes recomputed per pass instead of kept in a per-pixel array; below).
#ifndef STREAM
#define STREAM 0
#endif
#if STREAM && XV != 1
#error "STREAM needs XV 1"
#endif
#ifndef DL
#define DL 48
#endif
#ifndef XV
#define XV 8
#endif
#if XV == 1
#define RVEC float
#define RLOAD(i, p) ((p)[i])
#define RSTORE(v, i, p) ((p)[i] = (v))
#elif XV == 4
#define RVEC float4
#define RLOAD vload4
#define RSTORE vstore4
#elif XV == 8
#define RVEC float8
#define RLOAD vload8
#define RSTORE vstore8
#else
#error "XV must be 1, 4 or 8"
#endif

__kernel void disparity_regression(__global const DV_T* restrict logits, __global float* restrict disp,
                                   __global float* restrict prob, int h, int w, int maxdisp, int H, int W,
                                   float sz, float sy, float sx, int write_prob, __global float* restrict conf,
                                   int write_conf, int oy, int ox, int so_y, int so_x) {
  const int xb = get_global_id(0) * XV;
  const int y = get_global_id(1);
  if (xb >= W || y >= H) return;
  int y1;
  float ly1;
  const int y0 = src_sample(sy, y + oy, so_y, h, &y1, &ly1);
  const float ly0 = 1.0f - ly1;
#if STREAM
  // GPUs (XV 1): no per-pixel array of the DL plane values (indexed by the computed plane z0, GPU
  // compilers put it in a stack frame or scratch: tools/gpu/compile_matrix.py). Each pass walks the
  // disparities in order and keeps the two planes d falls between, recomputing a plane's bilinear
  // value from the logits when d moves past it (each plane once per pass; every work-item of a
  // launch is at the same d, so the refill branch does not diverge).
  int x1;
  float lx1;
  const int x0 = src_sample(sx, xb + ox, so_x, w, &x1, &lx1);
  const float lx0 = 1.0f - lx1;
  const int hw = h * w, o00 = y0 * w + x0, o01 = y0 * w + x1, o10 = y1 * w + x0, o11 = y1 * w + x1;
#define BVAL(k, i) bilerp(logits + (k) * hw, o00, o01, o10, o11, ly0, ly1, lx0, lx1)
#define PASS_BEGIN \
  int zc = -2;     \
  float v0 = 0.0f, v1 = 0.0f;
#define VAL(dd, out_v)                                   \
  {                                                      \
    int z1;                                              \
    float lz1;                                           \
    const int z0 = src_sample(sz, (dd), 0, DL, &z1, &lz1);  \
    if (z0 != zc) {                                      \
      v0 = z0 == zc + 1 ? v1 : BVAL(z0, 0);              \
      v1 = BVAL(z1, 0);                                  \
      zc = z0;                                           \
    }                                                    \
    out_v = (1.0f - lz1) * v0 + lz1 * v1;                \
  }
#else
  // Bilinear value of every low-resolution plane at the XV pixels: b[k*XV + lane].
  float b[DL * XV];
  for (int i = 0; i < XV; ++i) {
    const int x = min(xb + i, W - 1);  // lanes past the row end repeat the last pixel (not written)
    int x1;
    float lx1;
    const int x0 = src_sample(sx, x + ox, so_x, w, &x1, &lx1);
    const float lx0 = 1.0f - lx1;
    for (int k = 0; k < DL; ++k)
      b[k * XV + i] =
          bilerp(logits + k * h * w, y0 * w + x0, y0 * w + x1, y1 * w + x0, y1 * w + x1, ly0, ly1, lx0, lx1);
  }
#define BVAL(k, i) b[(k) * XV + (i)]
#define PASS_BEGIN
#define VAL(dd, out_v)                                                  \
  {                                                                     \
    int z1;                                                             \
    float lz1;                                                          \
    const int z0 = src_sample(sz, (dd), 0, DL, &z1, &lz1);                 \
    out_v = (1.0f - lz1) * RLOAD(z0, b) + lz1 * RLOAD(z1, b);           \
  }
#endif
  RVEC m = (RVEC)(-INFINITY);
  {
    PASS_BEGIN
    for (int d = 0; d < maxdisp; ++d) {
      RVEC v;
      VAL(d, v)
      m = fmax(m, v);
    }
  }
  RVEC sum = (RVEC)(0.0f), wsum = (RVEC)(0.0f);
  {
    PASS_BEGIN
    for (int d = 0; d < maxdisp; ++d) {
      RVEC v;
      VAL(d, v)
      const RVEC e = exp(v - m);
      sum += e;
      wsum = fma((RVEC)((float)d), e, wsum);
    }
  }
  const int n = min(XV, W - xb);
  float r[XV];
  RSTORE(wsum / sum, 0, r);
  for (int i = 0; i < n; ++i) disp[y * W + xb + i] = r[i];
  if (write_conf) {
    float ms[XV], ss[XV];
    RSTORE(m, 0, ms);
    RSTORE(sum, 0, ss);
    for (int i = 0; i < n; ++i) {
      const float dh = r[i];
      const int lo = max(0, (int)ceil(dh - 2.0f)), hi = min(maxdisp - 1, (int)floor(dh + 2.0f));
      float mass = 0.0f;
      for (int d = lo; d <= hi; ++d) {
        int z1;
        float lz1;
        const int z0 = src_sample(sz, d, 0, DL, &z1, &lz1);
        const float v = (1.0f - lz1) * BVAL(z0, i) + lz1 * BVAL(z1, i);
        mass += exp(v - ms[i]);
      }
      conf[y * W + xb + i] = min(1.0f, mass / ss[i]);
    }
  }
  if (!write_prob) return;
  const int plane = H * W;
  PASS_BEGIN
  for (int d = 0; d < maxdisp; ++d) {
    RVEC v;
    VAL(d, v)
    RSTORE(exp(v - m) / sum, 0, r);
    for (int i = 0; i < n; ++i) prob[d * plane + y * W + xb + i] = r[i];
  }
}
