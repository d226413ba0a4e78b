// BatchNorm folding (eval mode, eps 1e-5): y = (conv(x) + b - mean) / sqrt(var + eps) * gamma + beta
//   => w' = w * s, b' = (b - mean) * s + beta with s = gamma / sqrt(var + eps), per output channel.
#include <cmath>
#include <string>

#include "ops/ops.hpp"

namespace dvanet::ops {

void fold_batchnorm(std::vector<float>& w, std::vector<float>& bias, int out_axis, const std::vector<int64_t>& wshape,
                    const std::vector<float>& gamma, const std::vector<float>& beta, const std::vector<float>& mean,
                    const std::vector<float>& var) {
  if (wshape.size() < 2 || out_axis < 0 || out_axis >= int(wshape.size()))
    throw InputError("fold_batchnorm: weight rank " + std::to_string(wshape.size()) + " with output axis " +
                     std::to_string(out_axis));
  size_t numel = 1;
  for (int64_t d : wshape) {
    if (d <= 0) throw InputError("fold_batchnorm: non-positive weight dimension " + std::to_string(d));
    numel *= size_t(d);
  }
  const size_t cout = size_t(wshape[size_t(out_axis)]);
  if (w.size() != numel)
    throw InputError("fold_batchnorm: " + std::to_string(w.size()) + " weights for a shape of " +
                     std::to_string(numel) + " elements");
  if (gamma.size() != cout || beta.size() != cout || mean.size() != cout || var.size() != cout)
    throw InputError("fold_batchnorm: BatchNorm parameters of sizes " + std::to_string(gamma.size()) + "/" +
                     std::to_string(beta.size()) + "/" + std::to_string(mean.size()) + "/" +
                     std::to_string(var.size()) + " for " + std::to_string(cout) + " output channels");
  if (!bias.empty() && bias.size() != cout)
    throw InputError("fold_batchnorm: " + std::to_string(bias.size()) + " biases for " + std::to_string(cout) +
                     " output channels");
  std::vector<double> s(cout);
  for (size_t c = 0; c < cout; ++c) {
    const double v = double(var[c]) + 1e-5;
    if (!(v > 0)) throw InputError("fold_batchnorm: running_var[" + std::to_string(c) + "] = " + std::to_string(var[c]));
    s[c] = double(gamma[c]) / std::sqrt(v);
  }
  // Index of the output channel of element i: (i / inner) % cout, inner = product of the dims after it.
  size_t inner = 1;
  for (size_t d = size_t(out_axis) + 1; d < wshape.size(); ++d) inner *= size_t(wshape[d]);
  for (size_t i = 0; i < numel; ++i) w[i] = float(double(w[i]) * s[(i / inner) % cout]);
  if (bias.empty()) bias.assign(cout, 0.0f);
  for (size_t c = 0; c < cout; ++c) bias[c] = float((double(bias[c]) - double(mean[c])) * s[c] + double(beta[c]));
}

}  // namespace dvanet::ops
