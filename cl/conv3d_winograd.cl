// 3x3x3 convolution, stride 1, padding 1, by Winograd F(m x m x m, 3x3x3), m = WM = 2 or 4:
//   Y = A^T [ U (.) (B^T d B) ] A  along each of the three axes (alpha = m + 2 points), U = G g G^T
//   computed on the host in double (src/ops/conv3d_winograd.cpp holds G).
//   m = 2: B^T = [1 0 -1 0; 0 1 1 0; 0 -1 1 0; 0 1 0 -1],  A^T = [1 1 1 0; 0 1 -1 -1];
//          64 multiplies per 8 outputs and channel pair instead of 216 (3.375x fewer).
//   m = 4: points 0, +-1, +-2, inf: B^T = [4 0 -5 0 1 0; 0 -4 -4 1 1 0; 0 4 -4 -1 1 0;
//          0 -2 -1 2 1 0; 0 2 -1 -2 1 0; 0 4 0 -5 0 1], A^T = [1 1 1 1 1 0; 0 1 -1 2 -2 0;
//          0 1 1 4 4 0; 0 1 -1 8 -8 1]; 216 multiplies per 64 outputs (8x fewer), larger roundings.
//   out = act(conv3d(in) + bias [+ residual]), residual may be `out` itself (each output is read and
//   written by the same work-item).
//
// One work-group = NT = 4 consecutive tiles along x of one (tile z, tile y) row, LWS work-items, three
// phases separated by barriers, all through local memory (no global scratch, one launch per layer):
//   1. input transform:  V[t][ci][j] = (B^T d B)_t of the alpha^3 input patch of tile j, channel ci
//   2. products:         M[t][co][j] = sum_ci U[t][co][ci] V[t][ci][j]   (COB channels x NT tiles
//                        per (t, channel block), one OpenCL vector per tile: the GEMM register tile)
//   3. output transform: the m^3 outputs of tile j, channel co, from M[0..alpha^3-1][co][j].
// Weights U are laid out [alpha^3][Cout/COB][Cin][COB] (output channels padded with zeros to COB),
// position t = (a * alpha + b) * alpha + c for (z, y, x) = (a, b, c).
//
// Options: -DWM=2|4 -DCOB=4|8|16 -DLWS=<work-group size>, -DCH_OUT=1 / -DIN4=1 (CPU layouts, below); NT is 4 (the transforms' vector lanes);
// conv3d_wino_chunked (below, for small local memories) also -DCC=<n> -DKC=<n>. -DDV_HALF=1: input,
// residual and output stored as half (common.cl); U, V and M stay float.
// Global range: {ceil(ntx/NT) * LWS, nty, ntz}, local {LWS, 1, 1}; ntx = ceil(W/m) etc.
// Local memory: alpha^3 * NT * (Cin + Cout/COB*COB) floats, passed by the host (clSetKernelArg NULL).

#ifndef COB
#define COB 16
#endif
#define NT 4  // tiles per work-group: the float4 lanes of the transforms
#ifndef LWS
#define LWS 128
#endif
#ifndef WM
#define WM 2
#endif

// B^T and A^T applied to alpha vectors (lanes: the 4 tiles of the work-group).
// Defined for a vector type T by macros, so the channel-lane variants below share them.
#if WM == 2
#define ALPHA 4
#define DEF_WINO_BT(name, T)           \
  static inline void name(const T* d, T* e) { \
    e[0] = d[0] - d[2];                \
    e[1] = d[1] + d[2];                \
    e[2] = d[2] - d[1];                \
    e[3] = d[1] - d[3];                \
  }
#define DEF_WINO_AT(name, T)           \
  static inline void name(const T* m, T* y) { \
    y[0] = m[0] + m[1] + m[2];         \
    y[1] = m[1] - m[2] - m[3];         \
  }
#define OVEC float8
#define OVLOAD vload8
#define OVSTORE vstore8
#define OVLOADG DV_LDU8
#define OVSTOREG DV_STU8
#elif WM == 4
#define ALPHA 6
#define DEF_WINO_BT(name, T)                      \
  static inline void name(const T* d, T* e) {            \
    e[0] = 4.0f * d[0] - 5.0f * d[2] + d[4];      \
    e[1] = d[3] + d[4] - 4.0f * (d[1] + d[2]);    \
    e[2] = 4.0f * (d[1] - d[2]) + d[4] - d[3];    \
    e[3] = 2.0f * (d[3] - d[1]) + d[4] - d[2];    \
    e[4] = 2.0f * (d[1] - d[3]) + d[4] - d[2];    \
    e[5] = 4.0f * d[1] - 5.0f * d[3] + d[5];      \
  }
