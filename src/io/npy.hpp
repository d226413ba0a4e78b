// Minimal .npy reader/writer (format 1.0/2.0, little-endian, C order; float32, float64, uint8, int64).
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace dvanet::io {

struct NpyArray {
  std::vector<int64_t> shape;
  std::vector<double> data;  // values converted to double
  std::string dtype;         // "<f4", "<f8", "|u1", "<i8"
  int64_t numel() const;
};

// Throws InputError naming the file on any malformed header or short data.
NpyArray read_npy(const std::string& path);
std::vector<float> read_npy_f32(const std::string& path, std::vector<int64_t>* shape = nullptr);
void write_npy_f32(const std::string& path, const std::vector<float>& data, const std::vector<int64_t>& shape);

}  // namespace dvanet::io
