// Output files of the CLI: atomic writes, the 16-bit disparity PNG (KITTI convention), the turbo
// colour visualisation, metric depth, the coloured PLY point cloud, and where the bundled weights
// live.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"

namespace dvanet::io {

// A file that could not be written (directory not writable, disk full, rename failed).
class OutputError : public Error {
 public:
  using Error::Error;
};

// Writes `bytes` to a temporary file in the same directory as `path` (".NAME.tmp-PID-N"), flushes
// it and renames it over `path`. On failure the temporary is removed and OutputError names `path`.
void write_file_atomic(const std::string& path, const std::vector<uint8_t>& bytes);

// A set of output files that appear together or not at all: add() writes each to its temporary
// file at once, commit() renames them all into place (undoing the renames already made if one
// fails), and the destructor removes whatever was not committed.
class StagedFiles {
 public:
  StagedFiles() = default;
  StagedFiles(const StagedFiles&) = delete;
  StagedFiles& operator=(const StagedFiles&) = delete;
  ~StagedFiles();
  void add(const std::string& path, const std::vector<uint8_t>& bytes);
  void commit();
  void discard() noexcept;
  const std::vector<std::string>& paths() const { return finals_; }

 private:
  std::vector<std::string> temps_, finals_;
};

// KITTI 16-bit disparity: round(d * 256) clamped to [1, 65535] for finite d, 0 for non-finite d.
uint16_t disparity_to_u16(float d);
std::vector<uint16_t> disparity_to_u16(const std::vector<float>& d);

// A 16-bit gray PNG of `v` (height x width, rows top to bottom).
std::vector<uint8_t> encode_png16(const std::vector<uint16_t>& v, int width, int height);

// An 8-bit RGB PNG of `im` (e.g. a rectified view).
std::vector<uint8_t> encode_rgb_png(const ImageRGB8& im);

// An 8-bit colour PNG of the disparity through the turbo colour map (OpenCV's COLORMAP_TURBO),
// linearly over [min, max] of the finite values; non-finite values are black.
std::vector<uint8_t> encode_disparity_color_png(const std::vector<float>& d, int width, int height);

// Metric depth Z = focal * baseline / (d + doffs); non-finite d or d + doffs <= 0 give +inf (as
// Middlebury marks unknown depth). The unit is the baseline's.
std::vector<float> metric_depth(const std::vector<float>& disparity, double focal, double baseline, double doffs);

struct PlyPoint {
  float x, y, z;
  uint8_t r, g, b;
};

// Back-projects the pixels of finite positive depth: X = (x - cx) * Z / f, Y = (y - cy) * Z / f,
// coloured from `image` (RGB, same size as depth).
std::vector<PlyPoint> point_cloud(const std::vector<float>& depth, const ImageRGB8& image, double focal, double cx, double cy);

// Binary little-endian PLY: element vertex with float x y z and uchar red green blue.
std::vector<uint8_t> encode_ply(const std::vector<PlyPoint>& points);

// Parses a binary little-endian PLY with one "vertex" element whose properties include float x y z
// and uchar red green blue (other float/uchar/int properties are skipped). Throws InputError
// naming `name` on a malformed header or short data.
struct PlyCloud {
  std::string format;                // "binary_little_endian"
  std::vector<std::string> properties;  // in header order
  std::vector<PlyPoint> points;
};
PlyCloud decode_ply(const std::vector<uint8_t>& bytes, const std::string& name);
PlyCloud read_ply(const std::string& path);

// Whole-file read; throws InputError naming the path.
std::vector<uint8_t> read_file_bytes(const std::string& path);

// The file name of the bundled model, and where it is looked for, in order, given the path of the
// running executable (/proc/self/exe): EXE_DIR/../models, EXE_DIR/../share/dvanet-cl/models, the
// source tree's models/, the install prefix's share/dvanet-cl/models.
inline constexpr const char* kBundledWeightsName = "dvanet_synth.safetensors";
std::vector<std::string> bundled_weights_candidates(const std::string& exe_path);
// The first candidate that exists, or "" when none does.
std::string find_bundled_weights(const std::string& exe_path);

}  // namespace dvanet::io