#define DEF_WINO_AT(name, T)                                                            \
  static inline void name(const T* m, T* y) {                                                 \
    const T p12 = m[1] + m[2], d12 = m[1] - m[2], p34 = m[3] + m[4], d34 = m[3] - m[4]; \
    y[0] = m[0] + p12 + p34;                                                           \
    y[1] = d12 + 2.0f * d34;                                                           \
    y[2] = p12 + 4.0f * p34;                                                           \
    y[3] = d12 + 8.0f * d34 + m[5];                                                    \
  }
#define OVEC float16
#define OVLOAD vload16
#define OVSTORE vstore16
#define OVLOADG DV_LDU16
#define OVSTOREG DV_STU16
#else
#error "WM must be 2 or 4"
#endif
DEF_WINO_BT(wino_bt, float4)
DEF_WINO_AT(wino_at, float4)
#define NPOS (ALPHA * ALPHA * ALPHA)
// CPU variants (0 = the layout above, which keeps every work-item of a GPU work-group busy):
//   -DCH_OUT=1: phase 2 stores its accumulators as they are, M[t][channel block][tile][COB], and phase
//     3 transforms with lanes = the COB channels of a block (wino_output_block), one (block, tile)
//     per work-item, instead of transposing every product into [t][channel][tile] first;
//   -DIN4=1: phase 1 transforms 4 input channels per work-item in float16 vectors (lanes: 4 channels
//     x 4 tiles, which is also V's layout, so one store per position), the rest one at a time.
// Both compute each value with the same operations in the same order as the default layout.
#ifndef CH_OUT
#define CH_OUT 0
#endif
#ifndef IN4
#define IN4 0
#endif
#define SEG (WM * NT + 2)  // input columns of a work-group's row
#if COB == 1
#error "COB must be 4, 8 or 16"
#endif
// The transformed weights U stay float32 with DV_HALF (rounding U to half cost F(4) up to 6 % of the
// output's rms in the fp16 test, F(2) 0.1 %: the transforms' factors amplify it).
#define DV_WEIGHTS_FLOAT 1
#include "common.cl"
#include "conv3d_common.cl"

static inline OVEC wino_actv(OVEC v, int act) { ACT_SWITCH(OVEC, v, act) }  // common.cl's, on a row segment

// One input row segment of the group (SEG floats from xs; zeros outside the volume) split into the
// alpha x components of the 4 tiles: v[k], lane j = column xs + WM * j + k. Inside, two vector loads
// and swizzles; at the borders, element by element.
static inline __attribute__((always_inline)) void wino_row(__global const DV_T* row, bool rin, bool xin, int xs, int W,
                                                    float4* v) {
  if (rin && xin) {
#if WM == 2
    const float8 lo = DV_LDU8(0, row), hi = DV_LDU8(0, row + 2);  // element-aligned only
    v[0] = lo.even;
    v[1] = lo.odd;
    v[2] = hi.even;
    v[3] = hi.odd;
#else
    const float16 lo = DV_LDU16(0, row), hi = DV_LDU16(0, row + 4);
    v[0] = lo.s048c;
    v[1] = lo.s159d;
    v[2] = lo.s26ae;
    v[3] = lo.s37bf;
    v[4] = hi.s048c;
    v[5] = hi.s159d;
#endif
    return;
  }
  float d[SEG];
#pragma unroll
  for (int i = 0; i < SEG; ++i) d[i] = rin && xs + i >= 0 && xs + i < W ? DV_LD(row, i) : 0.0f;
#pragma unroll
  for (int k = 0; k < ALPHA; ++k) v[k] = (float4)(d[k], d[WM + k], d[2 * WM + k], d[3 * WM + k]);
}

// The y and z passes of phase 1, in place, on the ALPHA x ALPHA vectors (type T) of one x component:
// r[a * ALPHA + b] is the vector of z offset a and y offset b; BT is the B^T transform on T. One body
// for the one-channel (float4: lanes = tiles) and four-channel (float16: lanes = channel, tile) inputs.
#define DEF_WINO_YZ(name, T, BT)                                                          \
  static inline __attribute__((always_inline)) void name(T* r) {                                 \
    T i4[ALPHA], o4[ALPHA];                                                               \
    _Pragma("unroll") for (int a = 0; a < ALPHA; ++a) { /* y pass */                      \
      _Pragma("unroll") for (int b = 0; b < ALPHA; ++b) i4[b] = r[a * ALPHA + b];         \
      BT(i4, o4);                                                                         \
      _Pragma("unroll") for (int b = 0; b < ALPHA; ++b) r[a * ALPHA + b] = o4[b];         \
    }                                                                                     \
    _Pragma("unroll") for (int b = 0; b < ALPHA; ++b) { /* z pass */                      \
      _Pragma("unroll") for (int a = 0; a < ALPHA; ++a) i4[a] = r[a * ALPHA + b];         \
      BT(i4, o4);                                                                         \
      _Pragma("unroll") for (int a = 0; a < ALPHA; ++a) r[a * ALPHA + b] = o4[a];         \
    }                                                                                     \
  }
