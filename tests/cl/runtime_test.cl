// The test suite's own program (embedded into the tests only, not the library; Context::add_programs):
// a trivial kernel that exercises build options and range guards.
#ifdef BREAK_BUILD
#error "BREAK_BUILD is set: this build fails on purpose"
#endif
#ifndef SCALE
#define SCALE 1.0f
#endif
__kernel void add_scaled(__global const float* a, __global const float* b, __global float* out, int n) {
  const int i = get_global_id(0);
  if (i >= n) return;
  out[i] = a[i] + SCALE * b[i];
}
