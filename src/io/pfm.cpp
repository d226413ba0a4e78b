#include "io/pfm.hpp"

#include <cctype>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>

#include "dvanet/errors.hpp"
#include "io/outputs.hpp"

namespace dvanet::io {

namespace {
bool host_little_endian() {
  const uint16_t one = 1;
  uint8_t b;
  std::memcpy(&b, &one, 1);
  return b == 1;
}

// Reads one whitespace-delimited token from the header.
std::string token(const std::vector<uint8_t>& b, size_t* pos, const std::string& name) {
  while (*pos < b.size() && std::isspace(b[*pos])) ++*pos;
  const size_t start = *pos;
  while (*pos < b.size() && !std::isspace(b[*pos])) ++*pos;
  if (start == *pos) throw InputError(name + ": truncated PFM header");
  return std::string(reinterpret_cast<const char*>(&b[start]), *pos - start);
}

int parse_dim(const std::string& s, const char* what, const std::string& name) {
  char* end = nullptr;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (end == s.c_str() || *end != '\0' || v <= 0 || v > (1 << 20))
    throw InputError(name + ": bad PFM " + std::string(what) + " '" + s + "'");
  return int(v);
}
}  // namespace

std::vector<uint8_t> encode_pfm(const std::vector<float>& data, int width, int height) {
  if (width <= 0 || height <= 0 || data.size() != size_t(width) * size_t(height))
    throw InputError("PFM: " + std::to_string(data.size()) + " values for " + std::to_string(width) + "x" + std::to_string(height));
  const std::string header = "Pf\n" + std::to_string(width) + " " + std::to_string(height) + "\n-1.0\n";
  std::vector<uint8_t> out(header.begin(), header.end());
  const size_t off = out.size();
  out.resize(off + data.size() * 4);
  const bool le = host_little_endian();
  uint8_t* p = out.data() + off;
  for (int y = height - 1; y >= 0; --y) {  // bottom row first
    const float* row = &data[size_t(y) * width];
    for (int x = 0; x < width; ++x, p += 4) {
      uint8_t v[4];
      std::memcpy(v, &row[x], 4);
      if (le) {
        std::memcpy(p, v, 4);
      } else {
        p[0] = v[3]; p[1] = v[2]; p[2] = v[1]; p[3] = v[0];
      }
    }
  }
  return out;
}

PfmImage decode_pfm(const std::vector<uint8_t>& b, const std::string& name) {
  PfmImage im;
  size_t pos = 0;
  const std::string magic = token(b, &pos, name);
  if (magic == "Pf")
    im.channels = 1;
  else if (magic == "PF")
    im.channels = 3;
  else
    throw InputError(name + ": not a PFM file (magic '" + magic.substr(0, 8) + "')");
  im.width = parse_dim(token(b, &pos, name), "width", name);
  im.height = parse_dim(token(b, &pos, name), "height", name);
  const std::string sc = token(b, &pos, name);
  char* end = nullptr;
  im.scale = std::strtof(sc.c_str(), &end);
  if (end == sc.c_str() || *end != '\0' || im.scale == 0.0f || !std::isfinite(im.scale))
    throw InputError(name + ": bad PFM scale '" + sc + "'");
  // Exactly one whitespace character ends the header.
  if (pos >= b.size() || !std::isspace(b[pos])) throw InputError(name + ": truncated PFM header");
  ++pos;
  const size_t n = size_t(im.width) * im.height * im.channels;
  if (b.size() - pos < n * 4)
    throw InputError(name + ": truncated PFM data: " + std::to_string(b.size() - pos) + " bytes for " + std::to_string(n) + " floats");
  const bool file_le = im.scale < 0, swap = file_le != host_little_endian();
  im.data.resize(n);
  const size_t row = size_t(im.width) * im.channels;
  for (int y = 0; y < im.height; ++y) {  // stored bottom to top
    const uint8_t* src = &b[pos + size_t(y) * row * 4];
    float* dst = &im.data[size_t(im.height - 1 - y) * row];
    for (size_t i = 0; i < row; ++i) {
      uint8_t v[4];
      std::memcpy(v, src + i * 4, 4);
      if (swap) {
        std::swap(v[0], v[3]);
        std::swap(v[1], v[2]);
      }
      std::memcpy(&dst[i], v, 4);
    }
  }
  return im;
}

PfmImage read_pfm(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open");
  std::vector<uint8_t> b((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  return decode_pfm(b, path);
}

void write_pfm(const std::string& path, const std::vector<float>& data, int width, int height) {
  write_file_atomic(path, encode_pfm(data, width, height));
}

}  // namespace dvanet::io