DEF_WINO_YZ(wino_yz, float4, wino_bt)

// Phase 1 for one input channel `src` (all NT = 4 tiles), in float4 vectors whose lanes are the 4
// tiles: each input row segment (SEG floats) is read once, the x pass splits it into the alpha x
// components, the y and z passes work on whole vectors. Position q * ALPHA + c of the channel goes to
// Vc + (q * ALPHA + c) * vstride (4 floats: one per tile).
static inline void wino_input_channel(__global const DV_T* src, int D, int H, int W, int z0, int y0, int xs,
                               bool xin, __local float* Vc, int vstride) {
  const int plane = H * W;
  float4 R[ALPHA][ALPHA * ALPHA];  // [x component c][a * ALPHA + b]
#pragma unroll
  for (int a = 0; a < ALPHA; ++a) {
    const int z = z0 + a;
#pragma unroll
    for (int b = 0; b < ALPHA; ++b) {
      const int y = y0 + b;
      float4 v[ALPHA], e[ALPHA];
      wino_row(src + (size_t)z * plane + y * W + xs, z >= 0 && z < D && y >= 0 && y < H, xin, xs, W, v);
      wino_bt(v, e);
#pragma unroll
      for (int c = 0; c < ALPHA; ++c) R[c][a * ALPHA + b] = e[c];
    }
  }
#pragma unroll
  for (int c = 0; c < ALPHA; ++c) {
    wino_yz(R[c]);
#pragma unroll
    for (int q = 0; q < ALPHA * ALPHA; ++q) vstore4(R[c][q], 0, Vc + (q * ALPHA + c) * vstride);
  }
}

#if IN4
DEF_WINO_BT(wino_bt16, float16)
DEF_WINO_YZ(wino_yz16, float16, wino_bt16)
// Phase 1 for the 4 input channels from `src` (channel stride cs): as wino_input_channel, with lanes
// (channel, tile), so position q * ALPHA + c of the 4 channels goes to Vc + (q * ALPHA + c) * vstride
// as 16 consecutive floats.
static inline void wino_input_4ch(__global const DV_T* src, size_t cs, int D, int H, int W, int z0, int y0, int xs,
                           bool xin, __local float* Vc, int vstride) {
  const int plane = H * W;
  float16 R[ALPHA][ALPHA * ALPHA];
#pragma unroll
  for (int a = 0; a < ALPHA; ++a) {
    const int z = z0 + a;
#pragma unroll
    for (int b = 0; b < ALPHA; ++b) {
      const int y = y0 + b;
      const bool rin = z >= 0 && z < D && y >= 0 && y < H;
      __global const DV_T* row = src + (size_t)z * plane + y * W + xs;
      float4 v0[ALPHA], v1[ALPHA], v2[ALPHA], v3[ALPHA];
      wino_row(row, rin, xin, xs, W, v0);
      wino_row(row + cs, rin, xin, xs, W, v1);
      wino_row(row + 2 * cs, rin, xin, xs, W, v2);
      wino_row(row + 3 * cs, rin, xin, xs, W, v3);
      float16 v[ALPHA], e[ALPHA];
#pragma unroll
      for (int k = 0; k < ALPHA; ++k) v[k] = (float16)(v0[k], v1[k], v2[k], v3[k]);
      wino_bt16(v, e);
#pragma unroll
      for (int c = 0; c < ALPHA; ++c) R[c][a * ALPHA + b] = e[c];
    }
  }
#pragma unroll
  for (int c = 0; c < ALPHA; ++c) {
    wino_yz16(R[c]);
#pragma unroll
    for (int q = 0; q < ALPHA * ALPHA; ++q) vstore16(R[c][q], 0, Vc + (q * ALPHA + c) * vstride);
  }
}
#endif

