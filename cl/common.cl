// Shared by every kernel file that applies an activation (the conv2d_*.cl, im2col*.cl and conv3d*.cl
// files, elementwise.cl, deconv3d.cl): the one definition of the activations. Not a program of its
// own: the build (cmake/embed_cl.cmake) pastes it where a kernel file includes it by name.
//
// Activation codes (the host's ops::act_code, src/ops/op_util.hpp): 0 None, 1 ReLU, 2 LeakyReLU
// (slope 0.01), 3 SiLU x*sigmoid(x), 4 Sigmoid. `act` is a compile-time constant (-DACT, conv2d and
// elementwise: the switch folds away) or a runtime argument (the 3D kernels: one uniform branch per
// output value costs nothing next to the convolution and keeps the number of programs small).

// The body of an activation function on a value `v` of type T (float or a float vector); T's
// comparisons give the lane masks of select().
#define ACT_SWITCH(T, v, act)                            \
  switch (act) {                                         \
    case 1:                                              \
      return fmax((v), (T)(0.0f));                       \
    case 2:                                              \
      return select((v) * 0.01f, (v), (v) >= (T)(0.0f)); \
    case 3:                                              \
      return (v) / ((T)(1.0f) + exp(-(v)));              \
    case 4:                                              \
      return (T)(1.0f) / ((T)(1.0f) + exp(-(v)));        \
    default:                                             \
      return (v);                                        \
  }

static inline float apply_act(float v, int act) { ACT_SWITCH(float, v, act) }

// Storage precision of the 3D part (ModelOptions::precision; docs/design.md, "Precision"). With
// -DDV_HALF=1 the volumes and the 3D weights are stored as half and converted to float at every
// load and store (vload_half / vstore_half_rte: core OpenCL, no cl_khr_fp16 needed; a half value is
// never held in a variable, only behind a pointer); all arithmetic stays float. Without it (the
// default) these macros are plain float accesses, so the fp32 kernels are unchanged.
//   DV_T           the element type behind a storage pointer (half or float)
//   DV_LD(p, i)    element i of p as a float;  DV_ST(p, i, v): stores the float v as element i
//   DV_LDn(i, p)   floatn from elements n*i .. n*i+n-1 (n = 4, 8, 16), as vloadn
//   DV_STn(v, i, p) the floatn v into elements n*i .., as vstoren
//   DV_LDUn / DV_STUn: the same for addresses aligned to one element only (PoCL's vload_halfn /
//   vstore_halfn assume an n-element alignment: unaligned row offsets crashed its vectorized code).
#ifndef DV_HALF
#define DV_HALF 0
#endif
#if DV_HALF
#define DV_T half
#define DV_LD(p, i) vload_half((i), (p))
#define DV_ST(p, i, v) vstore_half_rte((v), (i), (p))
#define DV_LD4(i, p) vload_half4((i), (p))
#define DV_LD8(i, p) vload_half8((i), (p))
#define DV_LD16(i, p) vload_half16((i), (p))
#define DV_ST4(v, i, p) vstore_half4_rte((v), (i), (p))
#define DV_ST8(v, i, p) vstore_half8_rte((v), (i), (p))
#define DV_ST16(v, i, p) vstore_half16_rte((v), (i), (p))
static inline float4 dv_ldu4(size_t i, __global const half* p) {
  p += 4 * i;
  return (float4)(vload_half(0, p), vload_half(1, p), vload_half(2, p), vload_half(3, p));
}
static inline float8 dv_ldu8(size_t i, __global const half* p) { return (float8)(dv_ldu4(2 * i, p), dv_ldu4(2 * i + 1, p)); }
static inline float16 dv_ldu16(size_t i, __global const half* p) { return (float16)(dv_ldu8(2 * i, p), dv_ldu8(2 * i + 1, p)); }
static inline void dv_stu4(float4 v, size_t i, __global half* p) {
  p += 4 * i;
  vstore_half_rte(v.s0, 0, p);
  vstore_half_rte(v.s1, 1, p);
  vstore_half_rte(v.s2, 2, p);
  vstore_half_rte(v.s3, 3, p);
}
static inline void dv_stu8(float8 v, size_t i, __global half* p) {
  dv_stu4(v.lo, 2 * i, p);
  dv_stu4(v.hi, 2 * i + 1, p);
}
static inline void dv_stu16(float16 v, size_t i, __global half* p) {
  dv_stu8(v.lo, 2 * i, p);
  dv_stu8(v.hi, 2 * i + 1, p);
}
#define DV_LDU4 dv_ldu4
#define DV_LDU8 dv_ldu8
#define DV_LDU16 dv_ldu16
#define DV_STU4 dv_stu4
#define DV_STU8 dv_stu8
#define DV_STU16 dv_stu16
#else
#define DV_T float
#define DV_LD(p, i) ((p)[i])
#define DV_ST(p, i, v) ((p)[i] = (v))
#define DV_LD4(i, p) vload4((i), (p))
#define DV_LD8(i, p) vload8((i), (p))
#define DV_LD16(i, p) vload16((i), (p))
#define DV_ST4(v, i, p) vstore4((v), (i), (p))
#define DV_ST8(v, i, p) vstore8((v), (i), (p))
#define DV_ST16(v, i, p) vstore16((v), (i), (p))
#define DV_LDU4 vload4
#define DV_LDU8 vload8
#define DV_LDU16 vload16
#define DV_STU4 vstore4
#define DV_STU8 vstore8
#define DV_STU16 vstore16
#endif
