// Shared by the 3D convolution kernels (conv3d.cl, deconv3d.cl, conv3d_winograd.cl): the output
// channel vector type for -DCOB and the runtime activation. Not a program of its own: the build
// (cmake/embed_cl.cmake) pastes it where a kernel file says #include "conv3d_common.cl".

#if COB == 1
#define VEC float
#define VLOAD(i, p) ((p)[i])
#define VSTORE(v, i, p) ((p)[i] = (v))
#elif COB == 4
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
#error "COB must be 1, 4, 8 or 16"
#endif

// act: 0 None, 1 ReLU, 2 LeakyReLU (0.01), 3 SiLU, 4 Sigmoid (a runtime argument: one branch per
// output value costs nothing next to the convolution, and it keeps the number of programs small).
inline float apply_act(float v, int act) {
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
