// 2D convolution kernels (float32, NCHW, batch 1, padding (K-1)/2).
//
// Build options (all optional, defaults below):
//   -DK=<kernel size>  -DSTRIDE=<1|2>
//   -DVW=<1|4|8>       pixels per vector (explicit SIMD; 1 = scalar, for GPUs)
//   -DXV=<n>           vectors per work-item along x (register tile: VW*XV pixels)
//   -DCOUT_T=<n>       output channels per work-item (register tile), dense / pointwise only
//   -DACT=<0..4>       activation: 0 none, 1 ReLU, 2 LeakyReLU(0.01), 3 SiLU, 4 sigmoid
//   -DHAS_RESIDUAL=1   out = act(conv + bias + residual)
//   -DHAS_SCALE=1      the input is multiplied per input channel by scale[ci] (SE, fused)
//   -DPART=<0|1|2|3>   kernels compiled: 0 dense, 1 pointwise, 2 im2col + bias_act, 3 depthwise
//   -DCHV=1 -DXB=<n>   dense only (CPUs): the channel-vector variant, see conv2d_dense below
//
// Every kernel computes out = act(conv(in * scale) + bias + residual).
// Work-items whose register tile lies entirely inside the image take a fast path without bounds
// checks; the others (borders, the right-hand tail) check every element. Global sizes may be rounded
// up by the runtime: every kernel guards its range.
//
// Dense weight layout (conv2d_dense, conv2d_pointwise): [ceil(Cout/COUT_T)][Cin][K][K][COUT_T], zero
// padded in the last block, so the COUT_T weights of one tap are contiguous and uniform over the
// work-items of a work-group. Depthwise layout: [C][K][K] (PyTorch's). Bias: Cout floats (padded to a
// multiple of COUT_T for the dense kernels).

#ifndef K
#define K 3
#endif
#ifndef STRIDE
#define STRIDE 1
#endif
#ifndef VW
#define VW 8
#endif
#ifndef XV
#define XV 2
#endif
#ifndef COUT_T
#define COUT_T 4
#endif
#ifndef ACT
#define ACT 0
#endif
#ifndef HAS_RESIDUAL
#define HAS_RESIDUAL 0
#endif
#ifndef HAS_SCALE
#define HAS_SCALE 0
#endif

#define PAD ((K - 1) / 2)
#define TILE (VW * XV)

#if STRIDE != 1 && STRIDE != 2
#error "STRIDE must be 1 or 2"
#endif

// The dense kernels' parameters (both variants below; global {tiles along x, Ho, channel blocks}).
#define CONV2D_DENSE_PARAMS                                                                     \
  __global const float* restrict in, __global const float* restrict wt,                         \
      __global const float* restrict bias, __global const float* restrict res,                  \
      __global const float* restrict scale, __global float* restrict out, int Cin, int H, int W, \
      int Cout, int Ho, int Wo

#if VW == 1
typedef float vec_t;
#define VLOAD(p) (*(p))
#define VSTORE(v, p) (*(p) = (v))
#define VLOADS(p) (*(p))
#elif VW == 4
typedef float4 vec_t;
#define VLOAD(p) vload4(0, (p))
#define VSTORE(v, p) vstore4((v), 0, (p))
#if STRIDE == 1
#define VLOADS(p) vload4(0, (p))
#else
#define VLOADS(p) (vload8(0, (p)).even)
#endif
#elif VW == 8
typedef float8 vec_t;
#define VLOAD(p) vload8(0, (p))
#define VSTORE(v, p) vstore8((v), 0, (p))
#if STRIDE == 1
#define VLOADS(p) vload8(0, (p))
#else
#define VLOADS(p) (vload16(0, (p)).even)
#endif
#else
#error "VW must be 1, 4 or 8"
#endif

// ---- activations (common.cl; ACT is a build option, so the switch folds away) ----
#include "common.cl"

static inline vec_t actv(vec_t v) { ACT_SWITCH(vec_t, v, ACT) }

// VW pixels of one input row, starting at input column ix (step STRIDE), zero outside [0, W).
// `row` points at column 0 of that row; `off` is the element offset of column ix from the start of
// the tensor, `total` its element count. When the whole vector read lies inside the tensor (only the
// first and last rows of the tensor can fail this), it is one vector load whose lanes outside the
// row are zeroed with a select; otherwise the lanes are read one by one.
#if VW == 1
static inline float load_masked(__global const float* row, int ix, int W, int off, int total) {
  return (ix >= 0 && ix < W) ? row[ix] : 0.0f;
}
#else
#if VW == 4
typedef int4 ivec_t;
#define IOTA ((int4)(0, 1, 2, 3))
#else
typedef int8 ivec_t;
#define IOTA ((int8)(0, 1, 2, 3, 4, 5, 6, 7))
#endif
static inline vec_t load_masked(__global const float* row, int ix, int W, int off, int total) {
  const ivec_t col = (ivec_t)(ix) + IOTA * STRIDE;
  const ivec_t inside = (col >= (ivec_t)(0)) & (col < (ivec_t)(W));
  if (off >= 0 && off + VW * STRIDE <= total) return select((vec_t)(0.0f), VLOADS(row + ix), inside);
  float t[VW];
#pragma unroll
  for (int j = 0; j < VW; ++j) {
    const int c = ix + j * STRIDE;
    t[j] = (c >= 0 && c < W) ? row[c] : 0.0f;
  }
#if VW == 4
  return vload4(0, t);
#else
  return vload8(0, t);
#endif
}
#endif

