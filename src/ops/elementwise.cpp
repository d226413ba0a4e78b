// Elementwise activation (cl/elementwise.cl).
#include <algorithm>
#include <string>

#include "ops/op_util.hpp"

namespace dvanet::ops {

void activation(rt::Context& ctx, const rt::Tensor& in, rt::Tensor& out, Act act, const std::string& name) {
  ctx.set_tag(name);
  const std::string where = "activation '" + name + "' (in " + in.shape_str() + ", out " + out.shape_str() + ")";
  if (in.shape != out.shape) throw InputError(where + ": input and output shapes differ");
  const size_t n = in.numel();
  if (n > size_t(0x7fffffff)) throw InputError(where + ": tensor too large");
  if (n == 0) return;
  const std::string opts = "-DACT=" + std::to_string(act_code(act));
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