// The z and y passes of phase 3, one body for lanes = tiles (float4) and lanes = channels (VEC): per
// x component c, the ALPHA x ALPHA vectors at p + (r * ALPHA + c) * ts (r = z * ALPHA + y offset;
// LOAD reads one as T) go through A^T (AT) along z, then along y, into U[c][a' * WM + b'].
#define DEF_WINO_OUT_ZY(name, T, LOAD, AT)                                                          \
  static inline __attribute__((always_inline)) void name(__local const float* p, int ts, T U[ALPHA][WM * WM]) { \
    _Pragma("unroll") for (int c = 0; c < ALPHA; ++c) {                                           \
      T q[ALPHA * ALPHA];                                                                          \
      _Pragma("unroll") for (int r = 0; r < ALPHA * ALPHA; ++r) q[r] = LOAD(0, p + (r * ALPHA + c) * ts); \
      T s[WM * ALPHA], i4[ALPHA], o4[WM]; /* s[a' * ALPHA + b] */                                   \
      _Pragma("unroll") for (int b = 0; b < ALPHA; ++b) { /* z pass */                             \
        _Pragma("unroll") for (int a = 0; a < ALPHA; ++a) i4[a] = q[a * ALPHA + b];                \
        AT(i4, o4);                                                                                \
        _Pragma("unroll") for (int a = 0; a < WM; ++a) s[a * ALPHA + b] = o4[a];                   \
      }                                                                                            \
      _Pragma("unroll") for (int a = 0; a < WM; ++a) { /* y pass */                                \
        _Pragma("unroll") for (int b = 0; b < ALPHA; ++b) i4[b] = s[a * ALPHA + b];                \
        AT(i4, o4);                                                                                \
        _Pragma("unroll") for (int b = 0; b < WM; ++b) U[c][a * WM + b] = o4[b];                   \
      }                                                                                            \
    }                                                                                              \
  }
DEF_WINO_OUT_ZY(wino_out_zy, float4, vload4, wino_at)

// Phase 3 for output channel `co` (all 4 tiles), lanes = tiles: the z and y passes per x component,
// then the x pass gives the m output columns of every tile, interleaved into the row's WM * NT
// consecutive outputs, with bias, residual and activation. The channel's products of position t are
// at mp + t * ts (4 floats).
static inline void wino_output_channel(__local const float* mp, int ts, int co, __global const float* bias,
                                __global const DV_T* res, __global DV_T* out, int D, int H, int W, int tz,
                                int ty, int tx0, int act, int has_res) {
  const int plane = H * W;
  float4 U[ALPHA][WM * WM];  // [x component c][a' * WM + b']
  wino_out_zy(mp, ts, U);
  const float bv = bias[co];
  const int x0 = WM * tx0;
  const size_t obase = (size_t)co * D * plane;
#pragma unroll
  for (int r = 0; r < WM * WM; ++r) {
    const int z = WM * tz + r / WM, y = WM * ty + r % WM;
    if (z >= D || y >= H) continue;
    float4 i4[ALPHA], o4[WM];
#pragma unroll
    for (int c = 0; c < ALPHA; ++c) i4[c] = U[c][r];
    wino_at(i4, o4);  // o4[k], lane j: output column x0 + WM * j + k
    float ov[WM * NT];
#pragma unroll
    for (int k = 0; k < WM; ++k) {
      float l[4];
      vstore4(o4[k], 0, l);
#pragma unroll
      for (int j = 0; j < NT; ++j) ov[WM * j + k] = l[j] + bv;
    }
    __global DV_T* dst = out + obase + (size_t)z * plane + y * W + x0;
    if (x0 + WM * NT <= W) {
      OVEC o = OVLOAD(0, ov);
      if (has_res) o += OVLOADG(0, res + (dst - out));
      OVSTOREG(wino_actv(o, act), 0, dst);
    } else {
      for (int i = 0; i < WM * NT && x0 + i < W; ++i) {
        float v = ov[i];
        if (has_res) v += DV_LD(res, (dst - out) + i);
        DV_ST(dst, i, apply_act(v, act));
      }
    }
  }
}

#if WM == 2
// The chunked kernel's phases, F(2), one small piece of work per work-item, so that each holds a few
// values in registers (its first form held a tile's 4^3 patch and then its products: with loads and
// addresses hoisted, every register and then scratch memory on AMD's and Intel's compilers):
//   1a wino_input_slice: the x and y passes of one z slice of one (channel, tile): 16 values;
//   1b wino_z_pass: the z pass of one (b, c) column of V, in place;
//   3a wino_output_zy: the z and y passes of one x component c of one (channel, tile), in place in M;
//   3b wino_output_x: the x pass of one output row pair, with bias, residual and activation.
// Every value is computed with the same operations in the same order as wino_input_channel and
// wino_output_channel (so the chunked kernel equals the whole-block one bit for bit); the transforms
// work on float4 values rather than arrays, which Intel's compiler keeps in memory at SIMD16.
static inline float4 wino_bt4(float4 d) { return (float4)(d.s0 - d.s2, d.s1 + d.s2, d.s2 - d.s1, d.s1 - d.s3); }
static inline float2 wino_at4(float4 m) { return (float2)(m.s0 + m.s1 + m.s2, m.s1 - m.s2 - m.s3); }

