// dvanet._dvanet: the compiled part of the Python package. The public API, with its documentation,
// is python/dvanet/__init__.py, which wraps these functions (argument defaults, numpy conversions).
#include <nanobind/stl/string.h>

#include "bind.hpp"

#include "dvanet/dvanet.hpp"

NB_MODULE(_dvanet, m) {
  m.doc() = "dvanet-cl bindings (use the `dvanet` package, not this module)";
  m.def("version", [] { return std::string(dvanet::version()); });
  dvpy::bind_errors(m);
  dvpy::bind_model(m);
  dvpy::bind_io(m);
  dvpy::bind_metrics(m);
}
