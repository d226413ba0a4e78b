// dvanet_cl --precision fp32|fp16 (README "Precision"): ModelOptions::precision, set in
// model_options() (stereo.cpp); DVANET_PRECISION overrides it as every setting's variable does.
#include <string>

#include "cli_util.hpp"
#include "dvanet_cl/dvanet_cl.hpp"

namespace dvanet::cl_app {

bool parse_precision_option(Args& a, const std::string& opt, const std::function<std::string()>& value) {
  if (opt != "--precision") return false;
  a.precision = cli::parse_precision(opt, value());
  return true;
}

}  // namespace dvanet::cl_app
