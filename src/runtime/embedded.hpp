#pragma once
#include <map>
#include <string>

namespace dvanet::rt {
// OpenCL sources of cl/*.cl, keyed by file stem ("conv2d" for cl/conv2d.cl); generated at build time.
const std::map<std::string, std::string>& embedded_sources();
}  // namespace dvanet::rt
