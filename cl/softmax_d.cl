// out(c,d,y,x) = in(c,d,y,x) * softmax over d of att(0,d,y,x) (max-subtracted).
// in, out {C,D,H,W}; att {1,D,H,W}. Global range {W, H, C}; each work-item recomputes the softmax
// statistics of its pixel (D reads of att) and scales the D values of one channel.
__kernel void softmax_d_multiply(__global const float* restrict in, __global const float* restrict att,
                                 __global float* restrict out, int C, int D, int H, int W) {
  const int x = get_global_id(0);
  const int y = get_global_id(1);
  const int c = get_global_id(2);
  if (x >= W || y >= H || c >= C) return;
  const int plane = H * W;
  const int p = y * W + x;
  float m = -INFINITY;
  for (int d = 0; d < D; ++d) m = fmax(m, att[d * plane + p]);
  float sum = 0.0f;
  for (int d = 0; d < D; ++d) sum += exp(att[d * plane + p] - m);
  const int base = c * D * plane + p;
  for (int d = 0; d < D; ++d) {
    const float prob = exp(att[d * plane + p] - m) / sum;
    out[base + d * plane] = in[base + d * plane] * prob;
  }
}
