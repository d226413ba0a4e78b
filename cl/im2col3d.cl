// The CLBlast path of the 3D convolution (src/ops/conv3d.cpp, DVANET_CONV3D=clblast): im2col3d builds
// the column matrix of a chunk of output pixels, CLBlast's SGEMM multiplies the plain [cout][cin*K^3]
// weights with it, and conv3d_bias_act adds the bias (and residual) and applies the activation.
// Options: -DK=1|3 -DSTRIDE=1|2 (float storage only).

#include "common.cl"

#define PAD ((K - 1) / 2)
#define KKK (K * K * K)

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
