// PFM (Portable Float Map) as Middlebury writes it: "Pf" (1 channel) or "PF" (3 channels), a
// width/height line, a scale line whose sign gives the byte order (negative = little-endian), then
// float32 rows from the BOTTOM row of the image to the top.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace dvanet::io {

struct PfmImage {
  int width = 0, height = 0, channels = 1;
  std::vector<float> data;  // rows top to bottom (image order), channels interleaved
  float scale = -1.0f;      // as stored (sign = byte order)
};

// The bytes of a 1-channel little-endian PFM ("Pf", scale -1) of `data` (height x width, rows top
// to bottom in memory; written bottom to top).
std::vector<uint8_t> encode_pfm(const std::vector<float>& data, int width, int height);

// Parses a PFM (Pf or PF, either byte order). Throws InputError naming `name` on a malformed header
// or short data. Rows are returned top to bottom.
PfmImage decode_pfm(const std::vector<uint8_t>& bytes, const std::string& name);
PfmImage read_pfm(const std::string& path);

// Atomic write of encode_pfm().
void write_pfm(const std::string& path, const std::vector<float>& data, int width, int height);

}  // namespace dvanet::io
