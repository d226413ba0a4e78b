// Dense KxK 2D convolution (src/ops/conv2d.cpp): out = act(conv(in * scale) + bias + residual),
// options and layouts in conv2d_common.cl. Two variants of the one kernel, by -DCHV: the pixel-vector
// one (default; VW x XV pixels x COUT_T channels, the GPU tile with VW 1) and the channel-vector one
// (-DCHV=1 -DXB=<pixels>, CPUs).

#include "common.cl"
#include "conv2d_common.cl"

#ifndef CHV
#define CHV 0
#endif
#if CHV
#if COUT_T != 8
#error "CHV needs COUT_T 8"
#endif
#ifndef XB
#define XB 8
#endif
static inline float8 act8(float8 v) { ACT_SWITCH(float8, v, ACT) }
// The SE factor of input channel ci (1 without HAS_SCALE).
static inline float channel_scale(__global const float* scale, int ci) {
#if HAS_SCALE
  return scale[ci];
#else
  return 1.0f;
#endif
}
#endif

// The pixel-vector variant. global = {ceil(Wo/TILE), Ho, ceil(Cout/COUT_T)}.
// Each work-item: COUT_T output channels x TILE pixels of one output row. With VW = 1 (GPUs) the
// (TILE-1)*STRIDE + K input values of a row that the tile's taps read are loaded once per input row
// into registers and shared by the K taps along x (adjacent work-items read adjacent pixels); with
// vectors (VW 4/8) each tap kx reloads its (unaligned, L1-resident) vectors instead, cheaper on CPUs
// than shifting vectors across lanes.
//
// The channel-vector variant (-DCHV=1; CPUs, the default there). global = {ceil(Wo/XB), Ho,
// ceil(Cout/8)}. Each work-item: the 8 output channels of one weight block (one float8: the block's 8
// weights of a tap are contiguous) x XB consecutive pixels of one output row. Per input row and tap
// kx it loads one weight vector and uses it for all XB pixels (XB FMAs of 8 lanes), broadcasting each
// input value: a weight is loaded once per XB outputs (not once per output as with -DVW=8, whose 8
// broadcast weights serve one input vector), and the row's (XB-1)*STRIDE + K input values are each
// read by up to K taps from L1. Bias and activation are applied on the channel vectors; the store
// transposes through a private array (outputs are NCHW). Needs COUT_T = 8.
__kernel void conv2d_dense(__global const float* restrict in, __global const float* restrict wt,
                           __global const float* restrict bias, __global const float* restrict res,
                           __global const float* restrict scale, __global float* restrict out, int Cin, int H,
                           int W, int Cout, int Ho, int Wo) {
#if CHV
  const int gx = get_global_id(0), oy = get_global_id(1), cb = get_global_id(2);
  const int x0 = gx * XB;
  if (x0 >= Wo || oy >= Ho || cb * 8 >= Cout) return;
  const int ix0 = x0 * STRIDE - PAD;
  const bool interior = ix0 >= 0 && ix0 + (XB - 1) * STRIDE + K <= W;

  float8 acc[XB];
#pragma unroll
  for (int x = 0; x < XB; ++x) acc[x] = (float8)(0.0f);

  const int iy0 = oy * STRIDE - PAD;
  const int ky0 = max(0, -iy0), ky1 = min(K, H - iy0);
  __global const float* wblk = wt + (size_t)cb * Cin * K * K * 8;
  // The K taps along x of one input row r (at the tile's first input column) with the row's weights
  // wrow, all inside the image.
#define CHV_ROW(r, wrow)                                                                             \
  _Pragma("unroll") for (int kx = 0; kx < K; ++kx) {                                                \
    const float8 w = vload8(kx, (wrow)) * s;                                                        \
    _Pragma("unroll") for (int x = 0; x < XB; ++x) acc[x] = fma((float8)((r)[x * STRIDE + kx]), w, acc[x]); \
  }
#if K <= 7
  // The whole K x K window inside the image (most tiles): the rows unrolled too (PoCL, AMD EPYC:
  // 32->32 k7 62 -> 73, k5 49 -> 64 GFLOP/CPU-s; k9, 81 taps, slows down 2.5x unrolled, so not there).
  if (interior && ky0 == 0 && ky1 == K) {
    for (int ci = 0; ci < Cin; ++ci) {
      const float s = channel_scale(scale, ci);
      __global const float* r0 = in + (ci * H + iy0) * W + ix0;
      __global const float* wci = wblk + (size_t)ci * K * K * 8;
#pragma unroll
      for (int ky = 0; ky < K; ++ky) CHV_ROW(r0 + ky * W, wci + ky * K * 8)
    }
  } else
#endif
  for (int ci = 0; ci < Cin; ++ci) {
    const float s = channel_scale(scale, ci);
    __global const float* wci = wblk + (size_t)ci * K * K * 8;
    for (int ky = ky0; ky < ky1; ++ky) {
      __global const float* row = in + (ci * H + iy0 + ky) * W;
      __global const float* wrow = wci + ky * K * 8;
      if (interior) {
        CHV_ROW(row + ix0, wrow)
      } else {
        for (int kx = 0; kx < K; ++kx) {
          const float8 w = vload8(kx, wrow) * s;
#pragma unroll
          for (int x = 0; x < XB; ++x) {
            const int ix = ix0 + x * STRIDE + kx;
            const float v = row[clamp(ix, 0, W - 1)];
            acc[x] = fma((float8)((ix >= 0 && ix < W) ? v : 0.0f), w, acc[x]);
          }
        }
      }
    }
  }

  const float8 b = vload8(cb, bias);  // padded to a multiple of 8
  float a[XB * 8];
#pragma unroll
  for (int x = 0; x < XB; ++x) {
#if HAS_RESIDUAL
    vstore8(acc[x] + b, x, a);  // the residual is added per element below, before the activation
#else
    vstore8(act8(acc[x] + b), x, a);
#endif
  }
  const int n = min(XB, Wo - x0);
  for (int o = 0; o < 8; ++o) {
    const int co = cb * 8 + o;
    if (co >= Cout) break;
    const size_t off = ((size_t)co * Ho + oy) * Wo + x0;
#pragma unroll
    for (int x = 0; x < XB; ++x)
      if (x < n) {
#if HAS_RESIDUAL
        out[off + x] = apply_act(a[x * 8 + o] + res[off + x], ACT);
#else
        out[off + x] = a[x * 8 + o];
#endif
      }
  }
#else
  const int gx = get_global_id(0), oy = get_global_id(1), cb = get_global_id(2);
  const int x0 = gx * TILE;
  if (x0 >= Wo || oy >= Ho || cb * COUT_T >= Cout) return;
  const int ix0 = x0 * STRIDE - PAD;
  // Fast path: every input column the tile touches, including the stride-2 vector over-read
  // (VLOADS reads 2*VW floats for stride 2), lies inside the row.
  const int last_read = ix0 + (TILE - 1) * STRIDE + (K - 1) + (STRIDE - 1);
  const bool interior = ix0 >= 0 && last_read < W && x0 + TILE <= Wo;

  vec_t acc[COUT_T][XV];
#pragma unroll
  for (int o = 0; o < COUT_T; ++o)
#pragma unroll
    for (int j = 0; j < XV; ++j) acc[o][j] = (vec_t)(0.0f);

  const int iy0 = oy * STRIDE - PAD;
  const int ky0 = max(0, -iy0), ky1 = min(K, H - iy0);
  __global const float* wblk = wt + (size_t)cb * Cin * K * K * COUT_T;
  const int total = Cin * H * W;
  for (int ci = 0; ci < Cin; ++ci) {
#if HAS_SCALE
    const float s = scale[ci];
#endif
    __global const float* wci = wblk + (size_t)ci * K * K * COUT_T;
    for (int ky = ky0; ky < ky1; ++ky) {
      const int rowoff = (ci * H + iy0 + ky) * W;
      __global const float* row = in + rowoff;
      __global const float* wrow = wci + ky * K * COUT_T;
#if VW == 1
      // The row segment once, zero outside [0, W); then the K taps from registers.
      float rv[(XV - 1) * STRIDE + K];
      if (interior) {
#pragma unroll
        for (int i = 0; i < (XV - 1) * STRIDE + K; ++i) rv[i] = row[ix0 + i];
      } else {
#pragma unroll
        for (int i = 0; i < (XV - 1) * STRIDE + K; ++i) {
          const int ix = ix0 + i;
          const float t = row[clamp(ix, 0, W - 1)];
          rv[i] = (ix >= 0 && ix < W) ? t : 0.0f;
        }
      }
#if HAS_SCALE
#pragma unroll
      for (int i = 0; i < (XV - 1) * STRIDE + K; ++i) rv[i] *= s;
#endif
#pragma unroll
      for (int kx = 0; kx < K; ++kx) {
        vec_t v[XV];
#pragma unroll
        for (int j = 0; j < XV; ++j) v[j] = rv[j * STRIDE + kx];
        FMA_TILE(acc, wrow + kx * COUT_T, v)
      }
#else
      if (interior) {
#pragma unroll
        for (int kx = 0; kx < K; ++kx) {
          vec_t v[XV];
#pragma unroll
          for (int j = 0; j < XV; ++j) {
            v[j] = VLOADS(row + ix0 + j * VW * STRIDE + kx);
#if HAS_SCALE
            v[j] *= s;
#endif
          }
          FMA_TILE(acc, wrow + kx * COUT_T, v)
        }
      } else {
        for (int kx = 0; kx < K; ++kx) {
          vec_t v[XV];
#pragma unroll
          for (int j = 0; j < XV; ++j) {
            const int ix = ix0 + j * VW * STRIDE + kx;
            v[j] = load_masked(row, ix, W, rowoff + ix, total);
#if HAS_SCALE
            v[j] *= s;
#endif
          }
          FMA_TILE(acc, wrow + kx * COUT_T, v)
        }
      }
#endif
    }
  }

  const int n = min(TILE, Wo - x0);
#pragma unroll
  for (int o = 0; o < COUT_T; ++o) {
    const int co = cb * COUT_T + o;
    if (co < Cout) {
      const size_t off = ((size_t)co * Ho + oy) * Wo + x0;
      epilogue(acc[o], bias[co], res + off, out + off, n);
    }
  }
#endif
}
