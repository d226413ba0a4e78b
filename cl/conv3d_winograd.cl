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

// The activation (common.cl) on the OVEC of a row segment.
static inline OVEC wino_actv(OVEC v, int act) { ACT_SWITCH(OVEC, v, act) }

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

#if WM == 2
DEF_WINO_BT(wino_bt1, float)
DEF_WINO_YZ(wino_yz1, float, wino_bt1)
// Phase 1 for tile j of the group alone, one input channel, F(2): wino_input_channel's arithmetic on
// lane j only (each value computed with the same operations in the same order), so that the chunked
// kernel's work-items each take one (channel, tile) pair: 64 floats live instead of 256 (the float4
// lanes of wino_input_channel, which spilled on every vendor's compiler: tools/gpu/compile_matrix.py),
// and CC x NT work-items busy instead of CC. The tile's input columns are x0 .. x0 + ALPHA - 1.
static inline void wino_input_tile(__global const DV_T* src, int D, int H, int W, int z0, int y0, int x0,
                                   __local float* Vc, int vstride) {
  const int plane = H * W;
  float R[ALPHA][ALPHA * ALPHA];  // [x component c][a * ALPHA + b]
#pragma unroll
  for (int a = 0; a < ALPHA; ++a) {
    const int z = z0 + a;
#pragma unroll
    for (int b = 0; b < ALPHA; ++b) {
      const int y = y0 + b;
      const bool rin = z >= 0 && z < D && y >= 0 && y < H;
      __global const DV_T* row = src + (size_t)z * plane + y * W;
      float v[ALPHA], e[ALPHA];
#pragma unroll
      for (int k = 0; k < ALPHA; ++k) v[k] = rin && x0 + k >= 0 && x0 + k < W ? DV_LD(row, x0 + k) : 0.0f;
      wino_bt1(v, e);
#pragma unroll
      for (int c = 0; c < ALPHA; ++c) R[c][a * ALPHA + b] = e[c];
    }
  }
#pragma unroll
  for (int c = 0; c < ALPHA; ++c) {
    wino_yz1(R[c]);
#pragma unroll
    for (int q = 0; q < ALPHA * ALPHA; ++q) Vc[(q * ALPHA + c) * vstride] = R[c][q];
  }
}
#endif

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