// The 4 input columns x0 .. x0 + 3 of a row (zeros outside the volume: rin false, or x outside 0..W-1).
static inline float4 wino_ld4(__global const DV_T* row, bool rin, int x0, int W) {
  if (rin && x0 >= 0 && x0 + 3 < W) return DV_LDU4(0, row + x0);
  return (float4)(rin && x0 >= 0 && x0 < W ? DV_LD(row, x0) : 0.0f,
                  rin && x0 + 1 >= 0 && x0 + 1 < W ? DV_LD(row, x0 + 1) : 0.0f,
                  rin && x0 + 2 >= 0 && x0 + 2 < W ? DV_LD(row, x0 + 2) : 0.0f,
                  rin && x0 + 3 >= 0 && x0 + 3 < W ? DV_LD(row, x0 + 3) : 0.0f);
}

// 1a. Slice a (input plane z0 + a) of the tile whose input columns start at x0: position
// (a * ALPHA + b) * ALPHA + c of Vc (stride vstride) gets x component c, y component b, still
// untransformed along z.
static inline void wino_input_slice(__global const DV_T* src, int D, int H, int W, int z0, int y0, int x0, int a,
                                    __local float* Vc, int vstride) {
  const int z = z0 + a;
  const bool zin = z >= 0 && z < D;
  __global const DV_T* plane = src + (size_t)z * H * W;
  const float4 e0 = wino_bt4(wino_ld4(plane + y0 * W, zin && y0 >= 0 && y0 < H, x0, W));  // x pass, row b
  const float4 e1 = wino_bt4(wino_ld4(plane + (y0 + 1) * W, zin && y0 + 1 >= 0 && y0 + 1 < H, x0, W));
  const float4 e2 = wino_bt4(wino_ld4(plane + (y0 + 2) * W, zin && y0 + 2 >= 0 && y0 + 2 < H, x0, W));
  const float4 e3 = wino_bt4(wino_ld4(plane + (y0 + 3) * W, zin && y0 + 3 >= 0 && y0 + 3 < H, x0, W));
  __local float* v = Vc + a * ALPHA * ALPHA * vstride;
  const int s = ALPHA * vstride;  // y component stride
  float4 o = wino_bt4((float4)(e0.s0, e1.s0, e2.s0, e3.s0));  // y pass, x component 0
  v[0] = o.s0, v[s] = o.s1, v[2 * s] = o.s2, v[3 * s] = o.s3;
  o = wino_bt4((float4)(e0.s1, e1.s1, e2.s1, e3.s1));
  v += vstride;
  v[0] = o.s0, v[s] = o.s1, v[2 * s] = o.s2, v[3 * s] = o.s3;
  o = wino_bt4((float4)(e0.s2, e1.s2, e2.s2, e3.s2));
  v += vstride;
  v[0] = o.s0, v[s] = o.s1, v[2 * s] = o.s2, v[3 * s] = o.s3;
  o = wino_bt4((float4)(e0.s3, e1.s3, e2.s3, e3.s3));
  v += vstride;
  v[0] = o.s0, v[s] = o.s1, v[2 * s] = o.s2, v[3 * s] = o.s3;
}

// 1b. The z pass of one (b, c) column: ALPHA values at stride ALPHA^2 * vstride, in place.
static inline void wino_z_pass(__local float* v, int vstride) {
  const int s = ALPHA * ALPHA * vstride;
  const float4 e = wino_bt4((float4)(v[0], v[s], v[2 * s], v[3 * s]));
  v[0] = e.s0, v[s] = e.s1, v[2 * s] = e.s2, v[3 * s] = e.s3;
}

