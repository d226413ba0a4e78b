// Internals shared by the weights readers and writers: parse-from-memory entry points (also the
// targets of fuzzers), file reading, checked arithmetic, float16 / bfloat16 conversion and quoting
// of file-supplied strings in error messages.
#pragma once
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "dvanet/errors.hpp"
#include "dvanet/weights.hpp"

namespace dvanet {

// Parse a whole file already in memory; `name` is what error messages call the file.
WeightMap load_checkpoint_from_memory(const std::vector<uint8_t>& bytes, const std::string& name);
WeightMap load_checkpoint_from_memory(const uint8_t* data, size_t size, const std::string& name);
WeightMap load_safetensors_from_memory(const std::vector<uint8_t>& bytes, const std::string& name,
                                       WeightMetadata* metadata = nullptr);
WeightMap load_safetensors_from_memory(const uint8_t* data, size_t size, const std::string& name,
                                       WeightMetadata* metadata = nullptr);
// load_weights on a buffer: dispatch by magic, then the NaN / Inf check.
WeightMap load_weights_from_memory(const std::vector<uint8_t>& bytes, const std::string& name,
                                   WeightMetadata* metadata = nullptr);
// The bytes save_safetensors writes (header + data), for tests and fuzzers.
std::vector<uint8_t> serialize_safetensors(const WeightMap& weights, bool fp16, const std::string& name,
                                           const WeightMetadata& metadata = {});
// Throws WeightsError naming `name`, the tensor and the first index when a float tensor holds NaN/Inf.
void check_finite(const WeightMap& weights, const std::string& name);

const char* dtype_name(DType t) noexcept;  // "F32", "F16", "BF16", "I64"
size_t dtype_size(DType t) noexcept;
std::string shape_string(const std::vector<int64_t>& shape);  // "32x3x9x9", "scalar"

namespace detail {

// Largest weights file accepted (the DVANet checkpoint is about 20 MB).
constexpr uint64_t kMaxWeightsFileBytes = uint64_t(4) << 30;

// Reads a whole file; checks its size first (regular file, at most kMaxWeightsFileBytes).
std::vector<uint8_t> read_file_bytes(const std::string& path);

[[noreturn]] inline void fail(const std::string& file, const std::string& msg) {
  throw WeightsError(file + ": " + msg);
}

// 'text' with non-printable bytes as \xNN, cut at 120 characters: safe to embed in a message.
inline std::string quote(const std::string& s) {
  static const char* hex = "0123456789abcdef";
  std::string out = "'";
  size_t n = 0;
  for (unsigned char c : s) {
    if (++n > 120) {
      out += "...";
      break;
    }
    if (c >= 0x20 && c < 0x7f && c != '\'' && c != '\\') {
      out += char(c);
    } else {
      out += "\\x";
      out += hex[c >> 4];
      out += hex[c & 15];
    }
  }
  return out + "'";
}

inline bool add_overflows(uint64_t a, uint64_t b, uint64_t* r) { return __builtin_add_overflow(a, b, r); }
inline bool mul_overflows(uint64_t a, uint64_t b, uint64_t* r) { return __builtin_mul_overflow(a, b, r); }
inline bool add_overflows(int64_t a, int64_t b, int64_t* r) { return __builtin_add_overflow(a, b, r); }
inline bool mul_overflows(int64_t a, int64_t b, int64_t* r) { return __builtin_mul_overflow(a, b, r); }

inline uint16_t rd16(const uint8_t* p) { return uint16_t(p[0] | (p[1] << 8)); }
inline uint32_t rd32(const uint8_t* p) {
  return uint32_t(p[0]) | (uint32_t(p[1]) << 8) | (uint32_t(p[2]) << 16) | (uint32_t(p[3]) << 24);
}
inline uint64_t rd64(const uint8_t* p) { return uint64_t(rd32(p)) | (uint64_t(rd32(p + 4)) << 32); }

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__
constexpr bool kHostLittleEndian = true;
#else
constexpr bool kHostLittleEndian = false;
#endif

inline float bits_to_float(uint32_t b) {
  float f;
  std::memcpy(&f, &b, 4);
  return f;
}
inline uint32_t float_to_bits(float f) {
  uint32_t b;
  std::memcpy(&b, &f, 4);
  return b;
}

// IEEE binary16 -> binary32, exact (subnormals, Inf, NaN included).
inline float f16_to_f32(uint16_t h) {
  const uint32_t sign = uint32_t(h & 0x8000u) << 16;
  const uint32_t exp = (h >> 10) & 0x1fu;
  uint32_t man = h & 0x3ffu;
  if (exp == 0x1f) return bits_to_float(sign | 0x7f800000u | (man << 13));  // Inf / NaN
  if (exp != 0) return bits_to_float(sign | ((exp + 112) << 23) | (man << 13));
  if (man == 0) return bits_to_float(sign);  // +-0
  // Subnormal: value = man * 2^-24; normalize.
  int e = -1;
  do {
    ++e;
    man <<= 1;
  } while ((man & 0x400u) == 0);
  return bits_to_float(sign | (uint32_t(112 - e) << 23) | ((man & 0x3ffu) << 13));
}

// binary32 -> binary16 with round-to-nearest-even; overflow gives Inf, NaN stays NaN.
inline uint16_t f32_to_f16(float f) {
  const uint32_t x = float_to_bits(f);
  const uint16_t sign = uint16_t((x >> 16) & 0x8000u);
  const uint32_t exp = (x >> 23) & 0xffu;
  const uint32_t man = x & 0x7fffffu;
  if (exp == 0xff) return uint16_t(sign | 0x7c00u | (man ? 0x200u | (man >> 13) : 0u));
  const int e = int(exp) - 127 + 15;  // biased half exponent
  if (e >= 31) return uint16_t(sign | 0x7c00u);
  if (e <= 0) {
    if (e < -10) return sign;  // below half the smallest subnormal: +-0
    const uint32_t m = man | 0x800000u;  // implicit bit
    const int shift = 14 - e;            // 14..24
    uint32_t r = m >> shift;
    const uint32_t rem = m & ((1u << shift) - 1);
    const uint32_t half = 1u << (shift - 1);
    if (rem > half || (rem == half && (r & 1u))) ++r;  // may carry into the smallest normal: fine
    return uint16_t(sign | r);
  }
  uint32_t r = (uint32_t(e) << 10) | (man >> 13);
  const uint32_t rem = man & 0x1fffu;
  if (rem > 0x1000u || (rem == 0x1000u && (r & 1u))) ++r;  // may carry up to Inf: correct
  return uint16_t(sign | r);
}

inline float bf16_to_f32(uint16_t b) { return bits_to_float(uint32_t(b) << 16); }

// Strict UTF-8 (no overlong forms, no surrogates, at most U+10FFFF).
inline bool valid_utf8(const uint8_t* s, size_t n) {
  size_t i = 0;
  while (i < n) {
    const uint8_t c = s[i];
    if (c < 0x80) {
      ++i;
      continue;
    }
    size_t len;
    uint32_t cp;
    if (c >= 0xc2 && c <= 0xdf) {
      len = 2, cp = c & 0x1fu;
    } else if (c >= 0xe0 && c <= 0xef) {
      len = 3, cp = c & 0x0fu;
    } else if (c >= 0xf0 && c <= 0xf4) {
      len = 4, cp = c & 0x07u;
    } else {
      return false;
    }
    if (n - i < len) return false;
    for (size_t k = 1; k < len; ++k) {
      if ((s[i + k] & 0xc0u) != 0x80u) return false;
      cp = (cp << 6) | (s[i + k] & 0x3fu);
    }
    if ((len == 3 && cp < 0x800) || (len == 4 && (cp < 0x10000 || cp > 0x10ffff)) ||
        (cp >= 0xd800 && cp <= 0xdfff))
      return false;
    i += len;
  }
  return true;
}
inline bool valid_utf8(const std::string& s) {
  return valid_utf8(reinterpret_cast<const uint8_t*>(s.data()), s.size());
}

}  // namespace detail
}  // namespace dvanet
