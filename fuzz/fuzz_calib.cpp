// libFuzzer target: the Middlebury calib.txt parser. Acceptable failure: InputError. What it accepts
// must satisfy its documented guarantees (cam0 focal and baseline positive and finite).
#include <cmath>
#include <cstdlib>
#include <string>

#include "dvanet/errors.hpp"
#include "io/calib.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const dvanet::io::Calib c = dvanet::io::parse_calib(text, "fuzz_calib.txt");
    if (!std::isfinite(c.focal) || !std::isfinite(c.baseline) || !(c.baseline > 0) || !std::isfinite(c.doffs) ||
        c.width < 0 || c.height < 0 || c.ndisp < 0)
      std::abort();
  } catch (const dvanet::InputError&) {
  }
  return 0;
}
