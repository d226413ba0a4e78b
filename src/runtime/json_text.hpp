// A JSON string literal of `s` (quotes, backslashes and control characters escaped), for the few JSON
// files the library and the tools write by hand (program_dump.cpp, dvanet_cl --plan --json). Header
// only, so that the tools that link the public library use the same one.
#pragma once
#include <cstdio>
#include <string>

namespace dvanet::rt {

inline std::string json_string(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') {
      o += '\\';
      o += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char b[8];
      std::snprintf(b, sizeof b, "\\u%04x", c);
      o += b;
    } else {
      o += c;
    }
  }
  return o + "\"";
}

}  // namespace dvanet::rt
