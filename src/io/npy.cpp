#include "io/npy.hpp"

#include <cstring>
#include <fstream>
#include <limits>

#include "dvanet/errors.hpp"

namespace dvanet::io {

int64_t NpyArray::numel() const {
  int64_t n = 1;
  for (int64_t s : shape) n *= s;
  return n;
}

namespace {
std::string field(const std::string& header, const std::string& key, const std::string& path) {
  size_t p = header.find("'" + key + "'");
  if (p == std::string::npos) throw InputError(path + ": .npy header has no '" + key + "'");
  p = header.find(':', p);
  if (p == std::string::npos) throw InputError(path + ": malformed .npy header");
  size_t q = p + 1;
  while (q < header.size() && header[q] == ' ') ++q;
  return header.substr(q);
}
}  // namespace

NpyArray read_npy(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError("cannot open " + path);
  f.seekg(0, std::ios::end);
  const std::streamoff size = f.tellg();
  f.seekg(0);
  char magic[8];
  if (size < 10 || !f.read(magic, 8) || std::memcmp(magic, "\x93NUMPY", 6) != 0)
    throw InputError(path + ": not a .npy file");
  uint32_t hlen = 0;
  if (magic[6] == 1) {
    unsigned char b[2];
    f.read(reinterpret_cast<char*>(b), 2);
    hlen = b[0] | (b[1] << 8);
  } else if (magic[6] == 2 || magic[6] == 3) {
    unsigned char b[4];
    f.read(reinterpret_cast<char*>(b), 4);
    hlen = b[0] | (b[1] << 8) | (b[2] << 16) | (uint32_t(b[3]) << 24);
  } else {
    throw InputError(path + ": unsupported .npy version " + std::to_string(int(magic[6])));
  }
  if (!f || hlen > 65536 || std::streamoff(hlen) > size) throw InputError(path + ": bad .npy header length");
  std::string header(hlen, '\0');
  if (!f.read(header.data(), hlen)) throw InputError(path + ": truncated .npy header");

  NpyArray a;
  std::string d = field(header, "descr", path);
  if (d.size() < 5 || d[0] != '\'') throw InputError(path + ": bad .npy descr");
  a.dtype = d.substr(1, d.find('\'', 1) - 1);
  if (field(header, "fortran_order", path).rfind("False", 0) != 0)
    throw InputError(path + ": Fortran-order .npy is not supported");
  std::string s = field(header, "shape", path);
  if (s.empty() || s[0] != '(') throw InputError(path + ": bad .npy shape");
  size_t i = 1;
  while (i < s.size() && s[i] != ')') {
    while (i < s.size() && (s[i] == ' ' || s[i] == ',')) ++i;
    if (i < s.size() && s[i] == ')') break;
    int64_t v = 0;
    bool any = false;
    while (i < s.size() && s[i] >= '0' && s[i] <= '9') {
      v = v * 10 + (s[i] - '0');
      if (v > (int64_t(1) << 40)) throw InputError(path + ": .npy dimension too large");
      ++i;
      any = true;
    }
    if (!any) throw InputError(path + ": bad .npy shape");
    a.shape.push_back(v);
  }
  size_t esize = 0;
  if (a.dtype == "<f4") esize = 4;
  else if (a.dtype == "<f8") esize = 8;
  else if (a.dtype == "|u1") esize = 1;
  else if (a.dtype == "<i8") esize = 8;
  else throw InputError(path + ": unsupported .npy dtype " + a.dtype);
  const int64_t n = a.numel();
  const std::streamoff need = f.tellg() + std::streamoff(n * int64_t(esize));
  if (need > size) throw InputError(path + ": .npy data shorter than its shape says");
  std::vector<char> raw(size_t(n) * esize);
  f.read(raw.data(), std::streamsize(raw.size()));
  a.data.resize(size_t(n));
  for (int64_t k = 0; k < n; ++k) {
    const char* p = raw.data() + k * esize;
    if (esize == 4) { float v; std::memcpy(&v, p, 4); a.data[k] = v; }
    else if (a.dtype == "<f8") { double v; std::memcpy(&v, p, 8); a.data[k] = v; }
    else if (esize == 1) { a.data[k] = static_cast<unsigned char>(*p); }
    else { int64_t v; std::memcpy(&v, p, 8); a.data[k] = double(v); }
  }
  return a;
}

std::vector<float> read_npy_f32(const std::string& path, std::vector<int64_t>* shape) {
  NpyArray a = read_npy(path);
  if (shape) *shape = a.shape;
  return std::vector<float>(a.data.begin(), a.data.end());
}

void write_npy_f32(const std::string& path, const std::vector<float>& data, const std::vector<int64_t>& shape) {
  std::string h = "{'descr': '<f4', 'fortran_order': False, 'shape': (";
  for (size_t i = 0; i < shape.size(); ++i) h += std::to_string(shape[i]) + (shape.size() == 1 ? "," : (i + 1 < shape.size() ? ", " : ""));
  h += "), }";
  while ((10 + h.size() + 1) % 64 != 0) h += ' ';
  h += '\n';
  std::ofstream f(path, std::ios::binary);
  if (!f) throw InputError("cannot write " + path);
  f.write("\x93NUMPY\x01\x00", 8);
  const unsigned char len[2] = {static_cast<unsigned char>(h.size() & 0xff), static_cast<unsigned char>(h.size() >> 8)};
  f.write(reinterpret_cast<const char*>(len), 2);
  f.write(h.data(), std::streamsize(h.size()));
  f.write(reinterpret_cast<const char*>(data.data()), std::streamsize(data.size() * 4));
  if (!f) throw InputError("failed writing " + path);
}

}  // namespace dvanet::io
