// Shared by the direct 3D convolution programs (conv3d_rows.cl, conv3d_interleaved.cl,
// conv3d_head.cl): the window loop over the input channels and the (kz, ky) rows of the K^3 window,
// and the accumulation of one row's K taps along x into the XB output positions of a work-item.
// Needs common.cl and conv3d_common.cl before it. Not a program of its own: the build
// (cmake/embed_cl.cmake) pastes it where a kernel file includes it by name.
//
// Each program passes -DK=1|3 -DSTRIDE=1|2 -DCOB=1|4|8|16 -DXB=<positions per work-item>
// (src/ops/conv3d.cpp writes them all); the interleaved ones also -DLW=<work-group width along x>.
// The functions below are always inlined, and every `mode` argument is a literal at its call: each
// call site compiles to the one loop body of its mode, fully unrolled (no branch on the mode is left),
// as if written out in the kernel.

#if !defined(K) || !defined(STRIDE) || !defined(COB) || !defined(XB)
#error "the direct conv3d programs need -DK, -DSTRIDE, -DCOB and -DXB"
#endif

#define PAD ((K - 1) / 2)
#define SPAN ((XB - 1) * STRIDE + K)  // the input columns of one row segment (row mapping)
#define KKK (K * K * K)

// How a row's input values reach the taps (the `mode` of accum_window and accum_taps):
//   ROW_INSIDE  row mapping, the segment inside the row: SPAN plain reads from its first column;
//   ROW_BORDER  row mapping, the segment crosses the row's ends: clamped reads, zeros outside [0, W);
//   ROW_MASKED  row mapping, -DLINEAR=1: the clamped offsets xo and masks xm computed once per
//               work-item (one copy of the loop for every tile);
//   IL_INSIDE   interleaved mapping, the group's SEG columns inside the row: plain reads;
//   IL_MASKED   interleaved mapping at a row's end: each read behind its mask xm (the load itself
//               conditional, so the address stays linear in the local id);
//   IL_LOCAL    interleaved mapping, the rows staged in local memory (-DLSTAGE=1).
#define ROW_INSIDE 0
#define ROW_BORDER 1
#define ROW_MASKED 2
#define IL_INSIDE 3
#define IL_MASKED 4
#define IL_LOCAL 5

#ifdef LW
#ifndef LC
#define LC 1  // work-group extent along the second axis (channel blocks, or conv3d_head's slices)
#endif
#define XT (LW * XB)                  // output x positions of one work-group
#define SEG ((XT - 1) * STRIDE + K)  // the input columns they read, per input row
#define SEGE ((SEG + 1) / 2)           // stride 2, staged: the even columns of a row come first
#else
#define LW 1  // (row mapping: unused)
#define SEGE 1
#endif
// The COB channels of weight tap i at p. The interleaved mapping's float weights come through an
// aligned vector load: a tap's COB channels start at a multiple of COB floats in the packed layout.
#if DV_HALF || COB == 1
#define WVLOAD_A(i, p) WVLOAD(i, p)
#else
#define WVLOAD_A(i, p) (((__global const VEC*)(p))[i])
#endif

// The input value of tap kx of position xx. Row mapping: v, the row segment in registers
// (load_row). Interleaved: element rb + xx*LW*STRIDE + kx of in (rb: this work-item's first column
// of the row, uniform but for the local id), plain or behind its mask xm[xx*K + kx]; or, staged,
// from the local row lrow (at stride 2 a staged row holds its even columns, then its odd ones: tap
// kx of position xx reads index xx*LW + kx/2 of one half, consecutive across the work-items).
static inline __attribute__((always_inline)) float tap_value(int mode, const float* v, __global const DV_T* in, int rb,
                                                          __local const float* lrow, const bool* xm, int xx, int kx) {
  if (mode <= ROW_MASKED) return v[xx * STRIDE + kx];
  if (mode == IL_LOCAL)
    return STRIDE == 2 ? lrow[(kx & 1) * SEGE + xx * LW + (kx >> 1)] : lrow[xx * LW * STRIDE + kx];
  if (mode == IL_MASKED) return xm[xx * K + kx] ? DV_LD(in, rb + xx * LW * STRIDE + kx) : 0.0f;
  return DV_LD(in, rb + xx * LW * STRIDE + kx);
}

// acc[xx] += value(xx, kx) * w[kx] for the K taps along x of one (kz, ky), wr pointing at its K
// weight vectors.
static inline __attribute__((always_inline)) void accum_taps(VEC* acc, int mode, const float* v, __global const DV_T* in,
                                                          int rb, __local const float* lrow, const bool* xm,
                                                          __global const DV_T* wr) {
#pragma unroll
  for (int kx = 0; kx < K; ++kx) {
    const VEC wv = mode <= ROW_MASKED ? WVLOAD(kx, wr) : WVLOAD_A(kx, wr);
#pragma unroll
    for (int xx = 0; xx < XB; ++xx)
      acc[xx] = fma((VEC)(tap_value(mode, v, in, rb, lrow, xm, xx, kx)), wv, acc[xx]);
  }
}

