#include "io/outputs.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

namespace dvanet::io {

namespace fs = std::filesystem;

namespace {

std::atomic<unsigned> g_tmp_counter{0};

std::string temp_name_for(const std::string& path) {
  const fs::path p(path);
  const std::string base = p.filename().string();
  const std::string tmp = "." + base + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(g_tmp_counter++);
  return (p.parent_path() / tmp).string();
}

// Writes the bytes to a new file `tmp`; throws OutputError naming `shown` on failure.
void write_new_file(const std::string& tmp, const std::vector<uint8_t>& bytes, const std::string& shown) {
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
  if (fd < 0) throw OutputError(shown + ": cannot create a file: " + std::strerror(errno));
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t w = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (w < 0) {
      if (errno == EINTR) continue;
      const int e = errno;
      ::close(fd);
      ::unlink(tmp.c_str());
      throw OutputError(shown + ": write failed: " + std::strerror(e));
    }
    done += size_t(w);
  }
  if (::fsync(fd) != 0 && errno != EINVAL && errno != EROFS) {
    const int e = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    throw OutputError(shown + ": write failed: " + std::strerror(e));
  }
  if (::close(fd) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    throw OutputError(shown + ": write failed: " + std::strerror(e));
  }
}

void put_f32(std::vector<uint8_t>& out, float v) {
  uint32_t u;
  std::memcpy(&u, &v, 4);
  for (int i = 0; i < 4; ++i) out.push_back(uint8_t(u >> (8 * i)));
}

}  // namespace

void write_file_atomic(const std::string& path, const std::vector<uint8_t>& bytes) {
  const std::string tmp = temp_name_for(path);
  write_new_file(tmp, bytes, path);
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    throw OutputError(path + ": cannot rename the temporary file into place: " + std::strerror(e));
  }
}

StagedFiles::~StagedFiles() { discard(); }

void StagedFiles::add(const std::string& path, const std::vector<uint8_t>& bytes) {
  const std::string tmp = temp_name_for(path);
  write_new_file(tmp, bytes, path);
  temps_.push_back(tmp);
  finals_.push_back(path);
}

void StagedFiles::commit() {
  for (size_t i = 0; i < temps_.size(); ++i) {
    if (std::rename(temps_[i].c_str(), finals_[i].c_str()) != 0) {
      const int e = errno;
      for (size_t j = 0; j < i; ++j) ::unlink(finals_[j].c_str());  // all or nothing
      const std::string what = finals_[i];
      temps_.erase(temps_.begin(), temps_.begin() + long(i));
      finals_.erase(finals_.begin(), finals_.begin() + long(i));
      discard();
      throw OutputError(what + ": cannot rename the temporary file into place: " + std::strerror(e));
    }
  }
  temps_.clear();
}

void StagedFiles::discard() noexcept {
  for (const auto& t : temps_) ::unlink(t.c_str());
  temps_.clear();
  finals_.clear();
}

uint16_t disparity_to_u16(float d) {
  if (!std::isfinite(d)) return 0;
  const double v = std::round(double(d) * 256.0);
  if (v < 1.0) return 1;
  if (v > 65535.0) return 65535;
  return uint16_t(v);
}

std::vector<uint16_t> disparity_to_u16(const std::vector<float>& d) {
  std::vector<uint16_t> out(d.size());
  for (size_t i = 0; i < d.size(); ++i) out[i] = disparity_to_u16(d[i]);
  return out;
}

std::vector<uint8_t> encode_png16(const std::vector<uint16_t>& v, int width, int height) {
  if (width <= 0 || height <= 0 || v.size() != size_t(width) * size_t(height))
    throw OutputError("PNG16: " + std::to_string(v.size()) + " values for " + std::to_string(width) + "x" + std::to_string(height));
  const cv::Mat m(height, width, CV_16UC1, const_cast<uint16_t*>(v.data()));
  std::vector<uint8_t> out;
  if (!cv::imencode(".png", m, out)) throw OutputError("PNG16: encoding failed");
  return out;
}

std::vector<uint8_t> encode_rgb_png(const ImageRGB8& im) {
  if (im.width <= 0 || im.height <= 0 || im.data.size() != size_t(im.width) * size_t(im.height) * 3)
    throw OutputError("RGB PNG: " + std::to_string(im.data.size()) + " bytes for " + std::to_string(im.width) + "x" +
                      std::to_string(im.height));
  cv::Mat bgr;
  cv::cvtColor(cv::Mat(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.data.data())), bgr, cv::COLOR_RGB2BGR);
  std::vector<uint8_t> out;
  if (!cv::imencode(".png", bgr, out)) throw OutputError("RGB PNG: encoding failed");
  return out;
}

