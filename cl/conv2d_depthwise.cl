// Depthwise KxK convolution (groups == C; src/ops/conv2d.cpp): out = act(conv(in * scale) + bias +
// residual), options and layouts in conv2d_common.cl. global = {ceil(Wo/TILE), Ho, C}.

#include "common.cl"
#include "conv2d_common.cl"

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
