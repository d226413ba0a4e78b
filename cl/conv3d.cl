// Direct 3D convolution, register-tiled: each work-item computes COB consecutive output channels
// (one OpenCL vector) x XB consecutive output x positions of one output row (oz, oy).
//   out = act(conv3d(in) + bias [+ residual]) (residual when has_res), padding (K-1)/2, stride STRIDE.
// Weights are laid out at upload as [cout/COB][cin][K][K][K][COB] (output channels padded to a
// multiple of COB with zeros), so the inner loop reads one contiguous vector per tap.
// The output plane may be larger than the input's (Ho > H, Wo > W with K == 1): input positions
// outside the input read as zeros (used by the attention block to pad tokens).
//
// -DLINEAR=1 (the GPU mapping; docs/architecture.md, "Device limits of each kernel path"): the output
// tiles are indexed linearly over (row, x tile) (conv3d_common.cl) and the x borders are branch-free:
// the SPAN columns' clamped offsets and in-row masks are computed once per work-item and one copy of
// the inner loop serves every tile, so neighbouring work-items never take different paths.
// -DLINEAR=0 (CPUs): a tile inside the row reads its segment without masks (faster on PoCL), a tile
// at the row's ends takes a second copy of the loop.
// Options: -DK=1|3 -DSTRIDE=1|2 -DCOB=1|4|8|16 -DXB=<tile width> -DLINEAR=0|1 -DDV_HALF=0|1 (conv3d only:
// input, weights, residual and output stored as half, common.cl; im2col3d / conv3d_bias_act are float only). The activation and the residual
// are runtime arguments (one uniform branch per output value): each program build costs PoCL about
// 1-2 s of CPU, so variants are kept to what changes the inner loop.
// One program holds one kind of kernel, so a build compiles only what its launch uses: -DIM2COL=1
// builds the CLBlast path's im2col3d and conv3d_bias_act only; -DHEAD=1 (with XINTERLEAVE) the
// 32 -> 1 head kernel only; otherwise the conv3d kernel of the chosen mapping.
// Global range: {ceil(Wo/XB), cout/COB, Do*Ho} (LINEAR: {Do*Ho*ceil(Wo/XB), cout/COB, 1}); every
// work-item outside the output returns.
//
// -DXINTERLEAVE=1 (the coalesced GPU mapping, issue 21 point 2; needs -DLW=<work-group width along x>
// and -DLC=<work-group extent along the channel blocks>, fixed by reqd_work_group_size): a work-group
// owns XT = LW*XB consecutive output x positions of one output row and LC channel blocks; work-item
// l (local id 0) holds positions x0g + l + xx*LW (xx < XB), so neighbouring work-items read and write
// neighbouring addresses (SIMD lanes on Intel's CPU runtime, a warp's coalesced sector on a GPU).
// Global range {Do*Ho*ceil(Wo/XT)*LW, cout/COB (a multiple of LC), 1}: no work-item lies outside
// a row, so every work-item of a group runs the same loop trip counts (the barriers of -DLSTAGE are
// reached by all); positions past Wo are masked at the store only.
// -DLSTAGE=1 (with XINTERLEAVE, for devices with real local memory): the group stages the K*K input
// row segments (SEG columns each, zeros outside the volume) of CIC input channels at a time in local
// memory, so each input value is read from global memory once per group instead of K*XB*LC times.
// At stride 2 a staged row holds its even columns, then its odd ones (even/odd split): tap kx of
// position p reads column 2p + kx, i.e. index p + kx/2 of one half, consecutive across work-items.
// Weights (float storage) come through aligned vector loads: a tap's COB channels start at a
// multiple of COB floats in the packed layout, so the (VEC*) cast is aligned.

#ifndef K
#define K 3
#endif
#ifndef STRIDE
#define STRIDE 1
#endif
#ifndef COB
#define COB 8
#endif
#ifndef XB
#define XB 8
#endif

#define PAD ((K - 1) / 2)
#define SPAN ((XB - 1) * STRIDE + K)
#define KKK (K * K * K)

#include "common.cl"
#include "conv3d_common.cl"

// Accumulates one input row segment (already in v[]) against the K taps along x of one (kz, ky).
#define ACCUM_ROW(v, wr)                                       \
  _Pragma("unroll") for (int kx = 0; kx < K; ++kx) {           \
    const VEC wv = WVLOAD(kx, (wr));                           \
    _Pragma("unroll") for (int xx = 0; xx < XB; ++xx) {        \
      acc[xx] = fma((VEC)(v[xx * STRIDE + kx]), wv, acc[xx]);  \
    }                                                          \
  }

