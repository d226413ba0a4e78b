// A memory size as users write it (dvanet_cl --max-memory, dvanet.Model(max_memory=...)): header-only,
// so that the command-line tools, which link only the public library, and the Python module parse it
// alike.
#pragma once
#include <cctype>
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <string>
#include <utility>

#include "dvanet/errors.hpp"

namespace dvanet::rt {

// A decimal integer in [lo, hi] filling the whole string (an optional '-', at most 18 digits; no
// spaces, '+', hex or trailing bytes): the integer parser of the settings, the tuning file and the
// command-line tools.
inline bool parse_integer(const std::string& s, long lo, long hi, long* out) {
  size_t i = s.size() && s[0] == '-' ? 1 : 0;
  if (s.size() == i || s.size() - i > 18) return false;
  long v = 0;
  for (; i < s.size(); ++i) {
    if (s[i] < '0' || s[i] > '9') return false;
    v = v * 10 + (s[i] - '0');
  }
  if (s[0] == '-') v = -v;
  if (v < lo || v > hi) return false;
  *out = v;
  return true;
}

// A whole number of bytes ("536870912", "512B"), or a decimal number with a unit K, M, G or T, powers
// of 1024, also spelled KB / KiB ... ("512M", "1G", "1.5GiB"; case-insensitive). At least 1 byte and
// at most 1 PiB; anything else is an InputError naming `what` (the option or argument) and the value.
inline uint64_t parse_memory_size(const std::string& v, const std::string& what) {
  const std::string bad = what + " '" + v +
                          "': expected a memory size: bytes, or a number with K, M, G or T (powers of 1024; e.g. "
                          "512M, 1G, 1.5GiB)";
  size_t i = 0;
  while (i < v.size() && ((v[i] >= '0' && v[i] <= '9') || v[i] == '.')) ++i;
  const std::string num = v.substr(0, i);
  std::string unit = v.substr(i);
  for (char& c : unit) c = char(std::toupper(static_cast<unsigned char>(c)));
  if (num.empty() || num.find_first_of("0123456789") == std::string::npos || num.find('.') != num.rfind('.') ||
      num.size() > 20)
    throw InputError(bad);
  int shift = -1;
  if (unit.empty() || unit == "B") shift = 0;
  for (const auto& [u, sh] : {std::pair<const char*, int>{"K", 10}, {"M", 20}, {"G", 30}, {"T", 40}})
    if (unit == u || unit == std::string(u) + "B" || unit == std::string(u) + "IB") shift = sh;
  if (shift < 0) throw InputError(bad);
  if (shift == 0 && num.find('.') != std::string::npos)
    throw InputError(what + " '" + v + "': a size in bytes must be a whole number");
  const long double bytes = std::strtold(num.c_str(), nullptr) * std::ldexp(1.0L, shift);
  if (!(bytes >= 1.0L)) throw InputError(what + " '" + v + "': the size must be at least 1 byte");
  if (bytes > std::ldexp(1.0L, 50)) throw InputError(what + " '" + v + "': more than 1 PiB");
  return uint64_t(std::llround(bytes));
}

}  // namespace dvanet::rt