// VW values at p[0..VW-1], only those with index < n (others 0).
static inline vec_t load_tail(__global const float* p, int n) {
  float t[VW];
#pragma unroll
  for (int j = 0; j < VW; ++j) t[j] = j < n ? p[j] : 0.0f;
#if VW == 1
  return t[0];
#elif VW == 4
  return vload4(0, t);
#else
  return vload8(0, t);
#endif
}

static inline void store_tail(vec_t v, __global float* p, int n) {
  float t[VW];
#if VW == 1
  t[0] = v;
#elif VW == 4
  vstore4(v, 0, t);
#else
  vstore8(v, 0, t);
#endif
#pragma unroll
  for (int j = 0; j < VW; ++j)
    if (j < n) p[j] = t[j];
}

// Adds bias (+ residual), applies the activation and stores XV vectors of one output row at x0.
// `n` = number of valid pixels from x0 (>= TILE on the fast path).
static inline void epilogue(vec_t* acc, float b, __global const float* res, __global float* out, int n) {
#pragma unroll
  for (int j = 0; j < XV; ++j) {
    vec_t v = acc[j] + b;
    const int rem = n - j * VW;
    if (rem >= VW) {
#if HAS_RESIDUAL
      v += VLOAD(res + j * VW);
#endif
      VSTORE(actv(v), out + j * VW);
    } else if (rem > 0) {
#if HAS_RESIDUAL
      v += load_tail(res + j * VW, rem);
#endif
      store_tail(actv(v), out + j * VW, rem);
    }
  }
}

// Which kernels this build contains (a build compiles only what it needs, to keep first-run compile
// times short): -DPART=0 dense (default), 1 pointwise, 2 im2col + bias_act (CLBlast path), 3 depthwise.
#ifndef PART
#define PART 0
#endif

// acc[o][j] += w[o] * v[j] for the COUT_T output channels o of one tap (their weights w[0..COUT_T-1])
// and the XV input vectors v[j] (the dense and pointwise kernels' register tile).
#define FMA_TILE(acc, w, v)                                                                     \
  _Pragma("unroll") for (int o = 0; o < COUT_T; ++o) {                                          \
    const float wo = (w)[o];                                                                    \
    _Pragma("unroll") for (int j = 0; j < XV; ++j) acc[o][j] = fma((vec_t)(wo), v[j], acc[o][j]); \
  }

#ifndef CHV
#define CHV 0
#endif
#if PART == 0 && CHV
// ---------------------------------------------------------------------------------------------
// Dense KxK convolution, channel-vector variant (CPUs, the default there). global = {ceil(Wo/XB), Ho,
// ceil(Cout/8)}. Each work-item: the 8 output channels of one weight block (one float8: the block's 8
// weights of a tap are contiguous) x XB consecutive pixels of one output row. Per input row and tap
// kx it loads one weight vector and uses it for all XB pixels (XB FMAs of 8 lanes), broadcasting each
// input value: a weight is loaded once per XB outputs (not once per output as with -DVW=8, whose 8
// broadcast weights serve one input vector), and the row's (XB-1)*STRIDE + K input values are each
// read by up to K taps from L1. Bias and activation are applied on the channel vectors; the store
// transposes through a private array (outputs are NCHW). Needs COUT_T = 8.
#if COUT_T != 8
#error "CHV needs COUT_T 8"
#endif
#ifndef XB
#define XB 8
#endif
static inline float8 act8(float8 v) { ACT_SWITCH(float8, v, ACT) }

__kernel void conv2d_dense(CONV2D_DENSE_PARAMS) {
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
#if HAS_SCALE
      const float s = scale[ci];
#else
      const float s = 1.0f;
#endif
      __global const float* r0 = in + (ci * H + iy0) * W + ix0;
      __global const float* wci = wblk + (size_t)ci * K * K * 8;
#pragma unroll
      for (int ky = 0; ky < K; ++ky) CHV_ROW(r0 + ky * W, wci + ky * K * 8)
    }
  } else