// 3a. x component c of one (channel, tile): the products of position t at mp[t * ts]; the z pass per
// y component b, then the y pass, written back in place at positions (a' * ALPHA + b') * ALPHA + c,
// a', b' < WM (the others are no longer needed).
static inline void wino_output_zy(__local float* mp, int ts, int c) {
  __local float* q = mp + c * ts;
  const int za = ALPHA * ALPHA * ts, yb = ALPHA * ts;  // position strides of z and y
  const float2 s0 = wino_at4((float4)(q[0], q[za], q[2 * za], q[3 * za]));  // z pass, b = 0
  const float2 s1 = wino_at4((float4)(q[yb], q[za + yb], q[2 * za + yb], q[3 * za + yb]));
  const float2 s2 = wino_at4((float4)(q[2 * yb], q[za + 2 * yb], q[2 * za + 2 * yb], q[3 * za + 2 * yb]));
  const float2 s3 = wino_at4((float4)(q[3 * yb], q[za + 3 * yb], q[2 * za + 3 * yb], q[3 * za + 3 * yb]));
  const float2 u0 = wino_at4((float4)(s0.s0, s1.s0, s2.s0, s3.s0));  // y pass, a' = 0
  const float2 u1 = wino_at4((float4)(s0.s1, s1.s1, s2.s1, s3.s1));  // a' = 1
  q[0] = u0.s0, q[yb] = u0.s1, q[za] = u1.s0, q[za + yb] = u1.s1;
}

// 3b. Output rows z = WM * tz + r / WM, y = WM * ty + r % WM of channel co, tile tx (output columns
// WM * tx, WM * tx + 1): the x pass of what 3a left at positions (a' * ALPHA + b') * ALPHA + c, with
// bias, residual and activation.
static inline void wino_output_x(__local const float* mp, int ts, int r, int co, __global const float* bias,
                                 __global const DV_T* res, __global DV_T* out, int D, int H, int W, int tz, int ty,
                                 int tx, int act, int has_res) {
  const int z = WM * tz + r / WM, y = WM * ty + r % WM, x = WM * tx;
  if (z >= D || y >= H || x >= W) return;
  __local const float* q = mp + ((r / WM) * ALPHA + r % WM) * ALPHA * ts;
  const float2 o = wino_at4((float4)(q[0], q[ts], q[2 * ts], q[3 * ts]));
  const float bv = bias[co];
  const size_t i = ((size_t)co * D + z) * H * W + (size_t)y * W + x;
  float v = o.s0 + bv;
  if (has_res) v += DV_LD(res, i);
  DV_ST(out, i, apply_act(v, act));
  if (x + 1 < W) {
    v = o.s1 + bv;
    if (has_res) v += DV_LD(res, i + 1);
    DV_ST(out, i + 1, apply_act(v, act));
  }
}
#endif

#if CH_OUT
DEF_WINO_AT(wino_atc, VEC)
static inline VEC wino_vld(int i, __local const float* p) { return VLOAD(i, p); }
DEF_WINO_OUT_ZY(wino_out_zyc, VEC, wino_vld, wino_atc)
// Phase 3 with lanes = the COB output channels from cb * COB, for tile j of the group (-DCH_OUT=1):
// the products of position t at mb + t * ts (COB floats each). The m^3 outputs are written channel by
// channel, m consecutive x at a time, with bias, residual and activation.
static inline void wino_output_block(__local const float* mb, int ts, int cb, int j, __global const float* bias,
                              __global const DV_T* res, __global DV_T* out, int D, int H, int W, int Cout,
                              int tz, int ty, int tx0, int act, int has_res) {
  const int plane = H * W;
  VEC U[ALPHA][WM * WM];  // [x component c][a' * WM + b']
  wino_out_zyc(mb, ts, U);
  const int co0 = cb * COB;
  const int nco = min(COB, Cout - co0);
  const int x0 = WM * (tx0 + j);
  const int nx = min(WM, W - x0);
  if (nx <= 0) return;
  float bv[COB];
#pragma unroll
  for (int c = 0; c < COB; ++c) bv[c] = c < nco ? bias[co0 + c] : 0.0f;
  const size_t cstride = (size_t)D * plane;
#pragma unroll
  for (int r = 0; r < WM * WM; ++r) {
    const int z = WM * tz + r / WM, y = WM * ty + r % WM;
    if (z >= D || y >= H) continue;
    VEC i4[ALPHA], o4[WM];
#pragma unroll
    for (int c = 0; c < ALPHA; ++c) i4[c] = U[c][r];
    wino_atc(i4, o4);  // o4[k], lane c: column x0 + k of channel co0 + c
    float ov[WM * COB];
#pragma unroll
    for (int k = 0; k < WM; ++k) VSTORE(o4[k], k, ov);
    const size_t base = (size_t)co0 * cstride + (size_t)z * plane + y * W + x0;
    for (int c = 0; c < nco; ++c) {
      const size_t o = base + c * cstride;
#pragma unroll
      for (int k = 0; k < WM; ++k) {
        if (k < nx) {
          float v = ov[k * COB + c] + bv[c];
          if (has_res) v += DV_LD(res, o + k);
          DV_ST(out, o + k, apply_act(v, act));
        }
      }
    }
  }
}
#endif

