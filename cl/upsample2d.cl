// Bilinear upsampling with align_corners=True and the fused depth regression of the depth branch.
//
// Source coordinate of output index o (PyTorch's align_corners rule): s = o * (n_in - 1) / (n_out - 1)
// (0 when n_out == 1); i0 = floor(s), i1 = min(i0 + 1, n_in - 1), l1 = s - i0, l0 = 1 - l1.
// A run that is a window of a larger frame (a tile of tiled inference) counts o from the frame's
// origin with the frame's scale and subtracts its first source sample `first` (tap): the weights are
// the frame's own, the samples clamped to the window (only its margin, which tiled inference
// discards, reaches past it).

typedef struct {
  int i0, i1;
  float l0, l1;
} Tap;

static inline Tap tap(int o, float scale, int first, int n_in) {
  Tap t;
  const float s = scale * (float)o;
  const int g = min((int)s, first + n_in - 1);
  t.i0 = clamp(g - first, 0, n_in - 1);
  t.i1 = t.i0 + ((t.i0 < n_in - 1) ? 1 : 0);
  t.l1 = s - (float)g;
  t.l0 = 1.0f - t.l1;
  return t;
}

static inline float sample(__global const float* p, int w, Tap ty, Tap tx) {
  __global const float* r0 = p + (size_t)ty.i0 * w;
  __global const float* r1 = p + (size_t)ty.i1 * w;
  return ty.l0 * (tx.l0 * r0[tx.i0] + tx.l1 * r0[tx.i1]) + ty.l1 * (tx.l0 * r1[tx.i0] + tx.l1 * r1[tx.i1]);
}

// in {C,h,w} -> out {C,H,W}. global = {W, H, C}. sy = (h-1)/(H-1), sx = (w-1)/(W-1) (0 for size 1).
__kernel void upsample_bilinear(__global const float* restrict in, __global float* restrict out, int C, int h,
                                int w, int H, int W, float sy, float sx) {
  const int x = get_global_id(0), y = get_global_id(1), c = get_global_id(2);
  if (x >= W || y >= H || c >= C) return;
  const Tap ty = tap(y, sy, 0, h), tx = tap(x, sx, 0, w);
  out[((size_t)c * H + y) * W + x] = sample(in + (size_t)c * h * w, w, ty, tx);
}

// Z(y,x) = sum_c softmax_c(up(F))(c,y,x) * c/(C-1), up = bilinear align_corners {C,h,w} -> {H,W}.
// Two passes over the channels (max, then exp-sums), recomputing the same interpolation. The output
// is the window at (oy, ox) of a frame of scales sy, sx whose source samples start at (so_y, so_x)
// (0s and the run's own scales for a whole frame). global = {W, H}.
__kernel void depth_regression(__global const float* restrict f, __global float* restrict out, int C, int h,
                               int w, int H, int W, float sy, float sx, int oy, int ox, int so_y, int so_x) {
  const int x = get_global_id(0), y = get_global_id(1);
  if (x >= W || y >= H) return;
  const Tap ty = tap(y + oy, sy, so_y, h), tx = tap(x + ox, sx, so_x, w);
  const size_t plane = (size_t)h * w;
  float m = -INFINITY;
  for (int c = 0; c < C; ++c) m = fmax(m, sample(f + c * plane, w, ty, tx));
  float den = 0.0f, num = 0.0f;
  for (int c = 0; c < C; ++c) {
    const float e = exp(sample(f + c * plane, w, ty, tx) - m);
    den += e;
    num += e * (float)c;
  }
  out[(size_t)y * W + x] = C > 1 ? num / (den * (float)(C - 1)) : 0.0f;
}
