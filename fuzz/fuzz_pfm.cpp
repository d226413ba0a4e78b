// libFuzzer target: the PFM reader (ground truth and our own output format). Acceptable failure:
// InputError. A decoded image must hold exactly width * height * channels values, and re-encoding a
// 1-channel image must decode back to the same bits.
#include <cstdlib>
#include <cstring>

#include "dvanet/errors.hpp"
#include "io/pfm.hpp"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::vector<uint8_t> bytes(data, data + size);
  dvanet::io::PfmImage im;
  try {
    im = dvanet::io::decode_pfm(bytes, "fuzz.pfm");
  } catch (const dvanet::InputError&) {
    return 0;
  }
  if (im.width <= 0 || im.height <= 0 || (im.channels != 1 && im.channels != 3) ||
      im.data.size() != size_t(im.width) * size_t(im.height) * size_t(im.channels))
    std::abort();
  if (im.channels == 1) {
    const auto again = dvanet::io::decode_pfm(dvanet::io::encode_pfm(im.data, im.width, im.height), "re.pfm");
    if (again.data.size() != im.data.size() ||
        std::memcmp(again.data.data(), im.data.data(), im.data.size() * sizeof(float)) != 0)
      std::abort();
  }
  return 0;
}
