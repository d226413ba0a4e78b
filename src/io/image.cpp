#include "io/image.hpp"

#include <algorithm>
#include <array>
#include <cctype>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "dvanet/errors.hpp"

namespace dvanet::io {

namespace fs = std::filesystem;

std::string format_bytes(uint64_t b) {
  char s[64];
  if (b >= (uint64_t(1) << 30))
    std::snprintf(s, sizeof s, "%.1f GiB", double(b) / double(uint64_t(1) << 30));
  else if (b >= (uint64_t(1) << 20))
    std::snprintf(s, sizeof s, "%.1f MiB", double(b) / double(1 << 20));
  else if (b >= 1024)
    std::snprintf(s, sizeof s, "%.1f KiB", double(b) / 1024.0);
  else
    std::snprintf(s, sizeof s, "%llu bytes", static_cast<unsigned long long>(b));
  return s;
}

namespace {

uint32_t be32(const uint8_t* p) { return (uint32_t(p[0]) << 24) | (uint32_t(p[1]) << 16) | (uint32_t(p[2]) << 8) | p[3]; }
uint16_t be16(const uint8_t* p) { return uint16_t((p[0] << 8) | p[1]); }

const uint8_t kPngSig[8] = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};

std::string hex32(uint32_t v) {
  char s[16];
  std::snprintf(s, sizeof s, "%08x", v);
  return s;
}

// PNG: the IHDR must be the first chunk; then the chunk structure is walked (lengths only, no
// CRC) to make sure the file reaches IEND, i.e. is not truncated.
void parse_png(const std::vector<uint8_t>& f, const std::string& name, ImageHeader* h) {
  const size_t n = f.size();
  if (n < 8 + 8 + 13 + 4) throw InputError(name + ": truncated PNG file (" + std::to_string(n) + " bytes, no complete IHDR)");
  if (be32(&f[8]) != 13 || std::memcmp(&f[12], "IHDR", 4) != 0)
    throw InputError(name + ": corrupt PNG file: the first chunk is not a 13-byte IHDR");
  const uint32_t w = be32(&f[16]), hh = be32(&f[20]);
  const int depth = f[24], color = f[25];
  if (w == 0 || hh == 0 || w > 0x7fffffffu || hh > 0x7fffffffu)
    throw InputError(name + ": corrupt PNG header: declared size " + std::to_string(w) + "x" + std::to_string(hh));
  if (depth != 1 && depth != 2 && depth != 4 && depth != 8 && depth != 16)
    throw InputError(name + ": corrupt PNG header: bit depth " + std::to_string(depth));
  int channels;
  switch (color) {
    case 0: channels = 1; break;  // gray
    case 2: channels = 3; break;  // RGB
    case 3: channels = 4; break;  // palette: expanded to BGR or BGRA (tRNS); count the larger
    case 4: channels = 4; break;  // gray + alpha: OpenCV expands it to BGRA
    case 6: channels = 4; break;  // RGBA
    default: throw InputError(name + ": corrupt PNG header: colour type " + std::to_string(color));
  }
  h->format = "PNG";
  h->width = int(w);
  h->height = int(hh);
  h->channels = channels;
  h->bit_depth = depth == 16 ? 16 : 8;

  size_t pos = 8;
  bool idat = false;
  while (true) {
    if (pos + 12 > n)
      throw InputError(name + ": truncated PNG file: it ends at byte " + std::to_string(n) + " before the IEND chunk");
    const uint64_t len = be32(&f[pos]);
    const std::string type(reinterpret_cast<const char*>(&f[pos + 4]), 4);
    if (len > 0x7fffffffu) throw InputError(name + ": corrupt PNG file: chunk " + type + " declares length " + std::to_string(len));
    const uint64_t end = uint64_t(pos) + 12 + len;
    if (end > n)
      throw InputError(name + ": truncated PNG file: chunk " + type + " at byte " + std::to_string(pos) + " needs " +
                       std::to_string(len) + " bytes but the file ends at byte " + std::to_string(n));
    const uint32_t want = be32(&f[size_t(end) - 4]), got = png_crc32(&f[pos + 4], size_t(len) + 4);
    if (want != got)
      throw InputError(name + ": corrupt PNG file: CRC mismatch in chunk " + type + " at byte " + std::to_string(pos) + " (stored " +
                       hex32(want) + ", computed " + hex32(got) + ")");
    if (type == "IDAT") idat = true;
    if (type == "IEND") break;
    pos = size_t(end);
  }
  if (!idat) throw InputError(name + ": corrupt PNG file: no IDAT chunk (no pixel data)");
}

// JPEG: the marker segments are walked up to the first SOFn (dimensions); a file whose scan data
// has no EOI marker after it is truncated.
void parse_jpeg(const std::vector<uint8_t>& f, const std::string& name, ImageHeader* h) {
  const size_t n = f.size();
  size_t pos = 2;
  bool found = false;
  while (!found) {
    while (pos < n && f[pos] == 0xFF && pos + 1 < n && f[pos + 1] == 0xFF) ++pos;  // fill bytes
    if (pos + 2 > n) throw InputError(name + ": truncated JPEG file: it ends at byte " + std::to_string(n) + " before the frame header (SOF)");
    if (f[pos] != 0xFF) throw InputError(name + ": corrupt JPEG file: no marker at byte " + std::to_string(pos));
    const int m = f[pos + 1];
    pos += 2;
    if (m == 0x01 || (m >= 0xD0 && m <= 0xD7)) continue;  // standalone markers
    if (m == 0xD9 || m == 0xDA)
      throw InputError(name + ": corrupt JPEG file: " + std::string(m == 0xD9 ? "EOI" : "SOS") + " before the frame header (SOF)");
    if (pos + 2 > n) throw InputError(name + ": truncated JPEG file: it ends at byte " + std::to_string(n) + " inside a marker");
    const size_t len = be16(&f[pos]);
    if (len < 2) throw InputError(name + ": corrupt JPEG file: marker segment of length " + std::to_string(len));
    if (pos + len > n)
      throw InputError(name + ": truncated JPEG file: a marker segment at byte " + std::to_string(pos) + " needs " +
                       std::to_string(len) + " bytes but the file ends at byte " + std::to_string(n));
    const bool sof = m >= 0xC0 && m <= 0xCF && m != 0xC4 && m != 0xC8 && m != 0xCC;
    if (sof) {
      if (len < 8) throw InputError(name + ": corrupt JPEG frame header (SOF of length " + std::to_string(len) + ")");
      const int precision = f[pos + 2];
      const int hh = be16(&f[pos + 3]), w = be16(&f[pos + 5]), comps = f[pos + 7];
      if (hh == 0 || w == 0)
        throw InputError(name + ": unsupported JPEG: declared size " + std::to_string(w) + "x" + std::to_string(hh) +
                         " (a height given later by a DNL marker is not supported)");
      if (comps != 1 && comps != 3 && comps != 4)
        throw InputError(name + ": corrupt JPEG frame header: " + std::to_string(comps) + " components");
      h->format = "JPEG";
      h->width = w;
      h->height = hh;
      h->channels = comps == 1 ? 1 : 3;  // YCbCr and CMYK decode to BGR
      h->bit_depth = precision > 8 ? 16 : 8;
      found = true;
    }
    pos += len;
  }
  // The entropy-coded data follows SOS; an intact file has an EOI marker after it.
  size_t sos = std::string::npos;
  for (size_t i = pos; i + 1 < n; ++i)
    if (f[i] == 0xFF && f[i + 1] == 0xDA) {
      sos = i;
      break;
    }
  if (sos == std::string::npos) throw InputError(name + ": truncated JPEG file: no scan (SOS) after the frame header");
  bool eoi = false;
  for (size_t i = sos + 2; i + 1 < n; ++i)
    if (f[i] == 0xFF && f[i + 1] == 0xD9) {
      eoi = true;
      break;
    }
  if (!eoi) throw InputError(name + ": truncated JPEG file: the scan data has no end-of-image marker (EOI)");
}

uint32_t le32(const uint8_t* p) { return uint32_t(p[0]) | (uint32_t(p[1]) << 8) | (uint32_t(p[2]) << 16) | (uint32_t(p[3]) << 24); }
uint16_t le16(const uint8_t* p) { return uint16_t(p[0] | (p[1] << 8)); }

void check_dims(int64_t w, int64_t hh, const char* format, const std::string& name) {
  if (w <= 0 || hh <= 0 || w > 0x7fffffff || hh > 0x7fffffff)
    throw InputError(name + ": corrupt " + format + " header: declared size " + std::to_string(w) + "x" + std::to_string(hh));
}

// BMP: the 14-byte file header, then a DIB header: BITMAPCOREHEADER (12 bytes: u16 width, height,
// planes, bit count) or BITMAPINFOHEADER and its successors (>= 40 bytes: i32 width, i32 height,
// negative for top-down rows, u16 planes, u16 bit count). Only files of at least 30 bytes get here.
void parse_bmp(const std::vector<uint8_t>& f, const std::string& name, ImageHeader* h) {
  const uint32_t dib = le32(&f[14]);
  int64_t w = 0, hh = 0;
  int bpp = 0;
  if (dib == 12) {
    w = le16(&f[18]), hh = le16(&f[20]), bpp = le16(&f[24]);
  } else if (dib >= 40 && dib <= 4096) {
    w = int32_t(le32(&f[18])), hh = int32_t(le32(&f[22])), bpp = le16(&f[28]);
    if (hh < 0) hh = -hh;
  } else {
    throw InputError(name + ": corrupt BMP header: DIB header of " + std::to_string(dib) + " bytes");
  }
  check_dims(w, hh, "BMP", name);
  h->format = "BMP";
  h->width = int(w);
  h->height = int(hh);
  h->channels = bpp == 32 ? 4 : 3;  // palette and 16/24-bit decode to BGR, 32-bit to BGRA
  h->bit_depth = 8;
}

// PNM: "P1".."P6", then width, height and (except the bitmaps P1 / P4) maxval, as decimal tokens
// separated by whitespace and '#' comments. PAM: "P7", then "WIDTH n", "HEIGHT n", "DEPTH n",
// "MAXVAL n" (and TUPLTYPE) lines up to "ENDHDR".
void parse_pnm(const std::vector<uint8_t>& f, const std::string& name, ImageHeader* h) {
  const int kind = f[1] - '0';
  size_t pos = 2;
  const size_t end = std::min<size_t>(f.size(), 4096);  // headers are short; more is not a header
  auto token = [&]() -> std::string {
    while (pos < end) {
      if (f[pos] == '#') {
        while (pos < end && f[pos] != '\n' && f[pos] != '\r') ++pos;
      } else if (std::isspace(f[pos])) {
        ++pos;
      } else {
        break;
      }
    }
    std::string t;
    while (pos < end && !std::isspace(f[pos]) && f[pos] != '#' && t.size() < 32) t += char(f[pos++]);
    return t;
  };
  auto number = [&](const std::string& t, const char* what) -> int64_t {
    if (t.empty() || t.size() > 10 || t.find_first_not_of("0123456789") != std::string::npos)
      throw InputError(name + ": corrupt PNM header: " + what + " '" + t.substr(0, 16) + "' is not a number");
    return std::stoll(t);
  };
  int64_t w = 0, hh = 0, maxval = 255, depth = (kind == 3 || kind == 6) ? 3 : 1;
  if (kind == 7) {
    for (int lines = 0;; ++lines) {
      const std::string key = token();
      if (key == "ENDHDR") break;
      if (key.empty() || lines > 64) throw InputError(name + ": corrupt PAM header: no ENDHDR line");
      if (key == "TUPLTYPE") {
        token();
        continue;
      }
      const int64_t v = number(token(), key.c_str());
      if (key == "WIDTH") w = v;
      else if (key == "HEIGHT") hh = v;
      else if (key == "DEPTH") depth = v;
      else if (key == "MAXVAL") maxval = v;
      else throw InputError(name + ": corrupt PAM header: unknown field '" + key.substr(0, 16) + "'");
    }
    if (depth < 1 || depth > 4) throw InputError(name + ": corrupt PAM header: depth " + std::to_string(depth));
  } else {
    w = number(token(), "width");
    hh = number(token(), "height");
    if (kind != 1 && kind != 4) maxval = number(token(), "maxval");
  }
  check_dims(w, hh, "PNM", name);
  if (maxval < 1 || maxval > 65535) throw InputError(name + ": corrupt PNM header: maxval " + std::to_string(maxval));
  h->format = "PNM";
  h->width = int(w);
  h->height = int(hh);
  h->channels = int(depth);
  h->bit_depth = maxval > 255 ? 16 : 8;
}

// Formats decoded without a header pre-check (their decoders bound their own allocations).
bool is_tiff(const std::vector<uint8_t>& f) {
  return f.size() >= 4 && ((f[0] == 'I' && f[1] == 'I' && f[2] == 42 && f[3] == 0) ||
                           (f[0] == 'M' && f[1] == 'M' && f[2] == 0 && f[3] == 42));
}
bool is_webp(const std::vector<uint8_t>& f) {
  return f.size() >= 12 && std::memcmp(f.data(), "RIFF", 4) == 0 && std::memcmp(&f[8], "WEBP", 4) == 0;
}

std::vector<uint8_t> read_whole_file(const std::string& path) {
  std::error_code ec;
  const auto st = fs::status(path, ec);
  if (ec || !fs::exists(st)) throw InputError(path + ": cannot open: no such file");
  if (fs::is_directory(st)) throw InputError(path + ": is a directory, not an image file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open: " + std::strerror(errno));
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  in.seekg(0);
  if (size < 0) throw InputError(path + ": cannot read (not a regular file?)");
  if (uint64_t(size) > (uint64_t(2) << 30)) throw InputError(path + ": file of " + format_bytes(uint64_t(size)) + " is larger than the 2 GiB accepted");
  std::vector<uint8_t> data(static_cast<size_t>(size));
  if (size > 0 && !in.read(reinterpret_cast<char*>(data.data()), size)) throw InputError(path + ": read error: " + std::strerror(errno));
  return data;
}

}  // namespace