std::vector<uint8_t> encode_disparity_color_png(const std::vector<float>& d, int width, int height) {
  if (width <= 0 || height <= 0 || d.size() != size_t(width) * size_t(height))
    throw OutputError("colour PNG: " + std::to_string(d.size()) + " values for " + std::to_string(width) + "x" + std::to_string(height));
  float lo = std::numeric_limits<float>::infinity(), hi = -lo;
  for (float v : d)
    if (std::isfinite(v)) {
      lo = std::min(lo, v);
      hi = std::max(hi, v);
    }
  const double range = hi > lo ? double(hi) - double(lo) : 1.0;
  cv::Mat gray(height, width, CV_8UC1), valid(height, width, CV_8UC1);
  for (int y = 0; y < height; ++y)
    for (int x = 0; x < width; ++x) {
      const float v = d[size_t(y) * width + x];
      const bool ok = std::isfinite(v);
      valid.at<uint8_t>(y, x) = ok ? 255 : 0;
      gray.at<uint8_t>(y, x) = ok ? cv::saturate_cast<uint8_t>((double(v) - lo) / range * 255.0) : 0;
    }
  cv::Mat bgr;
  cv::applyColorMap(gray, bgr, cv::COLORMAP_TURBO);
  bgr.setTo(cv::Scalar(0, 0, 0), valid == 0);
  std::vector<uint8_t> out;
  if (!cv::imencode(".png", bgr, out)) throw OutputError("colour PNG: encoding failed");
  return out;
}

std::vector<float> metric_depth(const std::vector<float>& disp, double focal, double baseline, double doffs) {
  std::vector<float> z(disp.size());
  const double fb = focal * baseline;
  for (size_t i = 0; i < disp.size(); ++i) {
    const double den = double(disp[i]) + doffs;
    z[i] = (std::isfinite(den) && den > 0) ? float(fb / den) : std::numeric_limits<float>::infinity();
  }
  return z;
}

std::vector<PlyPoint> point_cloud(const std::vector<float>& depth, const ImageRGB8& im, double focal, double cx, double cy) {
  if (depth.size() != size_t(im.width) * size_t(im.height) || im.data.size() != depth.size() * 3)
    throw OutputError("point cloud: depth of " + std::to_string(depth.size()) + " values for a " + std::to_string(im.width) + "x" +
                      std::to_string(im.height) + " image");
  std::vector<PlyPoint> pts;
  pts.reserve(depth.size());
  for (int y = 0; y < im.height; ++y)
    for (int x = 0; x < im.width; ++x) {
      const size_t i = size_t(y) * im.width + x;
      const double z = depth[i];
      if (!std::isfinite(z) || z <= 0) continue;
      PlyPoint p;
      p.x = float((x - cx) * z / focal);
      p.y = float((y - cy) * z / focal);
      p.z = float(z);
      p.r = im.data[i * 3 + 0];
      p.g = im.data[i * 3 + 1];
      p.b = im.data[i * 3 + 2];
      pts.push_back(p);
    }
  return pts;
}

std::vector<uint8_t> encode_ply(const std::vector<PlyPoint>& pts) {
  const std::string header =
      "ply\nformat binary_little_endian 1.0\ncomment dvanet-cl point cloud (left view)\nelement vertex " +
      std::to_string(pts.size()) +
      "\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n"
      "end_header\n";
  std::vector<uint8_t> out(header.begin(), header.end());
  out.reserve(out.size() + pts.size() * 15);
  for (const auto& p : pts) {
    put_f32(out, p.x);
    put_f32(out, p.y);
    put_f32(out, p.z);
    out.push_back(p.r);
    out.push_back(p.g);
    out.push_back(p.b);
  }
  return out;
}

