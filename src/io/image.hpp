// Image loading for the CLI: any format OpenCV reads, 8- or 16-bit, gray / gray+alpha / RGB / RGBA,
// converted to the library's 8-bit RGB (not BGR).
//
// Conversion rules:
//   - 16-bit samples become 8-bit by round(v / 257) (65535 -> 255, 257*k -> k), as OpenCV's
//     convertTo(CV_8U, 1/257.) does.
//   - gray is replicated to R = G = B; gray+alpha keeps the gray; RGBA drops the alpha (no
//     compositing); BGR(A) as OpenCV decodes it is reordered to RGB.
//   - EXIF orientation is ignored (the pixels are used as stored, like cv::IMREAD_UNCHANGED).
//
// Before anything is decoded, the declared dimensions are read from the file header (PNG IHDR,
// JPEG SOF, BMP DIB header, PNM/PAM header; TIFF and WebP rely on OpenCV's own limits; any other
// format is refused without being handed to OpenCV) and an image whose decoded size would exceed
// ImageLimits is refused with the memory it would need. Truncated or corrupt PNG (chunk structure
// ends before IEND, or a chunk CRC mismatch) and truncated JPEG (no EOI marker after the scan) files are refused before decoding too, since
// libjpeg would otherwise fill the missing rows with gray.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"

namespace dvanet::io {

struct ImageLimits {
  int max_side = 16384;                 // pixels, per side
  uint64_t max_bytes = uint64_t(1) << 30;  // decoded bytes (width * height * channels * bytes/sample)
};

// What a file header declares (without decoding the pixels).
struct ImageHeader {
  std::string format;   // "PNG", "JPEG"
  int width = 0;
  int height = 0;
  int channels = 0;     // as decoded with cv::IMREAD_UNCHANGED
  int bit_depth = 8;    // bits per sample after decoding (8 or 16)
  uint64_t decoded_bytes() const {
    return uint64_t(width) * uint64_t(height) * uint64_t(channels) * uint64_t(bit_depth > 8 ? 2 : 1);
  }
};

// Parses the header of an in-memory PNG, JPEG, BMP or PNM/PAM file. Returns false for other formats;
// throws InputError naming `name` for one whose header is malformed (or, PNG/JPEG, whose data is
// truncated).
bool peek_image_header(const std::vector<uint8_t>& file, const std::string& name, ImageHeader* header);

// CRC-32 as PNG uses it (ISO 3309; chain by passing the previous result as `crc`).
uint32_t png_crc32(const uint8_t* data, size_t n, uint32_t crc = 0);

// Throws InputError naming `name` when the header's dimensions exceed the limits ("... would need
// 2.0 GiB to decode, above the limit of 1.0 GiB").
void check_image_limits(const ImageHeader& header, const std::string& name, const ImageLimits& limits = {});

// Loads an image file as 8-bit RGB. Throws InputError naming the path: missing, unreadable,
// empty, truncated, undecodable, too large, or of an unsupported sample type.
ImageRGB8 load_image_rgb8(const std::string& path, const ImageLimits& limits = {});

// Decodes an in-memory file (as load_image_rgb8 does after reading it).
ImageRGB8 decode_image_rgb8(const std::vector<uint8_t>& file, const std::string& name, const ImageLimits& limits = {});

// Splits a side-by-side pair (left view in the left half). Throws InputError naming `name` when
// the width is odd.
void split_side_by_side(const ImageRGB8& pair, const std::string& name, ImageRGB8* left, ImageRGB8* right);

// Crop of an RGB image (x, y, w, h inside the image).
ImageRGB8 crop_rgb8(const ImageRGB8& im, int x, int y, int w, int h);

// Human-readable byte count: "768.0 MiB", "2.0 GiB".
std::string format_bytes(uint64_t bytes);

}  // namespace dvanet::io
