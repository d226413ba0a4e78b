// float <-> IEEE 754 binary16 on the host (the fp16 precision's uploads and downloads; the kernels
// use vload_half / vstore_half_rte). Round to nearest, ties to even, like vstore_half_rte.
#include <cstring>

#include "runtime/context.hpp"

namespace dvanet::rt {

uint16_t float_to_half(float f) {
  uint32_t x;
  std::memcpy(&x, &f, 4);
  const uint32_t sign = (x >> 16) & 0x8000u;
  const uint32_t mag = x & 0x7fffffffu;
  if (mag >= 0x7f800000u) return uint16_t(sign | 0x7c00u | (mag > 0x7f800000u ? 0x200u : 0u));  // inf, NaN
  if (mag >= 0x477ff000u) return uint16_t(sign | 0x7c00u);  // rounds above 65504: infinity
  if (mag < 0x38800000u) {  // below the smallest normal half 2^-14: subnormal or zero
    if (mag < 0x33000000u) return uint16_t(sign);  // below half of the smallest subnormal 2^-25 (ties too)
    const uint32_t e = mag >> 23;                  // 102 .. 112
    const uint32_t m = (mag & 0x7fffffu) | 0x800000u;
    const uint32_t shift = 126 - e;                // 14 .. 24: value = m * 2^(e-150), unit 2^-24
    uint32_t h = m >> shift;
    const uint32_t rem = m & ((1u << shift) - 1), halfway = 1u << (shift - 1);
    if (rem > halfway || (rem == halfway && (h & 1u))) ++h;
    return uint16_t(sign | h);
  }
  // Normal: rebias the exponent (127 -> 15), keep 10 mantissa bits, round to nearest even (a carry
  // into the exponent is the right result, up to infinity, excluded above).
  uint32_t h = ((mag - 0x38000000u) >> 13);
  const uint32_t rem = mag & 0x1fffu;
  if (rem > 0x1000u || (rem == 0x1000u && (h & 1u))) ++h;
  return uint16_t(sign | h);
}

float half_to_float(uint16_t h) {
  const uint32_t sign = uint32_t(h & 0x8000u) << 16;
  const uint32_t e = (h >> 10) & 0x1fu, m = h & 0x3ffu;
  uint32_t x;
  if (e == 0) {
    if (m == 0) {
      x = sign;
    } else {  // subnormal: m * 2^-24
      const float v = float(m) * (1.0f / 16777216.0f);
      std::memcpy(&x, &v, 4);
      x |= sign;
    }
  } else if (e == 31) {
    x = sign | 0x7f800000u | (m << 13);
  } else {
    x = sign | ((e + 112) << 23) | (m << 13);
  }
  float f;
  std::memcpy(&f, &x, 4);
  return f;
}

}  // namespace dvanet::rt