// The whole block in local memory: V holds every input channel, M every output channel.
__kernel void conv3d_wino(__global const DV_T* restrict in, __global const float* restrict u,
                          __global const float* restrict bias, __global const DV_T* res,
                          __global DV_T* out, __local float* V, __local float* M, int Cin, int D,
                          int H, int W, int Cout, int act, int has_res) {
  const int lid = get_local_id(0);
  const int tx0 = get_group_id(0) * NT;
  const int ty = get_global_id(1);
  const int tz = get_global_id(2);
  const int ncb = (Cout + COB - 1) / COB;
  const int Coutp = ncb * COB;
  const int plane = H * W;
  const int z0 = WM * tz - 1, y0 = WM * ty - 1;
  const int xs = WM * tx0 - 1;  // first input column of the group
  const bool xin = xs >= 0 && xs + SEG <= W;

  // 1. Input transform, one input channel (IN4: four) per iteration.
#if IN4
  const int c4 = Cin / 4;
  for (int q = lid; q < c4; q += LWS)
    wino_input_4ch(in + (size_t)4 * q * D * plane, (size_t)D * plane, D, H, W, z0, y0, xs, xin, V + 4 * q * NT,
                   Cin * NT);
  for (int ci = 4 * c4 + lid; ci < Cin; ci += LWS)
#else
  for (int ci = lid; ci < Cin; ci += LWS)
#endif
    wino_input_channel(in + (size_t)ci * D * plane, D, H, W, z0, y0, xs, xin, V + ci * NT, Cin * NT);
  barrier(CLK_LOCAL_MEM_FENCE);

  // 2. Products, one (t, channel block) per iteration.
  for (int p = lid; p < NPOS * ncb; p += LWS) {
    const int t = p / ncb;
    const int cb = p - t * ncb;
    __global const float* ut = u + (size_t)(t * ncb + cb) * Cin * COB;
    __local const float* vt = V + t * Cin * NT;
    VEC acc[NT];
#pragma unroll
    for (int j = 0; j < NT; ++j) acc[j] = (VEC)(0.0f);
    for (int ci = 0; ci < Cin; ++ci) {
      const VEC w = WVLOAD(ci, ut);
#pragma unroll
      for (int j = 0; j < NT; ++j) acc[j] = fma((VEC)(vt[ci * NT + j]), w, acc[j]);
    }
#if CH_OUT
#pragma unroll
    for (int j = 0; j < NT; ++j) VSTORE(acc[j], p * NT + j, M);  // M[t][cb][j][COB], p = t * ncb + cb
#else
    __local float* mt = M + (t * Coutp + cb * COB) * NT;
#pragma unroll
    for (int j = 0; j < NT; ++j) {
      float a[COB];
      VSTORE(acc[j], 0, a);
#pragma unroll
      for (int c = 0; c < COB; ++c) mt[c * NT + j] = a[c];
    }
#endif
  }
  barrier(CLK_LOCAL_MEM_FENCE);

  // 3. Output transform, one output channel (CH_OUT: one channel block of one tile) per iteration.
#if CH_OUT
  for (int p = lid; p < ncb * NT; p += LWS)
    wino_output_block(M + p * COB, ncb * NT * COB, p / NT, p % NT, bias, res, out, D, H, W, Cout, tz, ty, tx0,
                      act, has_res);
#else
  for (int co = lid; co < Cout; co += LWS)
    wino_output_channel(M + co * NT, Coutp * NT, co, bias, res, out, D, H, W, tz, ty, tx0, act, has_res);
#endif
}