#endif
  for (int ci = 0; ci < Cin; ++ci) {
#if HAS_SCALE
    const float s = scale[ci];
#else
    const float s = 1.0f;
#endif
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
}

#elif PART == 0
// ---------------------------------------------------------------------------------------------
// Dense KxK convolution. global = {ceil(Wo/TILE), Ho, ceil(Cout/COUT_T)}.
// Each work-item: COUT_T output channels x TILE pixels of one output row. With VW = 1 (GPUs) the
// (TILE-1)*STRIDE + K input values of a row that the tile's taps read are loaded once per input row
// into registers and shared by the K taps along x (adjacent work-items read adjacent pixels); with
// vectors (VW 4/8) each tap kx reloads its (unaligned, L1-resident) vectors instead, cheaper on CPUs
// than shifting vectors across lanes.
__kernel void conv2d_dense(CONV2D_DENSE_PARAMS) {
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
}

#endif  // PART == 0

#if PART == 1
#ifndef PACKED
#define PACKED 0
#endif
// ---------------------------------------------------------------------------------------------
// 1x1 convolution, stride 1: a GEMM out[Cout][P] = W[Cout][Cin] x in[Cin][P] over the flattened
// pixels P = H*W. global = {ceil(P/TILE), ceil(Cout/COUT_T)}.
// -DPACKED=1 (CPUs): `in` is the input repacked by pack_pixels into [ceil(P/TILE)][Cin][TILE] (zero
// padded, in_scale already applied), so that each work-item streams one contiguous block: with the
// plain layout, the Cin rows of a work-item's pixel strip lie P floats apart and, for P a multiple of
// 1024 (e.g. 32x64), all fall into the same few cache sets (measured 2.7x slower on PoCL).
// -DPACKED=0 (GPUs): `in` is the tensor itself, adjacent work-items read adjacent pixels.
__kernel void conv2d_pointwise(__global const float* restrict in, __global const float* restrict wt,
                               __global const float* restrict bias, __global const float* restrict res,
                               __global const float* restrict scale, __global float* restrict out, int Cin,
                               int P, int Cout) {
  const int gp = get_global_id(0), cb = get_global_id(1);
  const int p0 = gp * TILE;
  if (p0 >= P || cb * COUT_T >= Cout) return;

  vec_t acc[COUT_T][XV];
#pragma unroll
  for (int o = 0; o < COUT_T; ++o)
#pragma unroll
    for (int j = 0; j < XV; ++j) acc[o][j] = (vec_t)(0.0f);

  __global const float* wblk = wt + (size_t)cb * Cin * COUT_T;
  const int n = min(TILE, P - p0);
#if PACKED
  __global const float* blk = in + (size_t)gp * Cin * TILE;
  for (int ci = 0; ci < Cin; ++ci) {
    vec_t v[XV];
#pragma unroll
    for (int j = 0; j < XV; ++j) v[j] = VLOAD(blk + ci * TILE + j * VW);
    FMA_TILE(acc, wblk + ci * COUT_T, v)
  }
#else
  if (n == TILE) {
    for (int ci = 0; ci < Cin; ++ci) {
      __global const float* src = in + (size_t)ci * P + p0;
      vec_t v[XV];
#pragma unroll
      for (int j = 0; j < XV; ++j) {
        v[j] = VLOAD(src + j * VW);
#if HAS_SCALE
        v[j] *= scale[ci];
#endif
      }
      FMA_TILE(acc, wblk + ci * COUT_T, v)
    }
  } else {
    for (int ci = 0; ci < Cin; ++ci) {
      __global const float* src = in + (size_t)ci * P + p0;
      vec_t v[XV];
#pragma unroll
      for (int j = 0; j < XV; ++j) {
        v[j] = load_tail(src + j * VW, n - j * VW);
#if HAS_SCALE
        v[j] *= scale[ci];
#endif
      }
      FMA_TILE(acc, wblk + ci * COUT_T, v)
    }
  }
#endif

#pragma unroll
  for (int o = 0; o < COUT_T; ++o) {
    const int co = cb * COUT_T + o;
    if (co < Cout) {
      const size_t off = (size_t)co * P + p0;
      epilogue(acc[o], bias[co], res + off, out + off, n);
    }
  }
}

// Repacks in[Cin][P] into packed[ceil(P/TILE)][Cin][TILE] (zero beyond P), times scale[ci] with
// HAS_SCALE. global = {ceil(P/TILE)*TILE, Cin}.
__kernel void pack_pixels(__global const float* restrict in, __global const float* restrict scale,
                          __global float* restrict packed, int Cin, int P) {
  const int q = get_global_id(0), ci = get_global_id(1);
  const int ntiles = (P + TILE - 1) / TILE;
  if (q >= ntiles * TILE || ci >= Cin) return;
  float v = 0.0f;
  if (q < P) {
    v = in[(size_t)ci * P + q];
#if HAS_SCALE
    v *= scale[ci];
#endif
  }
  packed[((size_t)(q / TILE) * Cin + ci) * TILE + q % TILE] = v;
}
#endif  // PART == 1

