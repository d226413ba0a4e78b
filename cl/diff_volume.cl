// Group-wise difference volume:
//   V(g,d,y,x) = (1/CPG) * sum_{c in group g} (FL(c,y,x) - FR(c,y,x-d))   for x >= d, else 0,
// channel c in group c / CPG; then V *= att(g,y,x) with -DHAS_ATT=1.
// FL, FR {C,h,w}; att {G,h,w}; out {G,D,h,w}. global = {ceil(w / VX), h, G}; each work-item loops
// over d for VX consecutive x positions.
// -DVX=1 (GPUs): one position per work-item, neighbouring work-items on neighbouring addresses.
// -DVX=4|8|16 (CPUs): the positions as one vector (loads and stores of whole vectors, the sums in
// its lanes: the same operations per position in the same order as VX=1, so the same bits); a
// vector that is cut by the row's end or by x < d takes the per-position path.
// -DDV_HALF=1: out stored as half (common.cl); the features and att stay float.
#include "common.cl"
#ifndef HAS_ATT
#define HAS_ATT 0
#endif
#ifndef VX
#define VX 1
#endif

// One output value at (x, d) from the pointers at x (l, r: channel 0 of the group; a: att).
static inline float dv_value(__global const float* l, __global const float* r, __global const float* a, int CPG,
                             size_t plane, int x, int d) {
  if (x < d) return 0.0f;
  __global const float* rd = r - d;  // FR(., y, x - d), inside the row since x >= d
  float s = 0.0f;
  for (int c = 0; c < CPG; ++c) s += l[c * plane] - rd[c * plane];
  float v = s / (float)CPG;
#if HAS_ATT
  v *= a[0];
#endif
  return v;
}

#if VX == 4
#define VXT float4
#define VXLOAD vload4
#define VXSTORE DV_STU4
#elif VX == 8
#define VXT float8
#define VXLOAD vload8
#define VXSTORE DV_STU8
#elif VX == 16
#define VXT float16
#define VXLOAD vload16
#define VXSTORE DV_STU16
#elif VX != 1
#error "VX must be 1, 4, 8 or 16"
#endif

__kernel void diff_volume(__global const float* restrict fl, __global const float* restrict fr,
                          __global const float* restrict att, __global DV_T* restrict out, int G, int CPG, int D,
                          int h, int w) {
  const int x0 = get_global_id(0) * VX, y = get_global_id(1), g = get_global_id(2);
  if (x0 >= w || y >= h || g >= G) return;
  const size_t plane = (size_t)h * w;
  const size_t pix = (size_t)y * w + x0;
  __global const float* l = fl + (size_t)g * CPG * plane + pix;
  __global const float* r = fr + (size_t)g * CPG * plane + pix;
  __global const float* a = att + (size_t)g * plane + pix;
  __global DV_T* o = out + (size_t)g * D * plane + pix;
#if VX == 1
  for (int d = 0; d < D; ++d) DV_ST(o, d * plane, dv_value(l, r, a, CPG, plane, x0, d));
#else
  const bool full = x0 + VX <= w;
#if HAS_ATT
  const VXT av = full ? VXLOAD(0, a) : (VXT)(0.0f);
#endif
  for (int d = 0; d < D; ++d) {
    if (full && x0 >= d) {
      __global const float* rd = r - d;
      VXT s = (VXT)(0.0f);
      for (int c = 0; c < CPG; ++c) s += VXLOAD(0, l + c * plane) - VXLOAD(0, rd + c * plane);
      VXT v = s / (float)CPG;
#if HAS_ATT
      v *= av;
#endif
      VXSTORE(v, 0, o + d * plane);
    } else if (full && x0 + VX <= d) {
      VXSTORE((VXT)(0.0f), 0, o + d * plane);
    } else {
      for (int i = 0; i < VX && x0 + i < w; ++i) DV_ST(o, d * plane + i, dv_value(l + i, r + i, a + i, CPG, plane, x0 + i, d));
    }
  }
#endif
}
