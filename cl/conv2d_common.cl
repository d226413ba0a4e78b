// Shared by the 2D convolution programs (conv2d_dense.cl, conv2d_pointwise.cl, conv2d_depthwise.cl,
// im2col2d.cl; float32, NCHW, batch 1, padding (K-1)/2): the build options, the pixel vector type, the
// masked loads and the epilogue. Needs common.cl before it. Not a program of its own: the build
// (cmake/embed_cl.cmake) pastes it where a kernel file includes it by name.
//
// Build options (all optional, defaults below):
//   -DK=<kernel size>  -DSTRIDE=<1|2>
//   -DVW=<1|4|8>       pixels per vector (explicit SIMD; 1 = scalar, for GPUs)
//   -DXV=<n>           vectors per work-item along x (register tile: VW*XV pixels)
//   -DCOUT_T=<n>       output channels per work-item (register tile), dense / pointwise only
//   -DACT=<0..4>       activation: 0 none, 1 ReLU, 2 LeakyReLU(0.01), 3 SiLU, 4 sigmoid
//   -DHAS_RESIDUAL=1   out = act(conv + bias + residual)
//   -DHAS_SCALE=1      the input is multiplied per input channel by scale[ci] (SE, fused)
//   -DCHV=1 -DXB=<n>   dense only (CPUs): the channel-vector variant (conv2d_dense.cl)
//   -DPACKED=0|1       pointwise only: the input repacked by pack_pixels (conv2d_pointwise.cl)
//
// Every kernel computes out = act(conv(in * scale) + bias + residual).
// Work-items whose register tile lies entirely inside the image take a fast path without bounds
// checks; the others (borders, the right-hand tail) check every element. Global sizes may be rounded
// up by the runtime: every kernel guards its range.
//
// Dense weight layout (conv2d_dense, conv2d_pointwise): [ceil(Cout/COUT_T)][Cin][K][K][COUT_T], zero
// padded in the last block, so the COUT_T weights of one tap are contiguous and uniform over the
// work-items of a work-group. Depthwise layout: [C][K][K] (PyTorch's). Bias: Cout floats (padded to a
// multiple of COUT_T for the dense kernels).

#ifndef K
#define K 3
#endif
#ifndef STRIDE
#define STRIDE 1
#endif
#ifndef VW
#define VW 8
#endif
#ifndef XV
#define XV 2
#endif
#ifndef COUT_T
#define COUT_T 4
#endif
#ifndef ACT
#define ACT 0
#endif
#ifndef HAS_RESIDUAL
#define HAS_RESIDUAL 0
#endif
#ifndef HAS_SCALE
#define HAS_SCALE 0
#endif

#define PAD ((K - 1) / 2)
#define TILE (VW * XV)

#if STRIDE != 1 && STRIDE != 2
#error "STRIDE must be 1 or 2"
#endif

#if VW == 1
typedef float vec_t;
#define VLOAD(p) (*(p))
#define VSTORE(v, p) (*(p) = (v))
#define VLOADS(p) (*(p))
#elif VW == 4
typedef float4 vec_t;
#define VLOAD(p) vload4(0, (p))
#define VSTORE(v, p) vstore4((v), 0, (p))
#if STRIDE == 1
#define VLOADS(p) vload4(0, (p))
#else
#define VLOADS(p) (vload8(0, (p)).even)
#endif
#elif VW == 8
typedef float8 vec_t;
#define VLOAD(p) vload8(0, (p))
#define VSTORE(v, p) vstore8((v), 0, (p))
#if STRIDE == 1
#define VLOADS(p) vload8(0, (p))
#else
#define VLOADS(p) (vload16(0, (p)).even)
#endif
#else
#error "VW must be 1, 4 or 8"
#endif

// ACT is a build option, so the activation's switch (common.cl) folds away.
static inline vec_t actv(vec_t v) { ACT_SWITCH(vec_t, v, ACT) }

// VW pixels of one input row, starting at input column ix (step STRIDE), zero outside [0, W).
// `row` points at column 0 of that row; `off` is the element offset of column ix from the start of
// the tensor, `total` its element count. When the whole vector read lies inside the tensor (only the
// first and last rows of the tensor can fail this), it is one vector load whose lanes outside the
// row are zeroed with a select; otherwise the lanes are read one by one.
#if VW == 1
static inline float load_masked(__global const float* row, int ix, int W, int off, int total) {
  return (ix >= 0 && ix < W) ? row[ix] : 0.0f;
}
#else
#if VW == 4
typedef int4 ivec_t;
#define IOTA ((int4)(0, 1, 2, 3))
#else
typedef int8 ivec_t;
#define IOTA ((int8)(0, 1, 2, 3, 4, 5, 6, 7))
#endif
static inline vec_t load_masked(__global const float* row, int ix, int W, int off, int total) {
  const ivec_t col = (ivec_t)(ix) + IOTA * STRIDE;
  const ivec_t inside = (col >= (ivec_t)(0)) & (col < (ivec_t)(W));
  if (off >= 0 && off + VW * STRIDE <= total) return select((vec_t)(0.0f), VLOADS(row + ix), inside);
  float t[VW];
#pragma unroll
  for (int j = 0; j < VW; ++j) {
    const int c = ix + j * STRIDE;
    t[j] = (c >= 0 && c < W) ? row[c] : 0.0f;
  }
#if VW == 4
  return vload4(0, t);
#else
  return vload8(0, t);
#endif
}
#endif

// VW values at p[0..VW-1], only those with index < n (others 0).
static inline vec_t load_tail(__global const float* p, int n) {
  float t[VW];
#pragma unroll
  for (int j = 0; j < VW; ++j) t[j] = j < n ? p[j] : 0.0f;
#if VW == 1
  return t[0];
#elif VW == 4
  return vload4(0, t);
#else
  return vload8(0, t);
#endif
}

static inline void store_tail(vec_t v, __global float* p, int n) {
  float t[VW];
#if VW == 1
  t[0] = v;
#elif VW == 4
  vstore4(v, 0, t);
#else
  vstore8(v, 0, t);
#endif
#pragma unroll
  for (int j = 0; j < VW; ++j)
    if (j < n) p[j] = t[j];
}

// Adds bias (+ residual), applies the activation and stores XV vectors of one output row at x0.
// `n` = number of valid pixels from x0 (>= TILE on the fast path).
static inline void epilogue(vec_t* acc, float b, __global const float* res, __global float* out, int n) {
#pragma unroll
  for (int j = 0; j < XV; ++j) {
    vec_t v = acc[j] + b;
    const int rem = n - j * VW;
    if (rem >= VW) {
#if HAS_RESIDUAL
      v += VLOAD(res + j * VW);
#endif
      VSTORE(actv(v), out + j * VW);
    } else if (rem > 0) {
#if HAS_RESIDUAL
      v += load_tail(res + j * VW, rem);
#endif
      store_tail(actv(v), out + j * VW, rem);
    }
  }
}

// acc[o][j] += w[o] * v[j] for the COUT_T output channels o of one tap (their weights w[0..COUT_T-1])
// and the XV input vectors v[j] (the dense and pointwise kernels' register tile).
#define FMA_TILE(acc, w, v)                                                                     \
  _Pragma("unroll") for (int o = 0; o < COUT_T; ++o) {                                          \
    const float wo = (w)[o];                                                                    \
    _Pragma("unroll") for (int j = 0; j < XV; ++j) acc[o][j] = fma((vec_t)(wo), v[j], acc[o][j]); \
  }
