// Shared by every kernel file that applies an activation (conv2d.cl, elementwise.cl, conv3d.cl,
// deconv3d.cl, conv3d_winograd.cl): the one definition of the activations. Not a program of its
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

inline float apply_act(float v, int act) { ACT_SWITCH(float, v, act) }