// Phase 3 for output channel `co` (all 4 tiles), lanes = tiles: the z and y passes per x component,
// then the x pass gives the m output columns of every tile, interleaved into the row's WM * NT
// consecutive outputs, with bias, residual and activation. The channel's products of position t are
// at mp + t * ts (4 floats).
static inline void wino_output_channel(__local const float* mp, int ts, int co, __global const float* bias,
                                __global const DV_T* res, __global DV_T* out, int D, int H, int W, int tz,
                                int ty, int tx0, int act, int has_res) {
  const int plane = H * W;
  float4 U[ALPHA][WM * WM];  // [x component c][a' * WM + b']
#pragma unroll
  for (int c = 0; c < ALPHA; ++c) {
    float4 q[ALPHA * ALPHA];
#pragma unroll
    for (int r = 0; r < ALPHA * ALPHA; ++r) q[r] = vload4(0, mp + (r * ALPHA + c) * ts);
    float4 s[WM * ALPHA];  // [a' * ALPHA + b]
    float4 i4[ALPHA], o4[WM];
#pragma unroll
    for (int b = 0; b < ALPHA; ++b) {  // z pass
#pragma unroll
      for (int a = 0; a < ALPHA; ++a) i4[a] = q[a * ALPHA + b];
      wino_at(i4, o4);
#pragma unroll
      for (int a = 0; a < WM; ++a) s[a * ALPHA + b] = o4[a];
    }
#pragma unroll
    for (int a = 0; a < WM; ++a) {  // y pass
#pragma unroll
      for (int b = 0; b < ALPHA; ++b) i4[b] = s[a * ALPHA + b];
      wino_at(i4, o4);
#pragma unroll
      for (int b = 0; b < WM; ++b) U[c][a * WM + b] = o4[b];
    }
  }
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
DEF_WINO_AT(wino_at1, float)
// Phase 3 for output channel `co`, tile j of the group alone, F(2): wino_output_channel's
// arithmetic on lane j only (each value computed with the same operations in the same order), so
// that the chunked kernel's work-items each take one (channel, tile) pair: 64 + 16 floats live
// instead of 4 x that (wino_output_channel's float4 lanes, which spilled on every vendor's
// compiler), and all LWS work-items busy instead of KC.
static inline void wino_output_tile(__local const float* mp, int ts, int co, int j, __global const float* bias,
                                    __global const DV_T* res, __global DV_T* out, int D, int H, int W, int tz,
                                    int ty, int tx0, int act, int has_res) {
  const int plane = H * W;
  float U[ALPHA][WM * WM];  // [x component c][a' * WM + b']
#pragma unroll
  for (int c = 0; c < ALPHA; ++c) {
    float q[ALPHA * ALPHA];
#pragma unroll
    for (int r = 0; r < ALPHA * ALPHA; ++r) q[r] = mp[(r * ALPHA + c) * ts + j];
    float s[WM * ALPHA];  // [a' * ALPHA + b]
    float i4[ALPHA], o4[WM];
#pragma unroll
    for (int b = 0; b < ALPHA; ++b) {  // z pass
#pragma unroll
      for (int a = 0; a < ALPHA; ++a) i4[a] = q[a * ALPHA + b];
      wino_at1(i4, o4);
#pragma unroll
      for (int a = 0; a < WM; ++a) s[a * ALPHA + b] = o4[a];
    }
#pragma unroll
    for (int a = 0; a < WM; ++a) {  // y pass
#pragma unroll
      for (int b = 0; b < ALPHA; ++b) i4[b] = s[a * ALPHA + b];
      wino_at1(i4, o4);
#pragma unroll
      for (int b = 0; b < WM; ++b) U[c][a * WM + b] = o4[b];
    }
  }
  const float bv = bias[co];
  const int x = WM * (tx0 + j);  // the tile's first output column
  const size_t obase = (size_t)co * D * plane;
#pragma unroll
  for (int r = 0; r < WM * WM; ++r) {
    const int z = WM * tz + r / WM, y = WM * ty + r % WM;
    if (z >= D || y >= H) continue;
    float i4[ALPHA], o4[WM];
#pragma unroll
    for (int c = 0; c < ALPHA; ++c) i4[c] = U[c][r];
    wino_at1(i4, o4);  // o4[k]: output column x + k
    const size_t o = obase + (size_t)z * plane + y * W + x;
#pragma unroll
    for (int k = 0; k < WM; ++k) {
      if (x + k < W) {
        float v = o4[k] + bv;
        if (has_res) v += DV_LD(res, o + k);
        DV_ST(out, o + k, apply_act(v, act));
      }
    }
  }
}
#endif

#if CH_OUT
DEF_WINO_AT(wino_atc, VEC)
// Phase 3 with lanes = the COB output channels from cb * COB, for tile j of the group (-DCH_OUT=1):
// the products of position t at mb + t * ts (COB floats each). The m^3 outputs are written channel by
// channel, m consecutive x at a time, with bias, residual and activation.
static inline void wino_output_block(__local const float* mb, int ts, int cb, int j, __global const float* bias,
                              __global const DV_T* res, __global DV_T* out, int D, int H, int W, int Cout,
                              int tz, int ty, int tx0, int act, int has_res) {
  const int plane = H * W;
  VEC U[ALPHA][WM * WM];  // [x component c][a' * WM + b']
#pragma unroll
  for (int c = 0; c < ALPHA; ++c) {
    VEC q[ALPHA * ALPHA];
#pragma unroll
    for (int r = 0; r < ALPHA * ALPHA; ++r) q[r] = VLOAD(0, mb + (r * ALPHA + c) * ts);
    VEC s[WM * ALPHA];
    VEC i4[ALPHA], o4[WM];
#pragma unroll
    for (int b = 0; b < ALPHA; ++b) {  // z pass
#pragma unroll
      for (int a = 0; a < ALPHA; ++a) i4[a] = q[a * ALPHA + b];
      wino_atc(i4, o4);
#pragma unroll
      for (int a = 0; a < WM; ++a) s[a * ALPHA + b] = o4[a];
    }
#pragma unroll
    for (int a = 0; a < WM; ++a) {  // y pass
#pragma unroll
      for (int b = 0; b < ALPHA; ++b) i4[b] = s[a * ALPHA + b];
      wino_atc(i4, o4);
#pragma unroll
      for (int b = 0; b < WM; ++b) U[c][a * WM + b] = o4[b];
    }
  }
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

// The same convolution for small local memories (GPUs: 32-48 KB), F(2) only: input channels in
// chunks of CC, output channels in chunks of KC (a multiple of COB). For each output chunk, every
// input chunk is transformed into V (CC channels) and multiplied into accumulators held in registers
// (ITEMS (t, channel block) pairs per work-item); the chunk's products then go to M (KC channels)
// and are transformed back. Local memory: NPOS * NT * (CC + KC) floats; the input transform is
// repeated once per output chunk. Options as above plus -DCC=<n> -DKC=<n>.
#ifdef KC
#if KC % COB != 0
#error "KC must be a multiple of COB"
#endif
#define KCB (KC / COB)
#define ITEMS ((NPOS * KCB + LWS - 1) / LWS)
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
  const bool xin = xs >= 0 && xs + SEG <= W;

  for (int co0 = 0; co0 < Cout; co0 += KC) {  // uniform across the work-group: the barriers below
    VEC acc[ITEMS][NT];
#pragma unroll
    for (int k = 0; k < ITEMS; ++k)
#pragma unroll
      for (int j = 0; j < NT; ++j) acc[k][j] = (VEC)(0.0f);
    for (int ci0 = 0; ci0 < Cin; ci0 += CC) {
      const int cn = min(CC, Cin - ci0);
      for (int p = lid; p < cn * NT; p += LWS) {  // (channel, tile) pairs
        const int c = p / NT, j = p - c * NT;
        wino_input_tile(in + (size_t)(ci0 + c) * D * plane, D, H, W, z0, y0, xs + WM * j, V + c * NT + j, CC * NT);
      }
      barrier(CLK_LOCAL_MEM_FENCE);
#pragma unroll
      for (int k = 0; k < ITEMS; ++k) {
        const int p = lid + k * LWS;
        const int t = p / KCB;
        const int cb = co0 / COB + (p - t * KCB);
        if (p < NPOS * KCB && cb < ncb) {
          __global const float* ut = u + ((size_t)(t * ncb + cb) * Cin + ci0) * COB;
          __local const float* vt = V + t * CC * NT;
          for (int c = 0; c < cn; ++c) {
            const VEC w = WVLOAD(c, ut);
#pragma unroll
            for (int j = 0; j < NT; ++j) acc[k][j] = fma((VEC)(vt[c * NT + j]), w, acc[k][j]);
          }
        }
      }
      barrier(CLK_LOCAL_MEM_FENCE);  // V is overwritten by the next chunk
    }
#pragma unroll
    for (int k = 0; k < ITEMS; ++k) {
      const int p = lid + k * LWS;
      const int t = p / KCB;
      const int cbl = p - t * KCB;
      if (p < NPOS * KCB) {
        __local float* mt = M + (t * KC + cbl * COB) * NT;
#pragma unroll
        for (int j = 0; j < NT; ++j) {
          float a[COB];
          VSTORE(acc[k][j], 0, a);
#pragma unroll
          for (int c = 0; c < COB; ++c) mt[c * NT + j] = a[c];
        }
      }
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int p = lid; p < KC * NT; p += LWS) {  // (channel, tile) pairs
      const int c = p / NT;
      if (co0 + c < Cout)
        wino_output_tile(M + c * NT, KC * NT, co0 + c, p - c * NT, bias, res, out, D, H, W, tz, ty, tx0, act, has_res);
    }
    barrier(CLK_LOCAL_MEM_FENCE);  // M (and V) are reused by the next output chunk
  }
}
#endif