// The same convolution for small local memories (GPUs: 32-64 KB), F(2) only: input channels in
// chunks of CC, output channels in chunks of KC (a multiple of COB). For each output chunk, every
// input chunk is transformed into V (CC channels, in two halves: wino_input_slice, wino_z_pass) and
// multiplied into the chunk's products M (KC channels), which accumulate there across the input
// chunks; M is then transformed back. Each phase keeps only its own values in registers (a slice, one
// item's NT x COB accumulators, one output tile): the compilers of tools/gpu/compile_matrix.py give
// it 61 registers on sm_90, 5 and 12 waves per SIMD on gfx90a and gfx1100, SIMD16 on dg2 (with
// -DREQD_SG=16), no spill anywhere. Local memory:
// NPOS * NT * (CC + KC) floats; the input transform is repeated once per output chunk. Options as
// above plus -DCC=<n> -DKC=<n>, and -DREQD_SG=<n> for a required sub-group size (Intel GPUs).
#ifdef KC
#if KC % COB != 0
#error "KC must be a multiple of COB"
#endif
#define KCB (KC / COB)
#ifdef REQD_SG
__attribute__((intel_reqd_sub_group_size(REQD_SG)))  // Intel GPUs: SIMD16, not IGC's SIMD8
#endif
__kernel void conv3d_wino_chunked(__global const DV_T* restrict in, __global const float* restrict u,
                                  __global const float* restrict bias, __global const DV_T* res,
                                  __global DV_T* out, __local float* V, __local float* M, int Cin,
                                  int D, int H, int W, int Cout, int act, int has_res) {
  const int lid = get_local_id(0);
  const int tx0 = get_group_id(0) * NT;
  const int ty = get_global_id(1);
  const int tz = get_global_id(2);
  const int ncb = (Cout + COB - 1) / COB;
  const int plane = H * W;
  const int z0 = WM * tz - 1, y0 = WM * ty - 1;
  const int xs = WM * tx0 - 1;

  for (int co0 = 0; co0 < Cout; co0 += KC) {  // uniform across the work-group: the barriers below
    for (int ci0 = 0; ci0 < Cin; ci0 += CC) {
      const int cn = min(CC, Cin - ci0);
      // 1. The chunk's input transform: x and y passes per (slice, channel, tile), then z per column.
      for (int p = lid; p < cn * NT * ALPHA; p += LWS) {
        const int a = p / (cn * NT), q = p - a * (cn * NT), c = q / NT, j = q - c * NT;
        wino_input_slice(in + (size_t)(ci0 + c) * D * plane, D, H, W, z0, y0, xs + WM * j, a, V + q, CC * NT);
      }
      barrier(CLK_LOCAL_MEM_FENCE);
      for (int p = lid; p < cn * NT * ALPHA * ALPHA; p += LWS) {
        const int bc = p / (cn * NT);
        wino_z_pass(V + bc * CC * NT + (p - bc * (cn * NT)), CC * NT);
      }
      barrier(CLK_LOCAL_MEM_FENCE);
      // 2. Products: item p = (position t, channel block p % KCB of the chunk) accumulates in
      // M[p][tile][COB] across the input chunks, so that no accumulator is live during phase 1.
      for (int p = lid; p < NPOS * KCB; p += LWS) {
        const int t = p / KCB;
        const int cb = co0 / COB + (p - t * KCB);
        __local float* mp = M + p * NT * COB;
        VEC a0 = (VEC)(0.0f), a1 = (VEC)(0.0f), a2 = (VEC)(0.0f), a3 = (VEC)(0.0f);  // NT = 4 tiles
        if (ci0) a0 = VLOAD(0, mp), a1 = VLOAD(1, mp), a2 = VLOAD(2, mp), a3 = VLOAD(3, mp);
        if (cb < ncb) {
          __global const float* ut = u + ((size_t)(t * ncb + cb) * Cin + ci0) * COB;
          __local const float* vt = V + t * CC * NT;
          for (int c = 0; c < cn; ++c) {
            const VEC w = WVLOAD(c, ut);
            a0 = fma((VEC)(vt[c * NT]), w, a0);
            a1 = fma((VEC)(vt[c * NT + 1]), w, a1);
            a2 = fma((VEC)(vt[c * NT + 2]), w, a2);
            a3 = fma((VEC)(vt[c * NT + 3]), w, a3);
          }
        }
        VSTORE(a0, 0, mp);
        VSTORE(a1, 1, mp);
        VSTORE(a2, 2, mp);
        VSTORE(a3, 3, mp);
      }
      barrier(CLK_LOCAL_MEM_FENCE);  // V is overwritten by the next chunk; M is complete after the last
    }
    // 3. Output transform: z and y passes per (channel, x component, tile), then x per output row pair.
    // Channel c of the chunk, tile j: the products of position t at M[t * KC * NT + base(c, j)].
    for (int p = lid; p < KC * ALPHA * NT; p += LWS) {
      const int j = p % NT, c = p / (ALPHA * NT), cx = (p / NT) % ALPHA;
      wino_output_zy(M + ((c / COB) * NT + j) * COB + c % COB, KC * NT, cx);
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int p = lid; p < KC * WM * WM * NT; p += LWS) {
      const int j = p % NT, c = p / (WM * WM * NT), r = (p / NT) % (WM * WM);
      if (co0 + c < Cout)
        wino_output_x(M + ((c / COB) * NT + j) * COB + c % COB, KC * NT, r, co0 + c, bias, res, out, D, H, W, tz, ty,
                      tx0 + j, act, has_res);
    }
    barrier(CLK_LOCAL_MEM_FENCE);  // M (and V) are reused by the next output chunk
  }
}
#endif