// Row mapping: the SPAN input values of a row segment into v; row points at column ix0 (ROW_INSIDE)
// or at column 0.
static inline __attribute__((always_inline)) void load_row(float* v, int mode, __global const DV_T* row, int ix0, int W,
                                                        const int* xo, const bool* xm) {
#pragma unroll
  for (int i = 0; i < SPAN; ++i) {
    if (mode == ROW_INSIDE) {
      v[i] = DV_LD(row, i);
    } else if (mode == ROW_BORDER) {
      const int ix = ix0 + i;
      const float t = DV_LD(row, clamp(ix, 0, W - 1));
      v[i] = (ix >= 0 && ix < W) ? t : 0.0f;
    } else {
      v[i] = xm[i] ? DV_LD(row, xo[i]) : 0.0f;
    }
  }
}

// The window of one output row segment: input channels ci0, ci0 + cstep, ... below Cin (row and
// interleaved conv3d: all of them; conv3d_head: its slice), and each (kz, ky) whose input row
// (iz0 + kz, iy0 + ky) lies inside the volume (the others are skipped: uniform across a work-group);
// plane = H * W.
// wb: this work-item's weight block ([cin][KKK][COB]). The row mapping reads from column col0 (ix0
// for ROW_INSIDE, else 0; ix0: the segment's first input column); the interleaved one from column
// col0 + ix0 of each row (col0: the group's first input column ixg, ix0: this work-item's offset xl),
// with the masks xm of IL_MASKED.
// The K x K (kz, ky) loops are unrolled whole (the rows outside the volume become branches around
// their copy): the compiler then schedules the K*K*K taps of one input channel as one block
// (measurements: bench/RESULTS_ARCHIVE.md).
static inline __attribute__((always_inline)) void accum_window(VEC* acc, int mode, __global const DV_T* in,
                                                            __global const DV_T* wb, int ci0, int cstep, int Cin,
                                                            int D, int H, int W, int plane, int iz0, int iy0, int col0,
                                                            int ix0, const int* xo, const bool* xm) {
  for (int ci = ci0; ci < Cin; ci += cstep) {
    __global const DV_T* inc = in + ci * (D * plane) + col0;
    __global const DV_T* wc = wb + ci * (KKK * COB);
#pragma unroll
    for (int kz = 0; kz < K; ++kz) {
      const int iz = iz0 + kz;
      if (iz < 0 || iz >= D) continue;
#pragma unroll
      for (int ky = 0; ky < K; ++ky) {
        const int iy = iy0 + ky;
        if (iy < 0 || iy >= H) continue;
        __global const DV_T* wr = wc + (kz * K + ky) * (K * COB);
        if (mode <= ROW_MASKED) {
          float v[SPAN];
          load_row(v, mode, inc + iz * plane + iy * W, ix0, W, xo, xm);
          accum_taps(acc, mode, v, in, 0, 0, xm, wr);
        } else {
          accum_taps(acc, mode, 0, in, ci * (D * plane) + iz * plane + iy * W + col0 + ix0, 0, xm, wr);
        }
      }
    }
  }
}

#ifdef XT
// The interleaved mapping (conv3d_interleaved.cl, conv3d_head.cl): a work-group owns the XT output x
// positions from x0g of output row (oz, oy); ixg is the input column of segment index 0, iy0 / iz0
// the first input row / plane of the window; l the work-item's local id along x.
typedef struct {
  int l, oz, oy, x0g, ixg, iy0, iz0;
} IlTile;
// Filled through a pointer, not returned: a returned struct is an sret (noalias) argument, which
// inlining turns into llvm.experimental.noalias.scope.decl, an intrinsic oclgrind cannot run.
static inline __attribute__((always_inline)) void il_tile(IlTile* t, int Ho, int Wo) {
  const int nst = (Wo + XT - 1) / XT;
  t->l = get_local_id(0);
  const int grp = get_group_id(0);
  const int oyz = grp / nst;
  const int xs = grp - oyz * nst;
  t->oz = oyz / Ho;
  t->oy = oyz - t->oz * Ho;
  t->x0g = xs * XT;
  t->ixg = t->x0g * STRIDE - PAD;
  t->iy0 = t->oy * STRIDE - PAD;
  t->iz0 = t->oz * STRIDE - PAD;
}

// The in-row masks of the XB x K columns this work-item reads (column ixg + xl + xx*LW*STRIDE + kx),
// computed once before the window loop.
static inline __attribute__((always_inline)) void il_masks(bool* xm, int ixg, int xl, int W) {
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) {
#pragma unroll
    for (int kx = 0; kx < K; ++kx) {
      const int ix = ixg + xl + xx * LW * STRIDE + kx;
      xm[xx * K + kx] = ix >= 0 && ix < W;
    }
  }
}

// The window of the interleaved positions from global memory, input channels ci0, ci0 + cstep, ...:
// a group whose SEG columns lie inside the row (uniform across the group) reads them without masks,
// the groups at a row's ends through xm. Either way the addresses stay linear in the local id, so a
// SIMD-across-work-items compiler (Intel's CPU runtime) emits vector (masked) loads, not gathers.
static inline __attribute__((always_inline)) void il_window(VEC* acc, __global const DV_T* in, __global const DV_T* wb,
                                                         int ci0, int cstep, int Cin, int D, int H, int W, int plane,
                                                         IlTile t, int xl, const bool* xm) {
  if (t.ixg >= 0 && t.ixg + SEG <= W) {
    accum_window(acc, IL_INSIDE, in, wb, ci0, cstep, Cin, D, H, W, plane, t.iz0, t.iy0, t.ixg, xl, 0, xm);
  } else {
    accum_window(acc, IL_MASKED, in, wb, ci0, cstep, Cin, D, H, W, plane, t.iz0, t.iy0, t.ixg, xl, 0, xm);
  }
}
#endif
