// The CLBlast path of the 2D convolution (src/ops/conv2d.cpp, DVANET_CONV2D=clblast): im2col builds
// the column matrix of a chunk of output pixels, CLBlast's SGEMM multiplies the plain
// [cout][cin*K*K] weights with it, and bias_act adds the bias (and residual) and applies the
// activation. Options: conv2d_common.cl (K, STRIDE, ACT, HAS_RESIDUAL, HAS_SCALE).

#include "common.cl"
#include "conv2d_common.cl"

// im2col for the n output pixels q0..q0+n-1 (flattened y*Wo+x):
// col[(ci*K + ky)*K + kx][q - q0] = in(ci, y*S + ky - PAD, x*S + kx - PAD) * scale[ci], 0 outside.
// global = {n, Cin*K*K}.
__kernel void im2col(__global const float* restrict in, __global const float* restrict scale,
                     __global float* restrict col, int Cin, int H, int W, int Wo, int q0, int n) {
  const int i = get_global_id(0), r = get_global_id(1);
  if (i >= n || r >= Cin * K * K) return;
  const int kx = r % K, ky = (r / K) % K, ci = r / (K * K);
  const int q = q0 + i;
  const int oy = q / Wo, ox = q % Wo;
  const int iy = oy * STRIDE + ky - PAD, ix = ox * STRIDE + kx - PAD;
  float v = 0.0f;
  if (iy >= 0 && iy < H && ix >= 0 && ix < W) {
    v = in[((size_t)ci * H + iy) * W + ix];
#if HAS_SCALE
    v *= scale[ci];
#endif
  }
  col[(size_t)r * n + i] = v;
}

// In-place epilogue over the GEMM result: out = act(out + bias[c] + residual). global = {P, C}.
__kernel void bias_act(__global float* restrict out, __global const float* restrict bias,
                       __global const float* restrict res, int P, int C) {
  const int p = get_global_id(0), c = get_global_id(1);
  if (p >= P || c >= C) return;
  const size_t i = (size_t)c * P + p;
  float v = out[i] + bias[c];
#if HAS_RESIDUAL
  v += res[i];
#endif
  out[i] = apply_act(v, ACT);
}