// Accumulates the window of one output row segment: for every input channel and (kz, ky) inside the
// input, the row segment is loaded into v[SPAN] by LOAD_ROW(v, row), `row` pointing at column `col0`
// of input row (iz, iy), then ACCUM_ROW. Written once for the two ways of loading below.
// The K x K (kz, ky) loops are unrolled whole (the rows outside the volume become branches around
// their copy): the compiler then schedules the K*K*K taps of one input channel as one block. On the
// 2-core AMD EPYC (2026-12-23, 32 -> 32 full resolution) that took the row kernel from 80-86 to
// 114-136 GFLOP/s on PoCL and from 78 to 121-128 on Intel's runtime, stride 2 by 40-50 %
// (bench/RESULTS.md); IL_WINDOW below does the same.
#define ACCUM_WINDOW(col0, LOAD_ROW)                           \
  for (int ci = 0; ci < Cin; ++ci) {                           \
    __global const DV_T* inc = in + ci * (D * plane) + (col0); \
    __global const DV_T* wc = wb + ci * (KKK * COB);           \
    FOR_ROWS_IN(ROW_STEP, LOAD_ROW)                            \
  }
#define ROW_STEP(LOAD_ROW)                                  \
  __global const DV_T* row = inc + iz * plane + iy * W;     \
  float v[SPAN];                                            \
  LOAD_ROW(v, row)                                          \
  __global const DV_T* wr = wc + (kz * K + ky) * (K * COB); \
  ACCUM_ROW(v, wr)
// Every (kz, ky) of the window whose input row (iz = iz0 + kz, iy = iy0 + ky) lies inside the volume:
// STEP(ARG) (both kernels' window loops; STEP and ARG are macro names, expanded here).
#define FOR_ROWS_IN(STEP, ARG)                         \
  _Pragma("unroll") for (int kz = 0; kz < K; ++kz) {   \
    const int iz = iz0 + kz;                           \
    if (iz < 0 || iz >= D) continue;                   \
    _Pragma("unroll") for (int ky = 0; ky < K; ++ky) { \
      const int iy = iy0 + ky;                         \
      if (iy < 0 || iy >= H) continue;                 \
      STEP(ARG)                                        \
    }                                                  \
  }
// The segment lies inside the row (row points at column ix0): SPAN plain reads.
#define LOAD_INSIDE(v, row) _Pragma("unroll") for (int i = 0; i < SPAN; ++i) v[i] = DV_LD(row, i);
// It crosses the row's ends (row points at column 0): columns outside [0, W) read as zeros, through a
// clamped (always valid) read.
#define LOAD_BORDER(v, row)                          \
  _Pragma("unroll") for (int i = 0; i < SPAN; ++i) { \
    const int ix = ix0 + i;                          \
    const float t = DV_LD(row, clamp(ix, 0, W - 1)); \
    v[i] = (ix >= 0 && ix < W) ? t : 0.0f;           \
  }

// The same with the offsets and masks computed once (LINEAR): row points at column 0.
#define LOAD_MASKED(v, row) \
  _Pragma("unroll") for (int i = 0; i < SPAN; ++i) v[i] = xm[i] ? DV_LD(row, xo[i]) : 0.0f;

#ifndef XINTERLEAVE
#define XINTERLEAVE 0
#endif
#ifndef HEAD
#define HEAD 0
#endif
#ifndef IM2COL
#define IM2COL 0
#endif
#if IM2COL
// (the CLBlast path's kernels, at the end of the file)
#elif XINTERLEAVE
#ifndef LW
#error "-DXINTERLEAVE=1 needs -DLW"
#endif
#ifndef LC
#define LC 1
#endif
#ifndef LSTAGE
#define LSTAGE 0
#endif
#ifndef CIC
#define CIC 4
#endif
#define XT (LW * XB)                  // output x positions of one work-group
#define SEG ((XT - 1) * STRIDE + K)  // the input columns they read, per input row
#define SEGE ((SEG + 1) / 2)           // stride 2, staged: the even columns of a row come first
#if DV_HALF || COB == 1
#define WVLOAD_A(i, p) WVLOAD(i, p)
#else
#define WVLOAD_A(i, p) (((__global const VEC*)(p))[i])  // aligned: p is a multiple of COB floats
#endif

// Accumulates the K taps along x of one (kz, ky) for the XB interleaved positions; LDX(xx, kx) is the
// input value of tap kx of position xx.
#define ACCUM_IL(LDX, wr)                                             \
  _Pragma("unroll") for (int kx = 0; kx < K; ++kx) {                  \
    const VEC wv = WVLOAD_A(kx, (wr));                                \
    _Pragma("unroll") for (int xx = 0; xx < XB; ++xx) {               \
      acc[xx] = fma((VEC)(LDX(xx, kx)), wv, acc[xx]);                 \
    }                                                                 \
  }

