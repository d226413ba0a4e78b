// ConvTranspose3d, kernel 3, stride 2, padding 1, output_padding 1: {Cin,D,H,W} -> {Cout,2D,2H,2W},
// computed as a gather (deterministic, no atomics). Along each axis, output o receives input
// i = (o + 1 - t) / 2 through tap t when (o + 1 - t) is even and 0 <= i < n: an even o only
// through t = 1 (i = o/2), an odd o through t = 2 (i = (o-1)/2) and t = 0 (i = (o+1)/2).
//   out = act(deconv(in) + bias [+ residual])
//
// Parity classes. The 8 output parity classes (oz, oy, ox mod 2) are each a dense convolution of the
// input with 1 x 1 x 1 to 2 x 2 x 2 of the taps, so nothing is computed for a tap that does not
// apply. One work-item computes COB output channels x XB (even) consecutive output x positions of one
// output row (oz, oy), i.e. both x classes of XB/2 input positions; the row fixes the z and y
// classes: its (z tap, y tap) pairs, 1, 2 or 4 of them (fewer at the far border, where the t = 0 tap
// would read past the input), are worked out once per work-item, and the loop over the input channels
// is a separate, fully unrolled copy for each pair count (and for the row's last x tile, which masks
// the x position past the input): no per-tap branches, and all work-items of a row (of a work-group on
// GPUs: its x axis is the row) take the same copy. Each pair reads the XB/2 + 1 input positions m0 ..
// m0 + XB/2 (m0 = x0/2) of one input row and the three x taps of its weights: even outputs take tap 1,
// odd outputs taps 2 and 0, so every input value is used by up to three FMAs of COB channels and
// every weight vector by XB/2.
//
// A whole tile (XB a multiple of 4, all positions inside the row) is stored per channel in float4
// chunks (store_tile_channels, full); the row's last tile by conv3d_common.cl's store_tile.
//
// Weights are laid out at upload as [cout/COB][tz*3 + ty][cin][tx][COB] (from PyTorch's
// [cin][cout][3][3][3]): a work-item streams each of its pairs' weights contiguously over cin.
//
// Options: -DCOB=4|8|16 -DXB=<even tile width> -DDV_HALF=0|1 (input, weights, residual, output as half)
// Global range: {ceil(Wo/XB), ceil(cout/COB), Do*Ho} (the rows in parity-class order, see below).

#ifndef COB
#define COB 8
#endif
#ifndef XB
#define XB 4
#endif
#if XB % 2 != 0
#error "XB must be even"
#endif
#define XH (XB / 2)

#if COB == 1
#error "COB must be 4, 8 or 16"
#endif
#include "common.cl"
#include "conv3d_common.cl"

// The taps of output coordinate o along an axis of input size n: count (1 or 2), and for each its tap
// index t and input coordinate i. The t = 0 tap of the last odd output reads i = n: left out.
static inline int axis_taps(int o, int n, int* t0, int* i0, int* t1, int* i1) {
  *i0 = o >> 1;
  *i1 = *i0 + 1;
  *t1 = 0;
  if (!(o & 1)) {
    *t0 = 1;
    return 1;
  }
  *t0 = 2;
  return (*i1 < n) ? 2 : 1;
}

// Lane p (0..3) of v, by selects (no memory).
static inline int pick4(const int4 v, int p) { return select(select(v.s0, v.s1, p == 1), select(v.s2, v.s3, p == 3), p >= 2); }

// acc += the contributions of the NP (z tap, y tap) pairs over all Cin input channels. in0: input
// position m0 of channel 0; lane p of ioff / woff: the pair's input row and weight offsets (picked
// by pick4 with selects: an array indexed by the rolled loop's p is placed in memory by GPU compilers,
// a 16-32 B stack frame on NVIDIA and Intel, tools/gpu/compile_matrix.py). INSIDE: all
// XH + 1 input positions exist (else those from W - m0 on read as zero). Always inlined with constant
// NP and INSIDE, so every copy is fully unrolled. No restrict (see store_tile in conv3d_common.cl).
static inline __attribute__((always_inline)) void deconv_pairs(VEC* acc, __global const DV_T* in0, __global const DV_T* w0p,
                                                        const int4 ioff, const int4 woff, int Cin, int cstride,
                                                        int nvalid, const int NP, const bool INSIDE) {
  for (int ci = 0; ci < Cin; ++ci) {
    __global const DV_T* inc = in0 + ci * cstride;
    __global const DV_T* wc = w0p + ci * (3 * COB);
    // Not unrolled: four unrolled pairs interleave and spill the accumulators on AVX2.
#pragma unroll 1
    for (int p = 0; p < NP; ++p) {
      __global const DV_T* row = inc + pick4(ioff, p);
      float v[XH + 1];
#pragma unroll
      for (int i = 0; i <= XH; ++i) {
        if (INSIDE) {
          v[i] = DV_LD(row, i);
        } else {
          const float t = DV_LD(row, min(i, nvalid - 1));
          v[i] = (i < nvalid) ? t : 0.0f;
        }
      }
      __global const DV_T* wr = wc + pick4(woff, p);
      const VEC w1 = WVLOAD(1, wr);
#pragma unroll
      for (int j = 0; j < XH; ++j) acc[2 * j] = fma((VEC)(v[j]), w1, acc[2 * j]);
      const VEC w2 = WVLOAD(2, wr);
#pragma unroll
      for (int j = 0; j < XH; ++j) acc[2 * j + 1] = fma((VEC)(v[j]), w2, acc[2 * j + 1]);
      const VEC wz = WVLOAD(0, wr);
#pragma unroll
      for (int j = 0; j < XH; ++j) acc[2 * j + 1] = fma((VEC)(v[j + 1]), wz, acc[2 * j + 1]);
    }
  }
}

