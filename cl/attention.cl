// Windowed multi-head attention of the hourglass (spec section 3), the part between the qkv
// projection and final1x1 (both run as 1x1x1 conv3d).
//
// qkv {3C, D, Hp, Wp}: the projection over the zero-padded token grid (Hp, Wp multiples of 4), so
// padded tokens hold the bias; channel t*C + h*HD + j is part t (q, k, v), head h, element j.
// One work-group of 64 work-items per (window, head); work-item i is token i of the window, tokens
// ordered (d, h, w) with w fastest, windows ordered (d, h, w). Writes the cropped result into
// out {C, D, H, W} at channel h*HD + j.
// mask_on: the padded flag of a token is (y >= H || x >= W) in the padded plane; -1000 is added to
// the logit of each (query, key) pair whose flags differ. The host passes mask_on = 1 only when
// both pad_b > 0 and pad_r > 0 (the original code's behaviour).
//
// Options: -DHD=<head_dim> (8)

#ifndef HD
#define HD 8
#endif
#define WT 64  // tokens per 4x4x4 window

__kernel __attribute__((reqd_work_group_size(WT, 1, 1))) void attn_window(
    __global const float* restrict qkv, __global float* restrict out, int C, int D, int H, int W, int Hp, int Wp,
    int mask_on, float scale) {
  __local float ks[WT * HD];
  __local float vs[WT * HD];
  __local int pf[WT];

  const int t = get_local_id(0);
  const int win = get_group_id(0);
  const int head = get_group_id(1);
  const int nwx = Wp / 4, nwy = Hp / 4;
  const int wx = win % nwx;
  const int wy = (win / nwx) % nwy;
  const int wz = win / (nwx * nwy);
  const int z = wz * 4 + (t >> 4);
  const int y = wy * 4 + ((t >> 2) & 3);
  const int x = wx * 4 + (t & 3);
  const bool valid = wz * 4 < D;  // guards a rounded-up range (never with exact launches)

  const int plane = D * Hp * Wp;
  const int off = (z * Hp + y) * Wp + x;
  float q[HD];
  if (valid) {
    for (int j = 0; j < HD; ++j) {
      const int ch = head * HD + j;
      q[j] = qkv[ch * plane + off];
      ks[t * HD + j] = qkv[(C + ch) * plane + off];
      vs[t * HD + j] = qkv[(2 * C + ch) * plane + off];
    }
  }
  const int mine = (y >= H || x >= W) ? 1 : 0;
  pf[t] = mine;
  barrier(CLK_LOCAL_MEM_FENCE);
  if (!valid) return;

  // Pass 1: the row maximum; pass 2: exp, sum and the weighted sum of v.
  float m = -INFINITY;
  for (int s = 0; s < WT; ++s) {
    float d = 0.0f;
#pragma unroll
    for (int j = 0; j < HD; ++j) d = fma(q[j], ks[s * HD + j], d);
    float l = d * scale;
    if (mask_on && pf[s] != mine) l += -1000.0f;
    m = fmax(m, l);
  }
  float sum = 0.0f;
  float acc[HD];
#pragma unroll
  for (int j = 0; j < HD; ++j) acc[j] = 0.0f;
  for (int s = 0; s < WT; ++s) {
    float d = 0.0f;
#pragma unroll
    for (int j = 0; j < HD; ++j) d = fma(q[j], ks[s * HD + j], d);
    float l = d * scale;
    if (mask_on && pf[s] != mine) l += -1000.0f;
    const float e = exp(l - m);
    sum += e;
#pragma unroll
    for (int j = 0; j < HD; ++j) acc[j] = fma(e, vs[s * HD + j], acc[j]);
  }
  if (y < H && x < W) {
    const float inv = 1.0f / sum;
    const int oplane = D * H * W;
    const int o = (z * H + y) * W + x;
    for (int j = 0; j < HD; ++j) out[(head * HD + j) * oplane + o] = acc[j] * inv;
  }
}
