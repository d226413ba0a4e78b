// Squeeze-excitation: scale{C} = sigmoid(fc2(SiLU(fc1(mean_hw(in))))).
// Deterministic: fixed-order sums, no atomics.

#ifndef LS
#define LS 64  // work-group size of se_mean (power of two)
#endif
#ifndef CONTIG
// 0: work-item l sums elements l, l + LS, ... (GPUs: coalesced); 1: each work-item sums a contiguous
// chunk; 2: the same in float8 vectors, the tail of HW % 8 elements by work-item 0 (CPUs).
#define CONTIG 1
#endif
#ifndef SQ
#define SQ 8  // squeezed channels (fc1 outputs)
#endif

// One work-group of LS work-items per channel: global = {LS, C}, local = {LS, 1}.
// means[c] = sum over H*W of in(c, .) / (H*W).
__kernel void se_mean(__global const float* restrict in, __global float* restrict means, int C, int HW) {
  __local float red[LS];
  const int lid = get_local_id(0), c = get_global_id(1);
  float s = 0.0f;
  if (c < C) {
    __global const float* p = in + (size_t)c * HW;
#if CONTIG == 2
    const int nv = HW / 8, chunk = (nv + LS - 1) / LS;
    const int v0 = lid * chunk, v1 = min(nv, v0 + chunk);
    float8 s8 = (float8)(0.0f);
    for (int v = v0; v < v1; ++v) s8 += vload8(v, p);
    const float4 s4 = s8.lo + s8.hi;
    const float2 s2 = s4.lo + s4.hi;
    s = s2.lo + s2.hi;
    if (lid == 0)
      for (int i = nv * 8; i < HW; ++i) s += p[i];
#elif CONTIG
    const int chunk = (HW + LS - 1) / LS;
    const int i0 = lid * chunk, i1 = min(HW, i0 + chunk);
    for (int i = i0; i < i1; ++i) s += p[i];
#else
    for (int i = lid; i < HW; i += LS) s += p[i];
#endif
  }
  red[lid] = s;
  barrier(CLK_LOCAL_MEM_FENCE);
  for (int w = LS / 2; w > 0; w >>= 1) {
    if (lid < w) red[lid] += red[lid + w];
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  if (lid == 0 && c < C) means[c] = red[0] / (float)HW;
}

// A tile's share of the whole frame's means (tiled inference): one work-group of LS work-items per
// channel as se_mean; share[off + c] = sum of in(c, .) over rows [y0, y1), columns [x0, x1) of the
// W-wide plane, divided by `count`. Work-item l sums rows y0 + l, y0 + l + LS, ...; fixed order.
__kernel void se_window_share(__global const float* restrict in, __global float* restrict share, int off, int C,
                              int H, int W, int y0, int y1, int x0, int x1, float count) {
  __local float red[LS];
  const int lid = get_local_id(0), c = get_global_id(1);
  float s = 0.0f;
  if (c < C)
    for (int y = y0 + lid; y < y1; y += LS) {
      __global const float* p = in + ((size_t)c * H + y) * W;
      for (int x = x0; x < x1; ++x) s += p[x];
    }
  red[lid] = s;
  barrier(CLK_LOCAL_MEM_FENCE);
  for (int w = LS / 2; w > 0; w >>= 1) {
    if (lid < w) red[lid] += red[lid + w];
    barrier(CLK_LOCAL_MEM_FENCE);
  }
  if (lid == 0 && c < C) share[off + c] = red[0] / count;
}

// One work-group (global = local = {L}): reads the means from means[moff ..) (`scale` itself with moff
// 0 after se_mean; the whole frame's in a tile of tiled inference) and writes the factors to `scale`.
// fc1: w1 [SQ][C], b1 [SQ]; fc2: w2 [C][SQ], b2 [C].
__kernel void se_fc(__global float* scale, __global const float* means, int moff, __global const float* restrict w1,
                    __global const float* restrict b1, __global const float* restrict w2,
                    __global const float* restrict b2, int C) {
  __local float hid[SQ];
  const int lid = get_local_id(0), L = get_local_size(0);
  for (int j = lid; j < SQ; j += L) {
    float s = b1[j];
    __global const float* wr = w1 + (size_t)j * C;
    for (int c = 0; c < C; ++c) s = fma(wr[c], means[moff + c], s);
    hid[j] = s / (1.0f + exp(-s));  // SiLU
  }
  barrier(CLK_LOCAL_MEM_FENCE | CLK_GLOBAL_MEM_FENCE);
  for (int c = lid; c < C; c += L) {
    float s = b2[c];
    __global const float* wr = w2 + (size_t)c * SQ;
    for (int j = 0; j < SQ; ++j) s = fma(wr[j], hid[j], s);
    scale[c] = 1.0f / (1.0f + exp(-s));  // sigmoid
  }
}
