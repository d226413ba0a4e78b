// 3x3x3 convolution, stride 1, padding 1, by Winograd F(2x2x2, 3x3x3):
//   Y = A^T [ U (.) (B^T d B) ] A  along each of the three axes, with
//   B^T = [1 0 -1 0; 0 1 1 0; 0 -1 1 0; 0 1 0 -1],  A^T = [1 1 1 0; 0 1 -1 -1],
//   U = G g G^T (G = [1 0 0; .5 .5 .5; .5 -.5 .5; 0 0 1]) computed on the host in double.
// 64 multiplies per 2x2x2 output tile and channel pair instead of 216 (3.375x fewer).
//   out = act(conv3d(in) + bias [+ residual]), residual may be `out` itself (each output is read and
//   written by the same work-item).
//
// One work-group = NT consecutive tiles along x of one (tile z, tile y) row, LWS work-items, three
// phases separated by barriers, all through local memory (no global scratch, one launch per layer):
//   1. input transform:  V[t][ci][j] = (B^T d B)_t of the 4x4x4 input patch of tile j, channel ci
//   2. products:         M[t][co][j] = sum_ci U[t][co][ci] V[t][ci][j]   (COB channels x NT tiles
//                        per (t, channel block), one OpenCL vector per tile: the GEMM register tile)
//   3. output transform: the 2x2x2 outputs of tile j, channel co, from M[0..63][co][j].
// Weights U are laid out [64][Cout/COB][Cin][COB] (output channels padded with zeros to COB).
//
// Options: -DCOB=4|8|16 -DLWS=<work-group size>; NT is 4 (the transforms' vector lanes).
// Global range: {ceil(ntx/NT) * LWS, nty, ntz}, local {LWS, 1, 1}; ntx = ceil(W/2) etc.
// Local memory: 64 * NT * (Cin + Cout/COB*COB) floats, passed by the host (clSetKernelArg NULL).

#ifndef COB
#define COB 16
#endif
#define NT 4  // tiles per work-group: the float4 lanes of the transforms
#ifndef LWS
#define LWS 128
#endif

#if COB == 4
#define VEC float4
#define VLOAD vload4
#define VSTORE vstore4
#elif COB == 8
#define VEC float8
#define VLOAD vload8
#define VSTORE vstore8
#elif COB == 16
#define VEC float16
#define VLOAD vload16
#define VSTORE vstore16
#else
#error "COB must be 4, 8 or 16"
#endif

// act: 0 None, 1 ReLU, 2 LeakyReLU (0.01), 3 SiLU, 4 Sigmoid.
inline float wino_act(float v, int act) {
  switch (act) {
    case 1:
      return fmax(v, 0.0f);
    case 2:
      return v > 0.0f ? v : 0.01f * v;
    case 3:
      return v / (1.0f + exp(-v));
    case 4:
      return 1.0f / (1.0f + exp(-v));
    default:
      return v;
  }
}

inline float8 wino_act8(float8 v, int act) {
  switch (act) {
    case 1:
      return fmax(v, (float8)(0.0f));
    case 2:
      return select(0.01f * v, v, v > (float8)(0.0f));
    case 3:
      return v / (1.0f + exp(-v));
    case 4:
      return 1.0f / (1.0f + exp(-v));
    default:
      return v;
  }
}