// deconv_pairs for np = 1, 2 or 4 pairs, each a copy with its constant NP (INSIDE a literal at each
// call, so four copies in all).
static inline __attribute__((always_inline)) void deconv_np(VEC* acc, __global const DV_T* in0,
                                                     __global const DV_T* w0p, const int4 ioff, const int4 woff,
                                                     int Cin, int cstride, int nvalid, int np, const bool INSIDE) {
  if (np == 1)
    deconv_pairs(acc, in0, w0p, ioff, woff, Cin, cstride, nvalid, 1, INSIDE);
  else if (np == 2)
    deconv_pairs(acc, in0, w0p, ioff, woff, Cin, cstride, nvalid, 2, INSIDE);
  else
    deconv_pairs(acc, in0, w0p, ioff, woff, Cin, cstride, nvalid, 4, INSIDE);
}

__kernel void deconv3d(__global const DV_T* restrict in, __global const DV_T* restrict w,
                       __global const float* restrict bias, __global const DV_T* res, __global DV_T* out,
                       int Cin, int D, int H, int W, int Cout, int act, int has_res) {
  const int Do = 2 * D, Ho = 2 * H, Wo = 2 * W;
  // Rows in parity-class order: the D*H rows of class (pz, py) = (0, 0) first, then (0, 1), (1, 0),
  // (1, 1); within a class (mz, my) row-major, oz = 2 mz + pz, oy = 2 my + py. Neighbouring rows (one
  // GPU work-group, consecutive CPU work-groups) then share their taps, pair count and weights.
  const int x0 = get_global_id(0) * XB, cb = get_global_id(1), r = get_global_id(2);
  if (x0 >= Wo || cb * COB >= Cout || r >= Do * Ho) return;
  const int cls = r / (D * H), rm = r - cls * (D * H);
  const int mz = rm / H;
  const int oz = 2 * mz + (cls >> 1), oy = 2 * (rm - mz * H) + (cls & 1);
  const int m0 = x0 / 2;

  VEC acc[XB];
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) acc[xx] = (VEC)(0.0f);

  int tz[2] = {0, 0}, iz[2] = {0, 0}, ty[2] = {0, 0}, iy[2] = {0, 0};
  const int nz = axis_taps(oz, D, &tz[0], &iz[0], &tz[1], &iz[1]);
  const int ny = axis_taps(oy, H, &ty[0], &iy[0], &ty[1], &iy[1]);
  // The pairs, z tap outer: p = a * ny + b (lanes past nz * ny unused).
  const int wpair = Cin * 3 * COB;  // one (tz, ty) block of the weights
#define PAIR_IN(a, b) ((iz[a] * H + iy[b]) * W)
#define PAIR_W(a, b) ((tz[a] * 3 + ty[b]) * wpair)
  const int4 ioff = (int4)(PAIR_IN(0, 0), ny == 2 ? PAIR_IN(0, 1) : PAIR_IN(1, 0), PAIR_IN(1, 0), PAIR_IN(1, 1));
  const int4 woff = (int4)(PAIR_W(0, 0), ny == 2 ? PAIR_W(0, 1) : PAIR_W(1, 0), PAIR_W(1, 0), PAIR_W(1, 1));
#undef PAIR_IN
#undef PAIR_W
  const int np = nz * ny;
  const int nvalid = W - m0;  // input positions of this tile that exist (>= 1)
  __global const DV_T* in0 = in + m0;
  __global const DV_T* wb = w + cb * (9 * wpair);
  const int cstride = D * H * W;
  if (nvalid > XH)
    deconv_np(acc, in0, wb, ioff, woff, Cin, cstride, nvalid, np, true);
  else
    deconv_np(acc, in0, wb, ioff, woff, Cin, cstride, nvalid, np, false);

#if XB % 4 == 0
  if (x0 + XB <= Wo) {
    store_tile_channels(acc, bias, res, out, cb, Cout, Do, Ho, Wo, oz, oy, x0, 1, true, act, has_res);
    return;
  }
#endif
  store_tile(acc, bias, res, out, cb, Cout, Do, Ho, Wo, oz, oy, x0, act, has_res);
}
