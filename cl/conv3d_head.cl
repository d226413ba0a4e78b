// conv3d_head: the direct 3D convolutions with one output channel (the 32 -> 1 classifier heads; the
// GPU and Intel CPU default, src/ops/conv3d.cpp) as a reduction over Cin x KKK:
//   out = act(conv3d(in) + bias [+ residual]), padding (K-1)/2, stride STRIDE.
// Work-group {LW, LC}: LW work-items along x (interleaved positions: work-item l holds x0g + l +
// xx*LW, xx < XB, as conv3d_interleaved.cl) times LC (a power of two) slices of the input channels
// (slice cz takes channels cz, cz + LC, ...). Each work-item sums its slice for its XB positions;
// the LC partial sums go to local memory and are added by a fixed-order tree (no atomics: the result
// is the same at every run). Weights: the plain [cin][KKK] layout (the packed one with COB 1).
// Global {Do*Ho*ceil(Wo/XT)*LW, LC, 1}.
// Options: -DK=1|3 -DSTRIDE=1|2 -DCOB=1 -DXB=<positions per work-item> -DLW -DLC -DDV_HALF=0|1.

#ifndef LW
#error "conv3d_head needs -DLW"
#endif

#include "common.cl"
#include "conv3d_common.cl"
#include "conv3d_direct_common.cl"

__kernel __attribute__((reqd_work_group_size(LW, LC, 1))) void conv3d_head(
    __global const DV_T* restrict in, __global const DV_T* restrict w, __global const float* restrict bias,
    __global const DV_T* res, __global DV_T* out, int Cin, int D, int H, int W, int Do, int Ho, int Wo, int act,
    int has_res) {
  IlTile t;
  il_tile(&t, Ho, Wo);
  const int l = t.l;
  const int plane = H * W;
  const int cz = get_local_id(1);
  const int xl = l * STRIDE;
  VEC acc[XB];  // float (COB 1)
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) acc[xx] = 0.0f;
  bool xm[XB * K];
  il_masks(xm, t.ixg, xl, W);
  il_window(acc, in, w, cz, LC, Cin, D, H, W, plane, t, xl, xm);
#if LC > 1
  __local float red[LC * XT];
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) red[cz * XT + xx * LW + l] = acc[xx];
  for (int s = LC / 2; s > 0; s >>= 1) {
    barrier(CLK_LOCAL_MEM_FENCE);
    if (cz < s) {
#pragma unroll
      for (int xx = 0; xx < XB; ++xx) red[cz * XT + xx * LW + l] += red[(cz + s) * XT + xx * LW + l];
    }
  }
  if (cz != 0) return;
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) acc[xx] = red[xx * LW + l];
#endif
  const float b = bias[0];
  const int o = t.oz * (Ho * Wo) + t.oy * Wo + t.x0g + l;
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) {
    if (t.x0g + l + xx * LW < Wo) {
      float r = acc[xx] + b;
      if (has_res) r += DV_LD(res, o + xx * LW);
      DV_ST(out, o + xx * LW, apply_act(r, act));
    }
  }
}