uint32_t png_crc32(const uint8_t* data, size_t n, uint32_t crc) {
  static const auto table = [] {
    std::array<uint32_t, 256> t{};
    for (uint32_t i = 0; i < 256; ++i) {
      uint32_t c = i;
      for (int k = 0; k < 8; ++k) c = (c & 1) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  crc = ~crc;
  for (size_t i = 0; i < n; ++i) crc = table[(crc ^ data[i]) & 0xFF] ^ (crc >> 8);
  return ~crc;
}

bool peek_image_header(const std::vector<uint8_t>& f, const std::string& name, ImageHeader* h) {
  if (f.size() >= 8 && std::memcmp(f.data(), kPngSig, 8) == 0) {
    parse_png(f, name, h);
    return true;
  }
  if (f.size() >= 3 && f[0] == 0xFF && f[1] == 0xD8 && f[2] == 0xFF) {
    parse_jpeg(f, name, h);
    return true;
  }
  if (f.size() >= 30 && f[0] == 'B' && f[1] == 'M') {
    parse_bmp(f, name, h);
    return true;
  }
  if (f.size() >= 3 && f[0] == 'P' && f[1] >= '1' && f[1] <= '7' && std::isspace(f[2])) {
    parse_pnm(f, name, h);
    return true;
  }
  return false;
}

void check_image_limits(const ImageHeader& h, const std::string& name, const ImageLimits& lim) {
  const std::string dims = std::to_string(h.width) + "x" + std::to_string(h.height);
  const uint64_t bytes = h.decoded_bytes();
  const std::string what = std::to_string(h.channels) + " channel" + (h.channels == 1 ? "" : "s") + ", " +
                           std::to_string(h.bit_depth) + "-bit";
  if (h.width > lim.max_side || h.height > lim.max_side)
    throw InputError(name + ": declared size " + dims + " (" + what + ") exceeds the limit of " + std::to_string(lim.max_side) +
                     " pixels a side; decoding it would need " + format_bytes(bytes));
  if (bytes > lim.max_bytes)
    throw InputError(name + ": declared size " + dims + " (" + what + ") would need " + format_bytes(bytes) +
                     " to decode, above the limit of " + format_bytes(lim.max_bytes));
}

ImageRGB8 decode_image_rgb8(const std::vector<uint8_t>& file, const std::string& name, const ImageLimits& lim) {
  if (file.empty()) throw InputError(name + ": empty file (0 bytes)");
  ImageHeader h;
  if (peek_image_header(file, name, &h)) {
    check_image_limits(h, name, lim);
  } else if (!is_tiff(file) && !is_webp(file) && !(file.size() >= 2 && file[0] == 'B' && file[1] == 'M')) {
    // Only the formats above reach OpenCV: its other decoders (DICOM through GDCM, GDAL, OpenEXR,
    // JPEG 2000, ...) are a large attack surface for a stereo pair (a 134-byte DICOM-like file
    // made GDCM abort the process; fuzz/regressions/image/).
    static const char* hex = "0123456789abcdef";
    std::string first;
    for (size_t i = 0; i < std::min<size_t>(8, file.size()); ++i) first += std::string(i ? " " : "") + hex[file[i] >> 4] + hex[file[i] & 15];
    throw InputError(name + ": cannot decode: not a PNG, JPEG, BMP, PNM, TIFF or WebP file (first bytes " + first + ")");
  }

  cv::Mat m;
  try {
    m = cv::imdecode(cv::Mat(1, int(file.size()), CV_8UC1, const_cast<uint8_t*>(file.data())), cv::IMREAD_UNCHANGED);
  } catch (const cv::Exception& e) {
    throw InputError(name + ": cannot decode the image: " + e.msg);
  }
  if (m.empty())
    throw InputError(name + ": cannot decode the image (unknown format, or corrupt or truncated data)");
  if (m.dims != 2) throw InputError(name + ": not a 2-D image");
  if (m.cols > lim.max_side || m.rows > lim.max_side)
    throw InputError(name + ": image is " + std::to_string(m.cols) + "x" + std::to_string(m.rows) + ", above the limit of " +
                     std::to_string(lim.max_side) + " pixels a side");

  cv::Mat m8;
  switch (m.depth()) {
    case CV_8U: m8 = m; break;
    case CV_16U: m.convertTo(m8, CV_8U, 1.0 / 257.0); break;  // round(v / 257)
    default:
      throw InputError(name + ": unsupported sample type (" + std::string(cv::depthToString(m.depth())) +
                       "); 8- or 16-bit unsigned images are accepted");
  }
  cv::Mat rgb;
  switch (m8.channels()) {
    case 1: cv::cvtColor(m8, rgb, cv::COLOR_GRAY2RGB); break;
    case 2: {  // gray + alpha (some decoders): keep the gray
      cv::Mat g;
      cv::extractChannel(m8, g, 0);
      cv::cvtColor(g, rgb, cv::COLOR_GRAY2RGB);
      break;
    }
    case 3: cv::cvtColor(m8, rgb, cv::COLOR_BGR2RGB); break;
    case 4: cv::cvtColor(m8, rgb, cv::COLOR_BGRA2RGB); break;
    default:
      throw InputError(name + ": unsupported image with " + std::to_string(m8.channels()) + " channels");
  }
  ImageRGB8 out;
  out.width = rgb.cols;
  out.height = rgb.rows;
  out.data.resize(size_t(out.width) * out.height * 3);
  for (int y = 0; y < rgb.rows; ++y) std::memcpy(&out.data[size_t(y) * out.width * 3], rgb.ptr<uint8_t>(y), size_t(out.width) * 3);
  return out;
}

ImageRGB8 load_image_rgb8(const std::string& path, const ImageLimits& lim) {
  return decode_image_rgb8(read_whole_file(path), path, lim);
}

ImageRGB8 crop_rgb8(const ImageRGB8& im, int x, int y, int w, int h) {
  if (x < 0 || y < 0 || w < 0 || h < 0 || x + w > im.width || y + h > im.height)
    throw InputError("crop " + std::to_string(w) + "x" + std::to_string(h) + "+" + std::to_string(x) + "+" + std::to_string(y) +
                     " outside the " + std::to_string(im.width) + "x" + std::to_string(im.height) + " image");
  ImageRGB8 out;
  out.width = w;
  out.height = h;
  out.data.resize(size_t(w) * h * 3);
  for (int r = 0; r < h; ++r)
    std::memcpy(&out.data[size_t(r) * w * 3], &im.data[(size_t(y + r) * im.width + x) * 3], size_t(w) * 3);
  return out;
}

void split_side_by_side(const ImageRGB8& pair, const std::string& name, ImageRGB8* left, ImageRGB8* right) {
  if (pair.width % 2 != 0)
    throw InputError(name + ": side-by-side image has odd width " + std::to_string(pair.width) +
                     "; it must be two views of the same size (left view in the left half)");
  const int w = pair.width / 2;
  *left = crop_rgb8(pair, 0, 0, w, pair.height);
  *right = crop_rgb8(pair, w, 0, w, pair.height);
}

}  // namespace dvanet::io