// The input value of tap kx of position xx, the row's first column for this work-item at rb: plain,
// or through the in-row mask xm (the load itself conditional, so its address stays linear in l).
#define LDX_IN(xx, kx) DV_LD(in, rb + (xx) * LW * STRIDE + (kx))
#define LDX_MASKED(xx, kx) (xm[(xx) * K + (kx)] ? DV_LD(in, rb + (xx) * LW * STRIDE + (kx)) : 0.0f)

// The work-group's place (interleaved mapping; conv3d and conv3d_head): output row (oz, oy), its
// XT positions from x0g, input column ixg of segment index 0, first input row / plane iy0 / iz0.
#define IL_TILE()                          \
  const int nst = (Wo + XT - 1) / XT;      \
  const int l = get_local_id(0);           \
  const int grp = get_group_id(0);         \
  const int oyz = grp / nst;               \
  const int xs = grp - oyz * nst;          \
  const int oz = oyz / Ho;                 \
  const int oy = oyz - oz * Ho;            \
  const int x0g = xs * XT;                 \
  const int ixg = x0g * STRIDE - PAD;      \
  const int iy0 = oy * STRIDE - PAD;       \
  const int iz0 = oz * STRIDE - PAD;       \
  const int plane = H * W;
// The in-row masks of the XB x K columns this work-item reads (column ixg + xl + xx*LW*STRIDE + kx),
// computed once before the window loop (conv3d and conv3d_head).
#define IL_MASKS()                                                  \
  bool xm[XB * K];                                                  \
  _Pragma("unroll") for (int xx = 0; xx < XB; ++xx) {               \
    _Pragma("unroll") for (int kx = 0; kx < K; ++kx) {              \
      const int ix = ixg + xl + xx * LW * STRIDE + kx;              \
      xm[xx * K + kx] = ix >= 0 && ix < W;                          \
    }                                                               \
  }
// The window of the interleaved positions, input channels ci0, ci0 + cstep, ... (conv3d: all of them;
// conv3d_head: one slice); the input row of (ci, iz, iy) starts at rb (uniform across the group),
// the weights of channel ci at wb + ci * KKK * COB. Rows outside the volume are skipped (uniform).
#define IL_WINDOW(LDX, ci0, cstep)                   \
  for (int ci = (ci0); ci < Cin; ci += (cstep)) {    \
    __global const DV_T* wc = wb + ci * (KKK * COB); \
    FOR_ROWS_IN(IL_STEP, LDX)                        \
  }
#define IL_STEP(LDX)                                                  \
  const int rb = ci * (D * plane) + iz * plane + iy * W + ixg + xl; \
  ACCUM_IL(LDX, wc + (kz * K + ky) * (K * COB))
// A group whose SEG columns lie inside the row reads them without masks, the others through xm.
#define IL_WINDOW_ANY(ci0, cstep)             \
  if (ixg >= 0 && ixg + SEG <= W) {           \
    IL_WINDOW(LDX_IN, ci0, cstep)             \
  } else {                                    \
    IL_WINDOW(LDX_MASKED, ci0, cstep)         \
  }

#if !HEAD
__kernel __attribute__((reqd_work_group_size(LW, LC, 1))) void conv3d(
    __global const DV_T* restrict in, __global const DV_T* restrict w, __global const float* restrict bias,
    __global const DV_T* res, __global DV_T* out, int Cin, int D, int H, int W, int Cout, int Do, int Ho, int Wo,
    int act, int has_res) {
  IL_TILE()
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
      const int iz = iz0 + kz, iy = iy0 + (kzy - kz * K), ix = ixg + col, ci = ci0 + c;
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
      _Pragma("unroll 1") for (int kzy = 0; kzy < K * K; ++kzy) {
#if STRIDE == 2
        __local const float* row = st + (c * (K * K) + kzy) * SEG + l;
#define LDX_LOCAL(xx, kx) row[((kx) & 1) * SEGE + (xx) * LW + ((kx) >> 1)]
#else
        __local const float* row = st + (c * (K * K) + kzy) * SEG + l * STRIDE;
#define LDX_LOCAL(xx, kx) row[(xx) * LW * STRIDE + (kx)]
#endif
        ACCUM_IL(LDX_LOCAL, wc + kzy * (K * COB))
#undef LDX_LOCAL
      }
    }
  }
#else
  // The input row of (ci, iz, iy) starts at the uniform rb; this work-item's columns are rb + xl + j.
  // A group whose SEG columns lie inside the row (uniform across the group) reads them without masks;
  // the groups at a row's ends read through per-column masks, computed once, with the load itself
  // conditional (not clamped): either way the addresses stay linear in the local id, so a
  // SIMD-across-work-items compiler (Intel's CPU runtime) emits vector (masked) loads, not gathers.
  const int xl = l * STRIDE;
  IL_MASKS()
  IL_WINDOW_ANY(0, 1)
#endif

  store_tile_strided(acc, bias, res, out, cb, Cout, Do, Ho, Wo, oz, oy, x0g + l, LW, act, has_res);
}

