// Elementwise activations. -DACT=<0..4>: 0 none (copy), 1 ReLU, 2 LeakyReLU(0.01), 3 SiLU x*sigmoid(x),
// 4 sigmoid. global = {n} (may be rounded up: guarded).
#ifndef ACT
#define ACT 0
#endif

#include "common.cl"

__kernel void activation(__global const float* restrict in, __global float* restrict out, int n) {
  const int i = get_global_id(0);
  if (i < n) out[i] = apply_act(in[i], ACT);
}

// In place (in == out is not allowed with restrict pointers above).
__kernel void activation_inplace(__global float* x, int n) {
  const int i = get_global_id(0);
  if (i < n) x[i] = apply_act(x[i], ACT);
}
