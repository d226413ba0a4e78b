// 1x1 convolution, stride 1 (src/ops/conv2d.cpp), and pack_pixels, the repacking of its input on
// CPUs: out = act(conv(in * scale) + bias + residual), options and layouts in conv2d_common.cl.

#ifndef PACKED
#define PACKED 0
#endif

#include "common.cl"
#include "conv2d_common.cl"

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