PlyCloud decode_ply(const std::vector<uint8_t>& b, const std::string& name) {
  // Header: text lines up to "end_header\n".
  static const char kEnd[] = "end_header\n";
  auto it = std::search(b.begin(), b.end(), kEnd, kEnd + sizeof(kEnd) - 1);
  if (b.size() < 4 || std::memcmp(b.data(), "ply\n", 4) != 0) throw InputError(name + ": not a PLY file");
  if (it == b.end()) throw InputError(name + ": PLY header has no end_header");
  const size_t data_start = size_t(it - b.begin()) + sizeof(kEnd) - 1;
  std::istringstream hs(std::string(b.begin(), it));
  std::string line;
  PlyCloud c;
  long long count = -1;
  bool in_vertex = false;
  struct Prop {
    std::string name;
    std::string type;
    size_t offset;
  };
  std::vector<Prop> props;
  size_t stride = 0;
  static const std::map<std::string, size_t> sizes = {
      {"char", 1},  {"uchar", 1},  {"int8", 1},  {"uint8", 1},  {"short", 2},  {"ushort", 2},   {"int16", 2},  {"uint16", 2},
      {"int", 4},   {"uint", 4},   {"int32", 4}, {"uint32", 4}, {"float", 4},  {"float32", 4},  {"double", 8}, {"float64", 8}};
  std::getline(hs, line);  // "ply"
  while (std::getline(hs, line)) {
    std::istringstream ls(line);
    std::string kw;
    ls >> kw;
    if (kw == "format") {
      std::string ver;
      ls >> c.format >> ver;
      if (c.format != "binary_little_endian") throw InputError(name + ": PLY format '" + c.format + "' (binary_little_endian expected)");
    } else if (kw == "element") {
      std::string el;
      long long n = -1;
      ls >> el >> n;
      if (el == "vertex") {
        if (n < 0) throw InputError(name + ": bad PLY vertex count");
        count = n;
        in_vertex = true;
      } else {
        if (count >= 0) in_vertex = false;
        if (n != 0) throw InputError(name + ": PLY element '" + el + "' is not supported");
      }
    } else if (kw == "property" && in_vertex) {
      std::string type, pname;
      ls >> type >> pname;
      const auto s = sizes.find(type);
      if (s == sizes.end()) throw InputError(name + ": PLY property type '" + type + "' is not supported");
      props.push_back({pname, type, stride});
      c.properties.push_back(pname);
      stride += s->second;
    } else if (kw == "comment" || kw == "obj_info" || kw.empty()) {
    } else {
      throw InputError(name + ": unexpected PLY header line '" + line + "'");
    }
  }
  if (c.format.empty()) throw InputError(name + ": PLY header has no format line");
  if (count < 0) throw InputError(name + ": PLY header has no vertex element");
  auto find = [&](const char* n, const char* t1, const char* t2) -> const Prop& {
    for (const auto& p : props)
      if (p.name == n) {
        if (p.type != t1 && p.type != t2) throw InputError(name + ": PLY property " + n + " has type " + p.type);
        return p;
      }
    throw InputError(name + ": PLY vertex has no property " + std::string(n));
  };
  const Prop &px = find("x", "float", "float32"), &py = find("y", "float", "float32"), &pz = find("z", "float", "float32");
  const Prop &pr = find("red", "uchar", "uint8"), &pg = find("green", "uchar", "uint8"), &pb = find("blue", "uchar", "uint8");
  if (uint64_t(b.size() - data_start) < uint64_t(count) * stride)
    throw InputError(name + ": truncated PLY data: " + std::to_string(b.size() - data_start) + " bytes for " + std::to_string(count) +
                     " vertices of " + std::to_string(stride) + " bytes");
  c.points.resize(size_t(count));
  auto f32 = [&](size_t off) {
    uint32_t u = uint32_t(b[off]) | (uint32_t(b[off + 1]) << 8) | (uint32_t(b[off + 2]) << 16) | (uint32_t(b[off + 3]) << 24);
    float v;
    std::memcpy(&v, &u, 4);
    return v;
  };
  for (size_t i = 0; i < size_t(count); ++i) {
    const size_t o = data_start + i * stride;
    auto& p = c.points[i];
    p.x = f32(o + px.offset);
    p.y = f32(o + py.offset);
    p.z = f32(o + pz.offset);
    p.r = b[o + pr.offset];
    p.g = b[o + pg.offset];
    p.b = b[o + pb.offset];
  }
  return c;
}

std::vector<uint8_t> read_file_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open: " + std::strerror(errno));
  return std::vector<uint8_t>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

PlyCloud read_ply(const std::string& path) { return decode_ply(read_file_bytes(path), path); }

std::vector<std::string> bundled_weights_candidates(const std::string& exe_path) {
  std::vector<std::string> c;
  if (!exe_path.empty()) {
    const fs::path dir = fs::path(exe_path).parent_path();
    c.push_back((dir / ".." / "models" / kBundledWeightsName).lexically_normal().string());
    c.push_back((dir / ".." / "share" / "dvanet-cl" / "models" / kBundledWeightsName).lexically_normal().string());
  }
#ifdef DVANET_SOURCE_DIR
  c.push_back((fs::path(DVANET_SOURCE_DIR) / "models" / kBundledWeightsName).string());
#else
  // This file is src/io/outputs.cpp of the source tree; CMake compiles it by its absolute path.
  const fs::path self(__FILE__);
  if (self.is_absolute()) c.push_back((self.parent_path().parent_path().parent_path() / "models" / kBundledWeightsName).string());
#endif
#ifdef DVANET_INSTALL_DATADIR
  c.push_back((fs::path(DVANET_INSTALL_DATADIR) / "models" / kBundledWeightsName).string());
#endif
  std::vector<std::string> unique;
  for (const auto& p : c)
    if (std::find(unique.begin(), unique.end(), p) == unique.end()) unique.push_back(p);
  return unique;
}

std::string find_bundled_weights(const std::string& exe_path) {
  for (const auto& p : bundled_weights_candidates(exe_path)) {
    std::error_code ec;
    if (fs::is_regular_file(p, ec)) return p;
  }
  return "";
}

}  // namespace dvanet::io
