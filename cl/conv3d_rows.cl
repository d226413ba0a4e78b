// Direct 3D convolution, row mapping (the CPU default; src/ops/conv3d.cpp): each work-item computes
// COB consecutive output channels (one OpenCL vector) x XB consecutive output x positions of one
// output row (oz, oy).
//   out = act(conv3d(in) + bias [+ residual]) (residual when has_res), padding (K-1)/2, stride STRIDE.
// Weights are laid out at upload as [cout/COB][cin][K][K][K][COB] (output channels padded to a
// multiple of COB with zeros), so the inner loop reads one contiguous vector per tap.
// The output plane may be larger than the input's (Ho > H, Wo > W with K == 1): input positions
// outside the input read as zeros (used by the attention block to pad tokens).
//
// -DLINEAR=1 (docs/architecture.md, "Device limits of each kernel path"): the output tiles are
// indexed linearly over (row, x tile) (conv3d_common.cl) and the x borders are branch-free: the SPAN
// columns' clamped offsets and in-row masks are computed once per work-item and one copy of the
// inner loop serves every tile, so neighbouring work-items never take different paths.
// -DLINEAR=0 (CPUs): a tile inside the row reads its segment without masks (faster on PoCL), a tile
// at the row's ends takes a second copy of the loop.
// Options: -DK=1|3 -DSTRIDE=1|2 -DCOB=1|4|8|16 -DXB=<tile width> -DLINEAR=0|1 -DDV_HALF=0|1 (input,
// weights, residual and output stored as half, common.cl). The activation and the residual are
// runtime arguments (one uniform branch per output value): each program build costs PoCL about 1-2 s
// of CPU, so variants are kept to what changes the inner loop.
// Global range: {ceil(Wo/XB), cout/COB, Do*Ho} (LINEAR: {Do*Ho*ceil(Wo/XB), cout/COB, 1}); every
// work-item outside the output returns.

#include "common.cl"
#include "conv3d_common.cl"
#include "conv3d_direct_common.cl"

__kernel void conv3d(__global const DV_T* restrict in, __global const DV_T* restrict w,
                     __global const float* restrict bias, __global const DV_T* res,
                     __global DV_T* out, int Cin, int D, int H, int W, int Cout, int Do, int Ho,
                     int Wo, int act, int has_res) {
  int x0, cb, oz, oy;
  if (!output_tile(Cout, Do, Ho, Wo, &x0, &cb, &oz, &oy)) return;

  VEC acc[XB];
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) acc[xx] = (VEC)(0.0f);

  const int ix0 = x0 * STRIDE - PAD;
  const int iy0 = oy * STRIDE - PAD;
  const int iz0 = oz * STRIDE - PAD;
  const int plane = H * W;
  __global const DV_T* wb = w + cb * (Cin * KKK * COB);

#if LINEAR
  int xo[SPAN];
  bool xm[SPAN];
#pragma unroll
  for (int i = 0; i < SPAN; ++i) {
    xo[i] = clamp(ix0 + i, 0, W - 1);
    xm[i] = ix0 + i >= 0 && ix0 + i < W;
  }
  accum_window(acc, ROW_MASKED, in, wb, 0, 1, Cin, D, H, W, plane, iz0, iy0, 0, ix0, xo, xm);
#else
  if (ix0 >= 0 && ix0 + SPAN <= W) {
    accum_window(acc, ROW_INSIDE, in, wb, 0, 1, Cin, D, H, W, plane, iz0, iy0, ix0, ix0, 0, 0);
  } else {
    accum_window(acc, ROW_BORDER, in, wb, 0, 1, Cin, D, H, W, plane, iz0, iy0, 0, ix0, 0, 0);
  }
#endif

  store_tile(acc, bias, res, out, cb, Cout, Do, Ho, Wo, oz, oy, x0, act, has_res);
}
