// Direct 3D convolution, interleaved mapping (the coalesced GPU mapping; src/ops/conv3d.cpp):
//   out = act(conv3d(in) + bias [+ residual]) (residual when has_res), padding (K-1)/2, stride STRIDE,
// with the packed weights [cout/COB][cin][K][K][K][COB] of conv3d_rows.cl.
// A work-group of {LW, LC} work-items (fixed by reqd_work_group_size) owns XT = LW*XB consecutive
// output x positions of one output row and LC channel blocks of COB channels; work-item l (local id
// 0) holds positions x0g + l + xx*LW (xx < XB), so neighbouring work-items read and write neighbouring
// addresses (SIMD lanes on Intel's CPU runtime, a warp's coalesced sector on a GPU).
// Global range {Do*Ho*ceil(Wo/XT)*LW, cout/COB (a multiple of LC), 1}: no work-item lies outside a
// row, so every work-item of a group runs the same loop trip counts (the barriers of -DLSTAGE are
// reached by all); positions past Wo are masked at the store only.
// -DLSTAGE=1 (for devices with real local memory): the group stages the K*K input row segments (SEG
// columns each, zeros outside the volume) of CIC input channels at a time in local memory, so each
// input value is read from global memory once per group instead of K*XB*LC times. At stride 2 a
// staged row holds its even columns, then its odd ones (even/odd split): tap kx of position p reads
// column 2p + kx, i.e. index p + kx/2 of one half, consecutive across work-items.
// Options: -DK=1|3 -DSTRIDE=1|2 -DCOB=1|4|8|16 -DXB=<positions per work-item> -DLW -DLC
// [-DLSTAGE=1 -DCIC=<channels staged>] -DDV_HALF=0|1 (half storage, common.cl).

#ifndef LW
#error "conv3d_interleaved needs -DLW"
#endif
#ifndef LSTAGE
#define LSTAGE 0
#endif
#ifndef CIC
#define CIC 4
#endif

#include "common.cl"
#include "conv3d_common.cl"
#include "conv3d_direct_common.cl"

__kernel __attribute__((reqd_work_group_size(LW, LC, 1))) void conv3d(
    __global const DV_T* restrict in, __global const DV_T* restrict w, __global const float* restrict bias,
    __global const DV_T* res, __global DV_T* out, int Cin, int D, int H, int W, int Cout, int Do, int Ho, int Wo,
    int act, int has_res) {
  IlTile t;
  il_tile(&t, Ho, Wo);
  const int l = t.l;
  const int plane = H * W;
  const int cb = get_global_id(1);
  __global const DV_T* wb = w + cb * (Cin * KKK * COB);

  VEC acc[XB];
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) acc[xx] = (VEC)(0.0f);

#if LSTAGE
  __local float st[CIC * K * K * SEG];
  const int lid = get_local_id(1) * LW + l;
  for (int ci0 = 0; ci0 < Cin; ci0 += CIC) {
    barrier(CLK_LOCAL_MEM_FENCE);  // the previous chunk's reads are done
    for (int i = lid; i < CIC * K * K * SEG; i += LW * LC) {
      const int c = i / (K * K * SEG);
      const int r = i - c * (K * K * SEG);
      const int kzy = r / SEG;
      const int col = r - kzy * SEG;
      const int kz = kzy / K;
      const int iz = t.iz0 + kz, iy = t.iy0 + (kzy - kz * K), ix = t.ixg + col, ci = ci0 + c;
      float v = 0.0f;
      if (ci < Cin && iz >= 0 && iz < D && iy >= 0 && iy < H && ix >= 0 && ix < W)
        v = DV_LD(in, ci * (D * plane) + iz * plane + iy * W + ix);
#if STRIDE == 2
      // Even/odd split: the row's even columns first, then its odd ones, so that work-item l reads
      // local index l + ... for every tap (consecutive across the work-items: no bank conflicts).
      st[i - col + ((col & 1) ? SEGE + (col >> 1) : (col >> 1))] = v;
#else
      st[i] = v;
#endif
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    const int nc = min(CIC, Cin - ci0);
    for (int c = 0; c < nc; ++c) {
      __global const DV_T* wc = wb + (ci0 + c) * (KKK * COB);
#pragma unroll 1
      for (int kzy = 0; kzy < K * K; ++kzy) {
        __local const float* row = st + (c * (K * K) + kzy) * SEG + (STRIDE == 2 ? l : l * STRIDE);
        accum_taps(acc, IL_LOCAL, 0, in, 0, row, 0, wc + kzy * (K * COB));
      }
    }
  }
#else
  // The input row of (ci, iz, iy) starts at the uniform column ixg; this work-item's columns are
  // ixg + xl + j.
  const int xl = l * STRIDE;
  bool xm[XB * K];
  il_masks(xm, t.ixg, xl, W);
  il_window(acc, in, wb, 0, 1, Cin, D, H, W, plane, t, xl, xm);
#endif

  store_tile_channels(acc, bias, res, out, cb, Cout, Do, Ho, Wo, t.oz, t.oy, t.x0g + l, LW, false, act, has_res);
}