__kernel void conv3d_wino(__global const float* restrict in, __global const float* restrict u,
                          __global const float* restrict bias, __global const float* res,
                          __global float* out, __local float* V, __local float* M, int Cin, int D,
                          int H, int W, int Cout, int act, int has_res) {
  const int lid = get_local_id(0);
  const int tx0 = get_group_id(0) * NT;
  const int ty = get_global_id(1);
  const int tz = get_global_id(2);
  const int ncb = (Cout + COB - 1) / COB;
  const int Coutp = ncb * COB;
  const int plane = H * W;
  const int z0 = 2 * tz - 1, y0 = 2 * ty - 1;

  // 1. Input transform, one input channel (all NT = 4 tiles) per iteration, in float4 vectors whose
  // lanes are the 4 tiles: each input row segment (10 floats) is read once, the x pass splits it
  // into the 4 x components, the y and z passes work on whole vectors, and V is written as vectors.
  for (int ci = lid; ci < Cin; ci += LWS) {
    const int xs = 2 * tx0 - 1;  // first input column of the group
    const bool xin = xs >= 0 && xs + 10 <= W;
    __global const float* src = in + (size_t)ci * D * plane;
    float4 R[4][16];  // [x component c][a * 4 + b]
#pragma unroll
    for (int a = 0; a < 4; ++a) {
      const int z = z0 + a;
#pragma unroll
      for (int b = 0; b < 4; ++b) {
        const int y = y0 + b;
        float d[10];
#pragma unroll
        for (int i = 0; i < 10; ++i) d[i] = 0.0f;
        if (z >= 0 && z < D && y >= 0 && y < H) {
          __global const float* row = src + (size_t)z * plane + y * W + xs;
          if (xin) {
#pragma unroll
            for (int i = 0; i < 10; ++i) d[i] = row[i];
          } else {
#pragma unroll
            for (int i = 0; i < 10; ++i) d[i] = (xs + i >= 0 && xs + i < W) ? row[i] : 0.0f;
          }
        }
        const float4 v0 = (float4)(d[0], d[2], d[4], d[6]), v1 = (float4)(d[1], d[3], d[5], d[7]);
        const float4 v2 = (float4)(d[2], d[4], d[6], d[8]), v3 = (float4)(d[3], d[5], d[7], d[9]);
        R[0][a * 4 + b] = v0 - v2;
        R[1][a * 4 + b] = v1 + v2;
        R[2][a * 4 + b] = v2 - v1;
        R[3][a * 4 + b] = v1 - v3;
      }
    }
#pragma unroll
    for (int c = 0; c < 4; ++c) {
      float4* r = R[c];
#pragma unroll
      for (int a = 0; a < 4; ++a) {  // y pass
        const float4 e0 = r[a * 4] - r[a * 4 + 2], e1 = r[a * 4 + 1] + r[a * 4 + 2];
        const float4 e2 = r[a * 4 + 2] - r[a * 4 + 1], e3 = r[a * 4 + 1] - r[a * 4 + 3];
        r[a * 4] = e0; r[a * 4 + 1] = e1; r[a * 4 + 2] = e2; r[a * 4 + 3] = e3;
      }
#pragma unroll
      for (int b = 0; b < 4; ++b) {  // z pass
        const float4 e0 = r[b] - r[8 + b], e1 = r[4 + b] + r[8 + b];
        const float4 e2 = r[8 + b] - r[4 + b], e3 = r[4 + b] - r[12 + b];
        r[b] = e0; r[4 + b] = e1; r[8 + b] = e2; r[12 + b] = e3;
      }
#pragma unroll
      for (int q = 0; q < 16; ++q) vstore4(r[q], 0, V + ((q * 4 + c) * Cin + ci) * NT);
    }
  }
  barrier(CLK_LOCAL_MEM_FENCE);

  // 2. Products, one (t, channel block) per iteration.
  for (int p = lid; p < 64 * ncb; p += LWS) {
    const int t = p / ncb;
    const int cb = p - t * ncb;
    __global const float* ut = u + (size_t)(t * ncb + cb) * Cin * COB;
    __local const float* vt = V + t * Cin * NT;
    VEC acc[NT];
#pragma unroll
    for (int j = 0; j < NT; ++j) acc[j] = (VEC)(0.0f);
    for (int ci = 0; ci < Cin; ++ci) {
      const VEC w = VLOAD(ci, ut);
#pragma unroll
      for (int j = 0; j < NT; ++j) acc[j] = fma((VEC)(vt[ci * NT + j]), w, acc[j]);
    }
    __local float* mt = M + (t * Coutp + cb * COB) * NT;
#pragma unroll
    for (int j = 0; j < NT; ++j) {
      float a[COB];
      VSTORE(acc[j], 0, a);
#pragma unroll
      for (int c = 0; c < COB; ++c) mt[c * NT + j] = a[c];
    }
  }
  barrier(CLK_LOCAL_MEM_FENCE);

  // 3. Output transform, one output channel (all 4 tiles) per iteration, lanes = tiles: the z and y
  // passes per x component, then the x pass gives the two output columns of every tile, which are
  // interleaved into the row's 8 consecutive outputs.
  for (int co = lid; co < Cout; co += LWS) {
    __local const float* mp = M + co * NT;
    const int ts = Coutp * NT;  // stride between Winograd positions t
    float4 U[4][4];  // [x component c][a' * 2 + b']
#pragma unroll
    for (int c = 0; c < 4; ++c) {
      float4 q[16];
#pragma unroll
      for (int r = 0; r < 16; ++r) q[r] = vload4(0, mp + (r * 4 + c) * ts);
      float4 s[8];  // [a' * 4 + b]
#pragma unroll
      for (int b = 0; b < 4; ++b) {
        s[b] = q[b] + q[4 + b] + q[8 + b];
        s[4 + b] = q[4 + b] - q[8 + b] - q[12 + b];
      }
#pragma unroll
      for (int a = 0; a < 2; ++a) {
        U[c][a * 2] = s[a * 4] + s[a * 4 + 1] + s[a * 4 + 2];
        U[c][a * 2 + 1] = s[a * 4 + 1] - s[a * 4 + 2] - s[a * 4 + 3];
      }
    }
    const float bv = bias[co];
    const int x0 = 2 * tx0;
    const size_t obase = (size_t)co * D * plane;
#pragma unroll
    for (int r = 0; r < 4; ++r) {
      const int z = 2 * tz + r / 2, y = 2 * ty + r % 2;
      if (z >= D || y >= H) continue;
      const float4 o0 = U[0][r] + U[1][r] + U[2][r];  // x = x0 + 2j
      const float4 o1 = U[1][r] - U[2][r] - U[3][r];  // x = x0 + 2j + 1
      float8 o = (float8)(o0.x, o1.x, o0.y, o1.y, o0.z, o1.z, o0.w, o1.w) + (float8)(bv);
      __global float* dst = out + obase + (size_t)z * plane + y * W + x0;
      if (x0 + 8 <= W) {
        if (has_res) o += vload8(0, res + (dst - out));
        vstore8(wino_act8(o, act), 0, dst);
      } else {
        float ov[8];
        vstore8(o, 0, ov);
        for (int i = 0; i < 8 && x0 + i < W; ++i) {
          float v = ov[i];
          if (has_res) v += res[(dst - out) + i];
          dst[i] = wino_act(v, act);
        }
      }
    }
  }
}
