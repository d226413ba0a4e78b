// Elementwise activation (cl/elementwise.cl).
#include <algorithm>
#include <string>

#include "ops/ops.hpp"

namespace dvanet::ops {
namespace {
// Work-group size: fixed on CPUs (PoCL compiles one work-group function per local size; a fixed
// one avoids recompiling for every tensor shape), clipped to the device limits; driver's choice on GPUs.
std::vector<size_t> local_size(const rt::Context& ctx, std::vector<size_t> want) {
  const auto& lim = ctx.limits();
  if (!lim.is_cpu) return {};
  for (size_t i = 0; i < want.size(); ++i)
    if (i < lim.max_work_item_sizes.size()) want[i] = std::max<size_t>(1, std::min(want[i], lim.max_work_item_sizes[i]));
  for (;;) {
    size_t n = 1;
    for (size_t v : want) n *= v;
    if (n <= std::max<size_t>(1, lim.max_work_group)) break;
    *std::max_element(want.begin(), want.end()) /= 2;
  }
  return want;
}
}  // namespace

void activation(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, Act act, const std::string& name) {
  const std::string where = "activation '" + name + "' (in " + in.shape_str() + ", out " + out.shape_str() + ")";
  if (in.shape != out.shape) throw InputError(where + ": input and output shapes differ");
  const size_t n = in.numel();
  if (n > size_t(0x7fffffff)) throw InputError(where + ": tensor too large");
  if (n == 0) return;
  const std::string opts = "-DACT=" + std::to_string(int(act == Act::None        ? 0
                                                          : act == Act::ReLU      ? 1
                                                          : act == Act::LeakyReLU ? 2
                                                          : act == Act::SiLU      ? 3
                                                                                  : 4));
  if (in.mem() == out.mem()) {
    cl_kernel k = ctx.kernel("elementwise", "activation_inplace", opts);
    rt::set_args(k, where.c_str(), out, int(n));
    ctx.launch(k, {n}, local_size(ctx, {64}), where);
  } else {
    cl_kernel k = ctx.kernel("elementwise", "activation", opts);
    rt::set_args(k, where.c_str(), in, out, int(n));
    ctx.launch(k, {n}, local_size(ctx, {64}), where);
  }
}

}  // namespace dvanet::ops
