// ConvTranspose3d, kernel 3, stride 2, padding 1, output_padding 1: {Cin,D,H,W} -> {Cout,2D,2H,2W},
// computed as a gather (deterministic, no atomics). Along each axis, output o receives input
// i = (o + 1 - t) / 2 through tap t when (o + 1 - t) is even and 0 <= i < n: an even o only
// through t = 1 (i = o/2), an odd o through t = 0 (i = (o+1)/2) and t = 2 (i = (o-1)/2).
//   out = act(deconv(in) + bias [+ residual])
// Each work-item computes COB output channels x XB (even) consecutive output x positions starting
// at an even x, which read the XB/2 + 1 input positions m0 .. m0 + XB/2 (m0 = x0/2).
// Weights are laid out at upload as [cout/COB][cin][3][3][3][COB] from PyTorch's [cin][cout][3][3][3].
//
// Options: -DCOB=4|8|16 -DXB=<even tile width> -DDV_HALF=0|1 (input, weights, residual, output as half)
// Global range: {ceil(Wo/XB), cout/COB, Do*Ho}.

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

__kernel void deconv3d(__global const DV_T* restrict in, __global const DV_T* restrict w,
                       __global const float* restrict bias, __global const DV_T* res, __global DV_T* out,
                       int Cin, int D, int H, int W, int Cout, int act, int has_res) {
  const int Do = 2 * D, Ho = 2 * H, Wo = 2 * W;
  int x0, cb, oz, oy;
  if (!output_tile(Cout, Do, Ho, Wo, &x0, &cb, &oz, &oy)) return;
  const int m0 = x0 / 2;

  VEC acc[XB];
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) acc[xx] = (VEC)(0.0f);

  // Taps along z and y: an even output has one (t = 1), an odd one two (t = 0 and t = 2).
  const int nz = (oz & 1) ? 2 : 1;
  const int ny = (oy & 1) ? 2 : 1;
  const bool x_inside = m0 + XH < W;  // all XH + 1 input positions exist
  const int plane = H * W;
  __global const DV_T* wb = w + cb * (Cin * 27 * COB);

  for (int ci = 0; ci < Cin; ++ci) {
    __global const DV_T* inc = in + ci * (D * plane) + m0;
    __global const DV_T* wc = wb + ci * (27 * COB);
    for (int a = 0; a < nz; ++a) {
      const int tz = (oz & 1) ? 2 * a : 1;
      const int iz = (oz + 1 - tz) >> 1;
      if (iz >= D) continue;
      for (int b = 0; b < ny; ++b) {
        const int ty = (oy & 1) ? 2 * b : 1;
        const int iy = (oy + 1 - ty) >> 1;
        if (iy >= H) continue;
        __global const DV_T* row = inc + iz * plane + iy * W;
        float v[XH + 1];
        if (x_inside) {
#pragma unroll
          for (int i = 0; i <= XH; ++i) v[i] = DV_LD(row, i);
        } else {
#pragma unroll
          for (int i = 0; i <= XH; ++i) {
            const float t = DV_LD(row, min(i, W - 1 - m0));
            v[i] = (m0 + i < W) ? t : 0.0f;
          }
        }
        __global const DV_T* wr = wc + (tz * 3 + ty) * (3 * COB);
        const VEC w0 = WVLOAD(0, wr);
        const VEC w1 = WVLOAD(1, wr);
        const VEC w2 = WVLOAD(2, wr);
#pragma unroll
        for (int j = 0; j < XH; ++j) {
          acc[2 * j] = fma((VEC)(v[j]), w1, acc[2 * j]);
          acc[2 * j + 1] = fma((VEC)(v[j + 1]), w0, acc[2 * j + 1]);
          acc[2 * j + 1] = fma((VEC)(v[j]), w2, acc[2 * j + 1]);
        }
      }
    }
  }

  store_tile(acc, bias, res, out, cb, Cout, Do, Ho, Wo, oz, oy, x0, act, has_res);
}
