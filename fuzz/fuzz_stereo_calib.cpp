// libFuzzer target: the OpenCV stereo calibration reader (dvanet::parse_stereo_calibration, YAML or
// XML FileStorage text). Acceptable failure: InputError. What it accepts must satisfy its
// documented guarantees: finite camera matrices with positive focal lengths, a rotation, T != 0,
// 4/5/8/12/14 distortion coefficients each.
#include <cmath>
#include <cstdlib>
#include <string>

#include "dvanet/errors.hpp"
#include "dvanet/rectify.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    const dvanet::StereoCalibration c = dvanet::parse_stereo_calibration({{"fuzz_calib.yml", text}});
    auto finite = [](const auto& v) {
      for (double x : v)
        if (!std::isfinite(x)) return false;
      return true;
    };
    auto ncoef = [](size_t n) { return n == 4 || n == 5 || n == 8 || n == 12 || n == 14; };
    if (!finite(c.K1) || !finite(c.K2) || !finite(c.R) || !finite(c.T) || !finite(c.D1) || !finite(c.D2) || !(c.K1[0] > 0) ||
        !(c.K2[0] > 0) || !ncoef(c.D1.size()) || !ncoef(c.D2.size()) || (c.T[0] == 0 && c.T[1] == 0 && c.T[2] == 0) ||
        c.image_width < 0 || c.image_height < 0)
      std::abort();
  } catch (const dvanet::InputError&) {
  }
  return 0;
}