#if PART == 3
// ---------------------------------------------------------------------------------------------
// Depthwise KxK convolution (groups == C). global = {ceil(Wo/TILE), Ho, C}.
__kernel void conv2d_depthwise(__global const float* restrict in, __global const float* restrict wt,
                               __global const float* restrict bias, __global const float* restrict res,
                               __global const float* restrict scale, __global float* restrict out, int C,
                               int H, int W, int Ho, int Wo) {
  const int gx = get_global_id(0), oy = get_global_id(1), c = get_global_id(2);
  const int x0 = gx * TILE;
  if (x0 >= Wo || oy >= Ho || c >= C) return;
  const int ix0 = x0 * STRIDE - PAD;
  const int last_read = ix0 + (TILE - 1) * STRIDE + (K - 1) + (STRIDE - 1);
  const bool interior = ix0 >= 0 && last_read < W && x0 + TILE <= Wo;

  vec_t acc[XV];
#pragma unroll
  for (int j = 0; j < XV; ++j) acc[j] = (vec_t)(0.0f);

  const int iy0 = oy * STRIDE - PAD;
  const int ky0 = max(0, -iy0), ky1 = min(K, H - iy0);
  const int total = C * H * W;
  __global const float* wc = wt + (size_t)c * K * K;
#if HAS_SCALE
  const float s = scale[c];
#define DW_WEIGHT(i) (wc[i] * s)  // the SE scale of the channel folded into its taps
#else
#define DW_WEIGHT(i) (wc[i])
#endif
  for (int ky = ky0; ky < ky1; ++ky) {
    const int rowoff = (c * H + iy0 + ky) * W;
    __global const float* row = in + rowoff;
    if (interior) {
#pragma unroll
      for (int kx = 0; kx < K; ++kx) {
        const float w = DW_WEIGHT(ky * K + kx);
#pragma unroll
        for (int j = 0; j < XV; ++j) acc[j] = fma((vec_t)(w), VLOADS(row + ix0 + j * VW * STRIDE + kx), acc[j]);
      }
    } else {
      for (int kx = 0; kx < K; ++kx) {
        const float w = DW_WEIGHT(ky * K + kx);
#pragma unroll
        for (int j = 0; j < XV; ++j) {
          const int ix = ix0 + j * VW * STRIDE + kx;
          acc[j] = fma((vec_t)(w), load_masked(row, ix, W, rowoff + ix, total), acc[j]);
        }
      }
    }
  }
  const size_t off = ((size_t)c * Ho + oy) * Wo + x0;
  epilogue(acc, bias[c], res + off, out + off, min(TILE, Wo - x0));
}

#endif  // PART == 3

#if PART == 2
// ---------------------------------------------------------------------------------------------
// im2col for the CLBlast path, for the n output pixels q0..q0+n-1 (flattened y*Wo+x):
// col[(ci*K + ky)*K + kx][q - q0] = in(ci, y*S + ky - PAD, x*S + kx - PAD) * scale[ci], 0 outside.
// global = {n, Cin*K*K}.
__kernel void im2col(__global const float* restrict in, __global const float* restrict scale,
                     __global float* restrict col, int Cin, int H, int W, int Wo, int q0, int n) {
  const int i = get_global_id(0), r = get_global_id(1);
  if (i >= n || r >= Cin * K * K) return;
  const int kx = r % K, ky = (r / K) % K, ci = r / (K * K);
  const int q = q0 + i;
  const int oy = q / Wo, ox = q % Wo;
  const int iy = oy * STRIDE + ky - PAD, ix = ox * STRIDE + kx - PAD;
  float v = 0.0f;
  if (iy >= 0 && iy < H && ix >= 0 && ix < W) {
    v = in[((size_t)ci * H + iy) * W + ix];
#if HAS_SCALE
    v *= scale[ci];
#endif
  }
  col[(size_t)r * n + i] = v;
}

// In-place epilogue for the CLBlast path: out = act(out + bias[c] + residual). global = {P, C}.
__kernel void bias_act(__global float* restrict out, __global const float* restrict bias,
                       __global const float* restrict res, int P, int C) {
  const int p = get_global_id(0), c = get_global_id(1);
  if (p >= P || c >= C) return;
  const size_t i = (size_t)c * P + p;
  float v = out[i] + bias[c];
#if HAS_RESIDUAL
  v += res[i];
#endif
  out[i] = apply_act(v, ACT);
}
#endif  // PART == 2
