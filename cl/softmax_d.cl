// out(c,d,y,x) = in(c,d,y,x) * softmax over d of att(0,d,y,x) (max-subtracted).
// in, out {C,D,H,W} (out may alias in); att {1,D,H,W}. Each work-item handles XV consecutive pixels
// of one row as vector lanes, for CG consecutive channels: it computes the softmax statistics of its
// pixels once (vectorized exponentials; no temporary buffer) and applies each plane's probabilities
// to its CG channels. Global range {ceil(W/XV), H, ceil(C/CG)}.
// Options: -DXV=1|4|8 -DCG=<channels per work-item> -DDV_HALF=0|1 (in, att and out stored as half,
// common.cl). CPUs take every channel in one work-item (CG = C: one exponential per plane and pixel
// instead of two per channel), GPUs one channel per work-item (C times the work-items).
#include "common.cl"
#ifndef XV
#define XV 8
#endif
#ifndef CG
#define CG 1
#endif
#if XV == 1
#define SVEC float
#define SLOAD(i, p) DV_LD(p, i)
#define SSTORE(v, i, p) DV_ST(p, i, v)
#elif XV == 4
#define SVEC float4
#define SLOAD DV_LDU4
#define SSTORE DV_STU4
#elif XV == 8
#define SVEC float8
#define SLOAD DV_LDU8
#define SSTORE DV_STU8
#else
#error "XV must be 1, 4 or 8"
#endif

__kernel void softmax_d_multiply(__global const DV_T* in, __global const DV_T* restrict att, __global DV_T* out,
                                 int C, int D, int H, int W) {
  const int x0 = get_global_id(0) * XV;
  const int y = get_global_id(1);
  const int c0 = get_global_id(2) * CG;
  if (x0 >= W || y >= H || c0 >= C) return;
  const int nc = min(CG, C - c0);
  const int plane = H * W;
  const int p = y * W + x0;
  __global const DV_T* a = att + p;
  __global const DV_T* src = in + c0 * D * plane + p;
  __global DV_T* dst = out + c0 * D * plane + p;
  if (x0 + XV <= W) {
    SVEC m = (SVEC)(-INFINITY);
    for (int d = 0; d < D; ++d) m = fmax(m, SLOAD(0, a + d * plane));
    SVEC sum = (SVEC)(0.0f);
    for (int d = 0; d < D; ++d) sum += exp(SLOAD(0, a + d * plane) - m);
    for (int d = 0; d < D; ++d) {
      const SVEC prob = exp(SLOAD(0, a + d * plane) - m) / sum;
      for (int c = 0; c < nc; ++c) {
        const int o = (c * D + d) * plane;
        SSTORE(SLOAD(0, src + o) * prob, 0, dst + o);
      }
    }
  } else {
    for (int i = 0; i < W - x0; ++i) {  // the row's last, partial group of pixels
      float m = -INFINITY;
      for (int d = 0; d < D; ++d) m = fmax(m, DV_LD(a, d * plane + i));
      float sum = 0.0f;
      for (int d = 0; d < D; ++d) sum += exp(DV_LD(a, d * plane + i) - m);
      for (int d = 0; d < D; ++d) {
        const float prob = exp(DV_LD(a, d * plane + i) - m) / sum;
        for (int c = 0; c < nc; ++c) {
          const int o = (c * D + d) * plane + i;
          DV_ST(dst, o, DV_LD(src, o) * prob);
        }
      }
    }
  }
}
