// A strict reader of the part of OpenCV's FileStorage formats that calibration files use, YAML and
// XML as cv::FileStorage writes them: top-level keys holding a number, a string, a sequence of
// numbers, or a map of such values (a matrix: rows, cols, dt, data).
//
// Why not cv::FileStorage itself: on hostile bytes OpenCV 4.6's reader crashes (XML cut off after an
// attribute's '='), loops forever (a 51-byte YAML file), and lets std::length_error escape
// (fuzz/regressions/stereo_calib/, found by fuzz_stereo_calib in minutes). This reader is small,
// bounded (linear in the input, at most 1 MiB, nesting depth 2) and throws InputError naming the
// file and line for anything outside the subset.
//
// YAML:  optional "%YAML:1.0" and "---" lines, "# comments", then "key: value" lines at column 0;
//        a value is a scalar (number or string, optionally quoted), a flow sequence "[ a, b, ... ]"
//        (may span lines), or a map: "key: !!opencv-matrix" (or "key:") followed by more-indented
//        "name: value" lines.
// XML:   <?xml ...?> <opencv_storage> with one element per key; an element holds text (a scalar,
//        or a whitespace-separated sequence) or child elements holding text (a map). Attributes
//        (type_id="opencv-matrix") and comments are skipped.
#pragma once
#include <string>
#include <utility>
#include <vector>

namespace dvanet::io {

// s without leading and trailing spaces, tabs, CR and LF (this reader and calib.cpp's key = value
// one; inline: calib.cpp is compiled into the tools, this reader into the library, whose symbols are
// hidden).
inline std::string trim(const std::string& s) {
  const size_t a = s.find_first_not_of(" \t\r\n");
  if (a == std::string::npos) return "";
  const size_t b = s.find_last_not_of(" \t\r\n");
  return s.substr(a, b - a + 1);
}


struct FsNode {
  enum Kind { Scalar, Seq, Map } kind = Scalar;
  std::string text;                                     // Scalar
  std::vector<std::string> items;                       // Seq (scalars)
  std::vector<std::pair<std::string, FsNode>> entries;  // Map, in file order
  int line = 0;                                         // where it starts (1-based)
  // The entry `key` of a Map, else nullptr.
  const FsNode* find(const std::string& key) const;
};

// The top-level map of a YAML or XML FileStorage text; throws InputError "NAME:LINE: ..." when the
// text is outside the subset above.
FsNode parse_filestorage(const std::string& text, const std::string& name);

}  // namespace dvanet::io
