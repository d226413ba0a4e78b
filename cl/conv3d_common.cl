// Shared by the 3D convolution kernels (conv3d_rows.cl, conv3d_interleaved.cl, conv3d_head.cl,
// deconv3d.cl, conv3d_winograd.cl): the output channel vector type for -DCOB and, for the direct
// kernels that tile x by -DXB, their store step.
// Needs common.cl (the activations) before it. Not a program of its own: the build
// (cmake/embed_cl.cmake) pastes it where a kernel file includes it by name.

// VLOAD / VSTORE: private or local float arrays; WVLOAD: the COB channels of a weight tap from the
// (DV_T) weight buffer (a float one with -DDV_WEIGHTS_FLOAT=1 / #define DV_WEIGHTS_FLOAT 1).
#if COB == 1
#define VEC float
#define VLOAD(i, p) ((p)[i])
#define VSTORE(v, i, p) ((p)[i] = (v))
#define WVLOAD(i, p) DV_LD(p, i)
#elif COB == 4
#define VEC float4
#define VLOAD vload4
#define VSTORE vstore4
#define WVLOAD DV_LD4
#elif COB == 8
#define VEC float8
#define VLOAD vload8
#define VSTORE vstore8
#define WVLOAD DV_LD8
#elif COB == 16
#define VEC float16
#define VLOAD vload16
#define VSTORE vstore16
#define WVLOAD DV_LD16
#else
#error "COB must be 1, 4, 8 or 16"
#endif
#if defined(DV_WEIGHTS_FLOAT) && DV_WEIGHTS_FLOAT  // float weights whatever DV_HALF (Winograd's U)
#undef WVLOAD
#define WVLOAD VLOAD
#endif

#ifdef XB
// The output tile of this work-item in the direct kernels' global range {ceil(Wo/XB), ceil(Cout/COB),
// Do*Ho}: the XB x positions from *x0 of output row (*oz, *oy), the COB channels from *cb * COB.
// false when it lies outside the output (the range may be rounded up).
// With -DLINEAR=1 (conv3d only) the range is {rows * ceil(Wo/XB), ceil(Cout/COB), 1} instead: (row, x tile)
// indexed linearly, x tile fastest, so the range is rounded up once, not per row.
#ifndef LINEAR
#define LINEAR 0
#endif
static inline bool output_tile(int Cout, int Do, int Ho, int Wo, int* x0, int* cb, int* oz, int* oy) {
#if LINEAR
  const int nxt = (Wo + XB - 1) / XB;
  const int g = get_global_id(0);
  const int oyz = g / nxt;
  const int xt = g - oyz * nxt;
#else
  const int xt = get_global_id(0);
  const int oyz = get_global_id(2);
#endif
  *x0 = xt * XB;
  *cb = get_global_id(1);
  if (*x0 >= Wo || *cb * COB >= Cout || oyz >= Do * Ho) return false;
  *oz = oyz / Ho;
  *oy = oyz - *oz * Ho;
  return true;
}

// The store step of the direct 3D kernels: out = act(acc + bias [+ res]) for the COB output channels
// from cb * COB (those below Cout) and the x positions x0, x0 + xs, ..., x0 + (XB - 1) * xs of output
// row (oz, oy) that lie below Wo; acc[xx] holds the COB channels of position x0 + xx * xs (xs = 1: a
// contiguous tile, store_tile; xs = the work-group width: the interleaved mapping's positions).
// full (XB a multiple of 4; deconv3d): a whole contiguous tile (x0 + XB <= Wo), per
// output channel in float4 chunks of adjacent positions, so the bias, the residual and the activation
// work on vectors and the residual and the output move one vector per 4 outputs instead of one
// scalar each.
// acc is first spilled into a[XB * COB] (position-major); both loops are unrolled, so that every
// index into a is a constant and a stays in registers: with a runtime index (a channel loop the
// compiler did not unroll, as ptxas got it for the half stores) a is a private array in memory (a
// stack frame on NVIDIA, scratch on AMD; tools/gpu/compile_matrix.py).
// Always inlined, with xs and full literals at each call: as a call (PoCL's choice for this size)
// acc goes through memory and the direct kernels slow down, and inlined the constants fold away. No
// restrict on the pointers (the kernels' own apply): inlined restrict parameters become
// llvm.experimental.noalias.scope.decl, which oclgrind cannot run.
#if XB % 4 == 0
static inline float4 act4(float4 v, int act) { ACT_SWITCH(float4, v, act) }
#endif
static inline __attribute__((always_inline)) void store_tile_channels(const VEC* acc, __global const float* bias,
                                                               __global const DV_T* res, __global DV_T* out, int cb,
                                                               int Cout, int Do, int Ho, int Wo, int oz, int oy,
                                                               int x0, int xs, bool full, int act, int has_res) {
  const int nx = min(XB, (Wo - x0 + xs - 1) / xs);  // positions x0 + xx * xs < Wo
  const int oplane = Ho * Wo;
  const int obase = oz * oplane + oy * Wo + x0;
  float a[XB * COB];
#pragma unroll
  for (int xx = 0; xx < XB; ++xx) VSTORE(acc[xx], xx, a);
#pragma unroll
  for (int c = 0; c < COB; ++c) {
    const int co = cb * COB + c;
    if (co < Cout) {
      const float b = bias[co];
      const int o = co * (Do * oplane) + obase;
#if XB % 4 == 0
      if (full) {
#pragma unroll
        for (int q = 0; q < XB / 4; ++q) {
          float4 v = (float4)(a[(4 * q) * COB + c], a[(4 * q + 1) * COB + c], a[(4 * q + 2) * COB + c],
                              a[(4 * q + 3) * COB + c]) + b;
          if (has_res) v += DV_LDU4(0, res + o + 4 * q);
          DV_STU4(act4(v, act), 0, out + o + 4 * q);
        }
        continue;
      }
#endif
#pragma unroll
      for (int xx = 0; xx < XB; ++xx) {
        if (xx < nx) {
          float r = a[xx * COB + c] + b;
          if (has_res) r += DV_LD(res, o + xx * xs);
          DV_ST(out, o + xx * xs, apply_act(r, act));
        }
      }
    }
  }
}
static inline __attribute__((always_inline)) void store_tile(const VEC* acc, __global const float* bias,
                                                      __global const DV_T* res, __global DV_T* out, int cb,
                                                      int Cout, int Do, int Ho, int Wo, int oz, int oy, int x0,
                                                      int act, int has_res) {
  store_tile_channels(acc, bias, res, out, cb, Cout, Do, Ho, Wo, oz, oy, x0, 1, false, act, has_res);
}
#endif