#else  // HEAD
// conv3d_head: the Cout == 1 layers (the 32 -> 1 classifier heads; issue 21 point 3) as a reduction
// over Cin x KKK. Work-group {LW, LC}: LW work-items along x (interleaved positions, as above) times
// LC (a power of two) slices of the input channels (slice cz takes channels cz, cz + LC, ...).
// Each work-item sums its slice for its XB positions; the LC partial sums go to local memory and
// are added by a fixed-order tree (no atomics: the result is the same at every run). Weights:
// the plain [cin][KKK] layout (the packed one with COB 1). Global {Do*Ho*ceil(Wo/XT)*LW, LC, 1}.
__kernel __attribute__((reqd_work_group_size(LW, LC, 1))) void conv3d_head(
    __global const DV_T* restrict in, __global const DV_T* restrict w, __global const float* restrict bias,
    __global const DV_T* res, __global DV_T* out, int Cin, int D, int H, int W, int Do, int Ho, int Wo, int act,
    int has_res) {
  IL_TILE()
  const int cz = get_local_id(1);
  const int xl = l * STRIDE;
  __global const DV_T* wb = w;  // COB 1: the packed layout is the plain [cin][KKK] one
  VEC acc[XB];  // float (COB 1)
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) acc[xx] = 0.0f;
  IL_MASKS()
  IL_WINDOW_ANY(cz, LC)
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
  const int o = oz * (Ho * Wo) + oy * Wo + x0g + l;
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) {
    if (x0g + l + xx * LW < Wo) {
      float r = acc[xx] + b;
      if (has_res) r += DV_LD(res, o + xx * LW);
      DV_ST(out, o + xx * LW, apply_act(r, act));
    }
  }
}
#endif  // HEAD

#else   // !XINTERLEAVE, !IM2COL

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
  const bool x_inside = ix0 >= 0 && ix0 + SPAN <= W;
  __global const DV_T* wb = w + cb * (Cin * KKK * COB);

#if LINEAR
  (void)x_inside;
  int xo[SPAN];
  bool xm[SPAN];
#pragma unroll
  for (int i = 0; i < SPAN; ++i) {
    xo[i] = clamp(ix0 + i, 0, W - 1);
    xm[i] = ix0 + i >= 0 && ix0 + i < W;
  }
  ACCUM_WINDOW(0, LOAD_MASKED)
#else
  if (x_inside) {
    ACCUM_WINDOW(ix0, LOAD_INSIDE)
  } else {
    ACCUM_WINDOW(0, LOAD_BORDER)
  }
#endif

  store_tile(acc, bias, res, out, cb, Cout, Do, Ho, Wo, oz, oy, x0, act, has_res);
}
#endif  // IM2COL / XINTERLEAVE

#if IM2COL
// ---- im2col3d + CLBlast SGEMM path (src/ops/conv3d.cpp, DVANET_CONV3D=clblast) ----
// im2col for the n output pixels q0..q0+n-1 (flattened (oz*Ho + oy)*Wo + ox):
// col[ci*KKK + (kz*K + ky)*K + kx][q - q0] = in(ci, oz*S + kz - PAD, oy*S + ky - PAD, ox*S + kx - PAD),
// 0 outside. global = {n, Cin*KKK}.
__kernel void im2col3d(__global const float* restrict in, __global float* restrict col, int Cin, int D, int H,
                       int W, int Ho, int Wo, int q0, int n) {
  const int i = get_global_id(0), r = get_global_id(1);
  if (i >= n || r >= Cin * KKK) return;
  const int kx = r % K, ky = (r / K) % K, kz = (r / (K * K)) % K, ci = r / KKK;
  const int q = q0 + i;
  const int ox = q % Wo, t = q / Wo;
  const int oy = t % Ho, oz = t / Ho;
  const int iz = oz * STRIDE + kz - PAD, iy = oy * STRIDE + ky - PAD, ix = ox * STRIDE + kx - PAD;
  float v = 0.0f;
  if (iz >= 0 && iz < D && iy >= 0 && iy < H && ix >= 0 && ix < W)
    v = in[(((size_t)ci * D + iz) * H + iy) * W + ix];
  col[(size_t)r * n + i] = v;
}

// In-place epilogue over the GEMM result: out = act(out + bias[c] [+ res]). global = {P, Cout}.
__kernel void conv3d_bias_act(__global float* out, __global const float* restrict bias,
                              __global const float* res, int P, int Cout, int act, int has_res) {
  const int p = get_global_id(0), c = get_global_id(1);
  if (p >= P || c >= Cout) return;
  const size_t i = (size_t)c * P + p;
  float v = out[i] + bias[c];
  if (has_res) v += res[i];
  out[i] = apply_act(v, act);
}
#endif  // IM2COL
