// Windowed multi-head attention of the hourglass (docs/design.md, "Windowed attention"), the part between the qkv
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
// USE_LOCAL=1 (GPUs): the work-group stages k and v (transposed) and the padded flags in local
// memory behind one barrier; each work-item then takes the keys one at a time in two passes (max,
// then exponentials and sums), holding only scalars (GPU compilers put the float8 logit array of
// the CPU form in scratch memory: tools/gpu/compile_matrix.py). USE_LOCAL=0 (CPUs): no barrier;
// each work-item reads the window's k and v rows straight from qkv (they stay in cache across the
// work-group), because PoCL turns values live across a barrier into per-work-item memory arrays,
// which is several times slower; keys are processed 8 at a time as float8 lanes (keys 8i..8i+7 are
// two rows of 4 tokens), so the logits, the exponentials and the weighted sums vectorize.
// Options: -DHD=<head_dim> (8) -DUSE_LOCAL=0|1 -DDV_HALF=0|1 (qkv and out stored as half, common.cl)

#include "common.cl"

#ifndef HD
#define HD 8
#endif
#ifndef USE_LOCAL
#define USE_LOCAL 1
#endif
#define WT 64  // tokens per 4x4x4 window

__kernel __attribute__((reqd_work_group_size(WT, 1, 1))) void attn_window(
    __global const DV_T* restrict qkv, __global DV_T* restrict out, int C, int D, int H, int W, int Hp, int Wp,
    int mask_on, float scale) {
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
  const float mine = (y >= H || x >= W) ? 1.0f : 0.0f;
  float q[HD];

#if USE_LOCAL
  __local float kt[HD * WT];  // kt[j*WT + s]: element j of key s
  __local float vt[HD * WT];
  __local float pf[WT];       // padded flag of token s (0 or 1)
  if (valid) {
#pragma unroll
    for (int j = 0; j < HD; ++j) {
      const int ch = head * HD + j;
      q[j] = DV_LD(qkv, ch * plane + off);
      kt[j * WT + t] = DV_LD(qkv, (C + ch) * plane + off);
      vt[j * WT + t] = DV_LD(qkv, (2 * C + ch) * plane + off);
    }
  }
  pf[t] = mine;
  barrier(CLK_LOCAL_MEM_FENCE);
  if (!valid) return;
  // One key at a time, two passes (the maximum logit, then the exponentials and the weighted sum),
  // the logits recomputed in the second pass (HD fmas each) instead of kept: the work-item holds
  // q, acc and two scalars in registers (no private array indexed by a loop variable, which GPU
  // compilers place in scratch / local memory). Every work-item of the group reads the same key
  // at the same time: one local-memory broadcast per load.
  const float mask_scale = mask_on ? -1000.0f : 0.0f;
  float m = -INFINITY;
  for (int s = 0; s < WT; ++s) {
    float dot = 0.0f;
#pragma unroll
    for (int j = 0; j < HD; ++j) dot = fma(q[j], kt[j * WT + s], dot);
    m = fmax(m, dot * scale + mask_scale * fabs(pf[s] - mine));
  }
  float sum = 0.0f;
  float acc[HD];
#pragma unroll
  for (int j = 0; j < HD; ++j) acc[j] = 0.0f;
  for (int s = 0; s < WT; ++s) {
    float dot = 0.0f;
#pragma unroll
    for (int j = 0; j < HD; ++j) dot = fma(q[j], kt[j * WT + s], dot);
    const float e = exp(dot * scale + mask_scale * fabs(pf[s] - mine) - m);
    sum += e;
#pragma unroll
    for (int j = 0; j < HD; ++j) acc[j] = fma(e, vt[j * WT + s], acc[j]);
  }
  if (y < H && x < W) {
    const float inv = 1.0f / sum;
    const int oplane = D * H * W;
    const int o = (z * H + y) * W + x;
#pragma unroll
    for (int j = 0; j < HD; ++j) DV_ST(out, (head * HD + j) * oplane + o, acc[j] * inv);
  }
#else
  if (!valid) return;
  for (int j = 0; j < HD; ++j) q[j] = DV_LD(qkv, (head * HD + j) * plane + off);
  // keys 8*s8 .. 8*s8+7: plane z = wz*4 + s8/2, rows wy*4 + (2*s8)%4 and the next, columns wx*4 .. +3
  __global const DV_T* kbase = qkv + (C + head * HD) * plane + wx * 4;
  __global const DV_T* vbase = qkv + (2 * C + head * HD) * plane + wx * 4;
#define ROW8(s8) (((wz * 4 + ((s8) >> 1)) * Hp + wy * 4 + ((2 * (s8)) & 3)) * Wp)
#define KEYS8(j, s8) \
  (float8)(DV_LD4(0, kbase + (j) * plane + ROW8(s8)), DV_LD4(0, kbase + (j) * plane + ROW8(s8) + Wp))
#define VALS8(j, s8) \
  (float8)(DV_LD4(0, vbase + (j) * plane + ROW8(s8)), DV_LD4(0, vbase + (j) * plane + ROW8(s8) + Wp))
  const float4 xpad = fabs(convert_float4((int4)(wx * 4) + (int4)(0, 1, 2, 3) >= (int4)(W)));
#define FLAGS8(s8)                                                                                   \
  (float8)(fmax(xpad, (float4)((wy * 4 + ((2 * (s8)) & 3)) >= H ? 1.0f : 0.0f)),                  \
           fmax(xpad, (float4)((wy * 4 + ((2 * (s8)) & 3) + 1) >= H ? 1.0f : 0.0f)))

  // -1000 where the flags differ (|flag_s - flag_t| is exactly 0 or 1).
  const float mask_scale = mask_on ? -1000.0f : 0.0f;
  float8 l[WT / 8];
  float8 m8 = (float8)(-INFINITY);
  for (int s8 = 0; s8 < WT / 8; ++s8) {
    float8 dot = (float8)(0.0f);
#pragma unroll
    for (int j = 0; j < HD; ++j) dot = fma((float8)(q[j]), KEYS8(j, s8), dot);
    const float8 li = dot * scale + mask_scale * fabs(FLAGS8(s8) - mine);
    l[s8] = li;
    m8 = fmax(m8, li);
  }
  const float4 m4 = fmax(m8.lo, m8.hi);
  const float2 m2 = fmax(m4.lo, m4.hi);
  const float m = fmax(m2.lo, m2.hi);
  float8 sum8 = (float8)(0.0f);
  float8 acc[HD];
#pragma unroll
  for (int j = 0; j < HD; ++j) acc[j] = (float8)(0.0f);
  for (int s8 = 0; s8 < WT / 8; ++s8) {
    const float8 e = exp(l[s8] - m);
    sum8 += e;
#pragma unroll
    for (int j = 0; j < HD; ++j) acc[j] = fma(e, VALS8(j, s8), acc[j]);
  }
  if (y < H && x < W) {
    const float4 s4 = sum8.lo + sum8.hi;
    const float2 s2 = s4.lo + s4.hi;
    const float inv = 1.0f / (s2.lo + s2.hi);
    const int oplane = D * H * W;
    const int o = (z * H + y) * W + x;
#pragma unroll
    for (int j = 0; j < HD; ++j) {
      const float4 a4 = acc[j].lo + acc[j].hi;
      const float2 a2 = a4.lo + a4.hi;
      DV_ST(out, (head * HD + j) * oplane + o, (a2.lo + a2.hi) * inv);
    }
  }
#endif
}
