// Elementwise activations. -DACT=<0..4>: 0 none (copy), 1 ReLU, 2 LeakyReLU(0.01), 3 SiLU x*sigmoid(x),
// 4 sigmoid. global = {n} (may be rounded up: guarded).
#ifndef ACT
#define ACT 0
#endif

inline float act1(float v) {
#if ACT == 1
  return fmax(v, 0.0f);
#elif ACT == 2
  return v >= 0.0f ? v : 0.01f * v;
#elif ACT == 3
  return v / (1.0f + exp(-v));
#elif ACT == 4
  return 1.0f / (1.0f + exp(-v));
#else
  return v;
#endif
}

__kernel void activation(__global const float* restrict in, __global float* restrict out, int n) {
  const int i = get_global_id(0);
  if (i < n) out[i] = act1(in[i]);
}

// In place (in == out is not allowed with restrict pointers above).
__kernel void activation_inplace(__global float* x, int n) {
  const int i = get_global_id(0);
  if (i < n) x[i] = act1(x[i]);
}
