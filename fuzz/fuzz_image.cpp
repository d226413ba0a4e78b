// libFuzzer target: image decoding as the CLI does it (PNG 8/16-bit, gray/alpha/RGB/RGBA, JPEG,
// anything else OpenCV reads): the header pre-check (declared size, truncation, CRCs), then
// OpenCV's decoder, then the conversion to 8-bit RGB. Acceptable failure: InputError. Smaller limits
// than the CLI's keep each execution fast; the limit logic is the same code.
#include <cstdlib>

#include "dvanet/errors.hpp"
#include "io/image.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::vector<uint8_t> bytes(data, data + size);
  dvanet::io::ImageLimits lim;
  lim.max_side = 2048;
  lim.max_bytes = uint64_t(16) << 20;
  try {
    dvanet::io::ImageHeader h;
    if (dvanet::io::peek_image_header(bytes, "fuzz.img", &h)) dvanet::io::check_image_limits(h, "fuzz.img", lim);
  } catch (const dvanet::InputError&) {
  }
  try {
    const dvanet::ImageRGB8 im = dvanet::io::decode_image_rgb8(bytes, "fuzz.img", lim);
    if (im.width <= 0 || im.height <= 0 || im.width > lim.max_side || im.height > lim.max_side ||
        im.data.size() != size_t(im.width) * size_t(im.height) * 3)
      std::abort();
  } catch (const dvanet::InputError&) {
  }
  return 0;
}
