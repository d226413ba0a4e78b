#pragma once
#include <map>
#include <string>

namespace dvanet::rt {
// OpenCL sources of cl/*.cl, keyed by file stem ("conv2d_dense" for cl/conv2d_dense.cl); generated at build time.
const std::map<std::string, std::string>& embedded_sources();
}  // namespace dvanet::rt
