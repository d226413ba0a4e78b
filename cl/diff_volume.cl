// Group-wise difference volume:
//   V(g,d,y,x) = (1/CPG) * sum_{c in group g} (FL(c,y,x) - FR(c,y,x-d))   for x >= d, else 0,
// channel c in group c / CPG; then V *= att(g,y,x) with -DHAS_ATT=1.
// FL, FR {C,h,w}; att {G,h,w}; out {G,D,h,w}. global = {w, h, G}; each work-item loops over d.
// -DDV_HALF=1: out stored as half (common.cl); the features and att stay float.
#include "common.cl"
#ifndef HAS_ATT
#define HAS_ATT 0
#endif

__kernel void diff_volume(__global const float* restrict fl, __global const float* restrict fr,
                          __global const float* restrict att, __global DV_T* restrict out, int G, int CPG, int D,
                          int h, int w) {
  const int x = get_global_id(0), y = get_global_id(1), g = get_global_id(2);
  if (x >= w || y >= h || g >= G) return;
  const size_t plane = (size_t)h * w;
  const size_t pix = (size_t)y * w + x;
  __global const float* l = fl + (size_t)g * CPG * plane + pix;
  __global const float* r = fr + (size_t)g * CPG * plane + pix;
#if HAS_ATT
  const float a = att[(size_t)g * plane + pix];
#endif
  __global DV_T* o = out + (size_t)g * D * plane + pix;
  for (int d = 0; d < D; ++d) {
    float v = 0.0f;
    if (x >= d) {
      __global const float* rd = r - d;  // FR(., y, x - d), inside the row since x >= d
      float s = 0.0f;
      for (int c = 0; c < CPG; ++c) s += l[c * plane] - rd[c * plane];
      v = s / (float)CPG;
#if HAS_ATT
      v *= a;
#endif
    }
    DV_ST(o, d * plane, v);
  }
}
