// Stereo calibration files (OpenCV FileStorage YAML/XML) and rectification (include/dvanet/rectify.hpp).
//
// The files are hostile input: they are read by io::parse_filestorage (src/io/filestorage.hpp says
// why not by cv::FileStorage), and a matrix's declared rows x cols is checked against the few
// elements a calibration needs before its data is looked at.
#include "dvanet/rectify.hpp"

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <map>
#include <sstream>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "dvanet/errors.hpp"
#include "io/filestorage.hpp"

namespace dvanet {

namespace {

constexpr size_t kMaxFileBytes = size_t(1) << 20;  // a calibration is a few kB
constexpr int kMaxElements = 16;                   // the largest matrix read is 3x3 / 1x14

struct Values {
  int rows = 0, cols = 0;
  std::vector<double> v;
  std::string file;  // where it was read
};

std::string num(double v) {
  std::ostringstream s;
  s.precision(10);
  s << v;
  return s.str();
}

[[noreturn]] void fail(const std::string& file, const std::string& key, const std::string& what) {
  throw InputError(file + ": " + key + ": " + what);
}

double real_of(const std::string& tok, const std::string& file, const std::string& key) {
  std::string low;
  for (char ch : tok) low += char(std::tolower(static_cast<unsigned char>(ch)));
  if (low == ".nan" || low == "nan" || low == ".inf" || low == "+.inf" || low == "-.inf" || low == "inf" || low == "-inf")
    fail(file, key, "non-finite value " + tok);
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(tok.c_str(), &end);
  if (tok.empty() || end != tok.c_str() + tok.size() || (errno == ERANGE && std::fabs(v) > 1)) fail(file, key, "'" + tok.substr(0, 40) + "' is not a number");
  if (!std::isfinite(v)) fail(file, key, "non-finite value " + tok);
  return v;
}

int int_of(const io::FsNode* n, const std::string& file, const std::string& key, int lo, int hi, const char* what) {
  if (!n || n->kind != io::FsNode::Scalar) fail(file, key, std::string("expected ") + what);
  const double v = real_of(n->text, file, key);
  if (!(v == std::floor(v)) || v < lo || v > hi) fail(file, key, std::string("expected ") + what + ", got " + n->text.substr(0, 40));
  return int(v);
}

// A matrix node: an "opencv-matrix" map (rows, cols, dt, data) as cv::FileStorage writes a cv::Mat,
// or a plain sequence of numbers (taken as 1 x n).
Values read_matrix(const io::FsNode& n, const std::string& file, const std::string& key) {
  Values out;
  out.file = file;
  std::vector<std::string> data;
  if (n.kind == io::FsNode::Map) {
    out.rows = int_of(n.find("rows"), file, key, 0, 1 << 30, "integer rows");
    out.cols = int_of(n.find("cols"), file, key, 0, 1 << 30, "integer cols");
    if (out.rows <= 0 || out.cols <= 0 || out.rows > kMaxElements || out.cols > kMaxElements ||
        out.rows * out.cols > kMaxElements)
      fail(file, key, "unexpected matrix size " + std::to_string(out.rows) + "x" + std::to_string(out.cols));
    if (const io::FsNode* dt = n.find("dt")) {
      const std::string t = dt->kind == io::FsNode::Scalar ? dt->text : "?";
      if (t.size() != 1 || std::string("ucwsifd").find(t[0]) == std::string::npos)
        fail(file, key, "expected a single-channel matrix, dt is '" + t.substr(0, 20) + "'");
    }
    const io::FsNode* d = n.find("data");
    if (!d || d->kind == io::FsNode::Map) fail(file, key, "a matrix needs a data sequence");
    data = d->kind == io::FsNode::Seq ? d->items : std::vector<std::string>{d->text};
    if (int(data.size()) != out.rows * out.cols)
      fail(file, key, "data holds " + std::to_string(data.size()) + " values for a " + std::to_string(out.rows) + "x" +
                          std::to_string(out.cols) + " matrix");
  } else if (n.kind == io::FsNode::Seq) {
    data = n.items;
    if (data.empty() || data.size() > size_t(kMaxElements))
      fail(file, key, "unexpected number of values " + std::to_string(data.size()));
    out.rows = 1;
    out.cols = int(data.size());
  } else {
    fail(file, key, "expected a matrix");
  }
  for (const auto& t : data) out.v.push_back(real_of(t, file, key));
  return out;
}

struct Parsed {
  std::map<std::string, Values> mats;   // canonical names K1 K2 D1 D2 R T
  std::map<std::string, Values> sizes;  // image_width, image_height (1x1)
};

// One file's keys, merged into `p` (a key seen before must hold the same values).
void parse_one(const std::string& name, const std::string& text, Parsed* p) {
  if (text.size() > kMaxFileBytes)
    throw InputError(name + ": " + std::to_string(text.size()) + " bytes, too large for a calibration file (at most 1 MiB)");
  if (text.find_first_not_of(" \t\r\n") == std::string::npos) throw InputError(name + ": empty calibration file");
  if (text.find('\0') != std::string::npos) throw InputError(name + ": not a text file (NUL byte)");
  const io::FsNode root = io::parse_filestorage(text, name);
  auto merge = [&](std::map<std::string, Values>& into, const std::string& key, Values v) {
    auto it = into.find(key);
    if (it == into.end()) {
      into.emplace(key, std::move(v));
    } else if (it->second.v != v.v || it->second.rows != v.rows || it->second.cols != v.cols) {
      fail(name, key, "differs from its value in " + it->second.file);
    }
  };
  const std::pair<const char*, const char*> mats[] = {{"K1", "M1"}, {"K2", "M2"}, {"D1", nullptr},
                                                      {"D2", nullptr}, {"R", nullptr}, {"T", nullptr}};
  for (const auto& [key, alias] : mats) {
    const io::FsNode* a = root.find(key);
    const io::FsNode* b = alias ? root.find(alias) : nullptr;
    if (a && b) fail(name, key, std::string("given twice (as ") + key + " and " + alias + ")");
    if (a) merge(p->mats, key, read_matrix(*a, name, key));
    if (b) merge(p->mats, key, read_matrix(*b, name, alias));
  }
  auto size_value = [&](const io::FsNode* n, const std::string& key) {
    Values v;
    v.rows = v.cols = 1;
    v.file = name;
    v.v = {double(int_of(n, name, key, 1, 1000000, "a positive integer"))};
    return v;
  };
  for (const char* key : {"image_width", "image_height"})
    if (const io::FsNode* n = root.find(key)) merge(p->sizes, key, size_value(n, key));
  if (const io::FsNode* sz = root.find("image_size")) {
    if (sz->kind != io::FsNode::Seq || sz->items.size() != 2) fail(name, "image_size", "expected [width, height]");
    io::FsNode w, h;
    w.text = sz->items[0];
    h.text = sz->items[1];
    merge(p->sizes, "image_width", size_value(&w, "image_size"));
    merge(p->sizes, "image_height", size_value(&h, "image_size"));
  }
}

void check_camera(const Values& k, const std::string& key) {
  if (k.v.size() != 9 || k.rows != 3) fail(k.file, key, "must be a 3x3 matrix, got " + std::to_string(k.rows) + "x" + std::to_string(k.cols));
  const auto& m = k.v;
  if (!(m[0] > 0) || !(m[4] > 0)) fail(k.file, key, "the focal lengths fx, fy must be positive");
  if (m[3] != 0 || m[6] != 0 || m[7] != 0 || m[8] != 1)
    fail(k.file, key, "must be a camera matrix [fx s cx; 0 fy cy; 0 0 1]");
}

void check_distortion(const Values& d, const std::string& key) {
  const size_t n = d.v.size();
  if ((d.rows != 1 && d.cols != 1) || (n != 4 && n != 5 && n != 8 && n != 12 && n != 14))
    fail(d.file, key,
         "must hold 4, 5, 8, 12 or 14 distortion coefficients in one row or column, got " + std::to_string(d.rows) + "x" +
             std::to_string(d.cols));
}

}  // namespace

StereoCalibration parse_stereo_calibration(const std::vector<std::pair<std::string, std::string>>& files) {
  if (files.empty()) throw InputError("no calibration file given");
  Parsed p;
  std::string names;
  for (const auto& [name, text] : files) {
    parse_one(name, text, &p);
    names += (names.empty() ? "" : " + ") + name;
  }
  const std::pair<const char*, const char*> need[] = {{"K1", " (or M1)"}, {"D1", ""}, {"K2", " (or M2)"},
                                                      {"D2", ""},         {"R", ""},  {"T", ""}};
  for (const auto& [key, alias] : need)
    if (!p.mats.count(key)) throw InputError(names + ": no key " + key + alias + " (a stereo calibration needs K1 D1 K2 D2 R T)");

  StereoCalibration c;
  const Values &k1 = p.mats["K1"], &k2 = p.mats["K2"], &d1 = p.mats["D1"], &d2 = p.mats["D2"], &r = p.mats["R"],
               &t = p.mats["T"];
  check_camera(k1, "K1");
  check_camera(k2, "K2");
  check_distortion(d1, "D1");
  check_distortion(d2, "D2");
  std::copy(k1.v.begin(), k1.v.end(), c.K1.begin());
  std::copy(k2.v.begin(), k2.v.end(), c.K2.begin());
  c.D1 = d1.v;
  c.D2 = d2.v;
  if (r.v.size() == 9 && r.rows == 3) {
    std::copy(r.v.begin(), r.v.end(), c.R.begin());
  } else if (r.v.size() == 3 && (r.rows == 1 || r.cols == 1)) {  // a Rodrigues rotation vector
    cv::Mat rm;
    cv::Rodrigues(cv::Mat(3, 1, CV_64F, const_cast<double*>(r.v.data())).clone(), rm);
    for (int i = 0; i < 9; ++i) c.R[size_t(i)] = rm.at<double>(i / 3, i % 3);
  } else {
    fail(r.file, "R", "must be a 3x3 rotation matrix (or a 3-vector), got " + std::to_string(r.rows) + "x" + std::to_string(r.cols));
  }
  {
    const cv::Matx33d m(c.R.data());
    const cv::Matx33d e = m.t() * m - cv::Matx33d::eye();
    double worst = 0;
    for (int i = 0; i < 9; ++i) worst = std::max(worst, std::fabs(e.val[i]));
    if (worst > 1e-3 || cv::determinant(m) < 0)
      fail(r.file, "R", "is not a rotation (R^T R differs from I by " + num(worst) + ", det " + num(cv::determinant(m)) + ")");
  }
  if (t.v.size() != 3 || (t.rows != 1 && t.cols != 1))
    fail(t.file, "T", "must be a 3-vector, got " + std::to_string(t.rows) + "x" + std::to_string(t.cols));
  std::copy(t.v.begin(), t.v.end(), c.T.begin());
  if (c.T[0] == 0 && c.T[1] == 0 && c.T[2] == 0) fail(t.file, "T", "is zero (the two cameras at the same place)");
  if (p.sizes.count("image_width") != p.sizes.count("image_height"))
    throw InputError(names + ": image_width and image_height go together");
  if (p.sizes.count("image_width")) {
    c.image_width = int(p.sizes["image_width"].v[0]);
    c.image_height = int(p.sizes["image_height"].v[0]);
  }
  return c;
}

StereoCalibration load_stereo_calibration(const std::vector<std::string>& files) {
  std::vector<std::pair<std::string, std::string>> texts;
  for (const auto& path : files) {
    std::ifstream f(path, std::ios::binary);
    if (!f) throw InputError(path + ": cannot open calibration file: " + std::strerror(errno));
    std::string text;
    char buf[65536];
    while (f.read(buf, sizeof buf) || f.gcount() > 0) {
      text.append(buf, size_t(f.gcount()));
      if (text.size() > kMaxFileBytes) break;  // parse_one refuses it, naming the file
    }
    if (f.bad()) throw InputError(path + ": cannot read calibration file (is it a directory?)");
    texts.emplace_back(path, std::move(text));
  }
  return parse_stereo_calibration(texts);
}

// ---------------------------------------------------------------------------------- Rectifier

struct Rectifier::Impl {
  int w = 0, h = 0;
  cv::Mat R1, R2, P1, P2, Q;
  cv::Mat map1x, map1y, map2x, map2y;
};

Rectifier::Rectifier(const StereoCalibration& c, int width, int height) : impl_(std::make_unique<Impl>()) {
  if (width <= 0 || height <= 0) throw InputError("rectification: invalid image size " + std::to_string(width) + "x" + std::to_string(height));
  if (c.image_width > 0 && (c.image_width != width || c.image_height != height))
    throw InputError("the calibration is for " + std::to_string(c.image_width) + "x" + std::to_string(c.image_height) +
                     " images (image_width, image_height) but the images are " + std::to_string(width) + "x" +
                     std::to_string(height));
  Impl& m = *impl_;
  m.w = width;
  m.h = height;
  const cv::Mat K1(3, 3, CV_64F, const_cast<double*>(c.K1.data())), K2(3, 3, CV_64F, const_cast<double*>(c.K2.data()));
  const cv::Mat R(3, 3, CV_64F, const_cast<double*>(c.R.data())), T(3, 1, CV_64F, const_cast<double*>(c.T.data()));
  const cv::Mat D1 = c.D1.empty() ? cv::Mat() : cv::Mat(1, int(c.D1.size()), CV_64F, const_cast<double*>(c.D1.data()));
  const cv::Mat D2 = c.D2.empty() ? cv::Mat() : cv::Mat(1, int(c.D2.size()), CV_64F, const_cast<double*>(c.D2.data()));
  const cv::Size size(width, height);
  try {
    cv::stereoRectify(K1, D1, K2, D2, size, R, T, m.R1, m.R2, m.P1, m.P2, m.Q, cv::CALIB_ZERO_DISPARITY, 0.0, size);
  } catch (const cv::Exception& e) {
    throw InputError(std::string("rectification: cv::stereoRectify refused the calibration: ") + (e.err.empty() ? e.what() : e.err));
  }
  const double f = m.P1.at<double>(0, 0);
  if (!std::isfinite(f) || !(f > 0) || !cv::checkRange(m.P1) || !cv::checkRange(m.P2))
    throw InputError("rectification: the calibration gives no usable rectified camera (focal " + num(f) + ")");
  const double tx = m.P2.at<double>(0, 3), ty = m.P2.at<double>(1, 3);
  if (std::fabs(ty) > std::fabs(tx))
    throw InputError("rectification: the calibration describes a vertical rig (T = [" + num(c.T[0]) + ", " + num(c.T[1]) + ", " +
                     num(c.T[2]) + "]); the network needs the views side by side");
  if (!(baseline() > 0))
    throw InputError("rectification: the right camera is to the left of the left one (T_x = " + num(c.T[0]) +
                     " > 0); swap the views (and the calibration)");
  cv::initUndistortRectifyMap(K1, D1, m.R1, m.P1, size, CV_32FC1, m.map1x, m.map1y);
  cv::initUndistortRectifyMap(K2, D2, m.R2, m.P2, size, CV_32FC1, m.map2x, m.map2y);
}

Rectifier::~Rectifier() = default;
Rectifier::Rectifier(Rectifier&&) noexcept = default;
Rectifier& Rectifier::operator=(Rectifier&&) noexcept = default;

void Rectifier::rectify(const ImageRGB8& left, const ImageRGB8& right, ImageRGB8* left_out, ImageRGB8* right_out) const {
  const Impl& m = *impl_;
  auto one = [&](const ImageRGB8& in, const char* what, const cv::Mat& mx, const cv::Mat& my, ImageRGB8* out) {
    if (in.width != m.w || in.height != m.h || in.data.size() != size_t(in.width) * size_t(in.height) * 3)
      throw InputError(std::string("rectification: the ") + what + " view is " + std::to_string(in.width) + "x" +
                       std::to_string(in.height) + ", the rectifier was made for " + std::to_string(m.w) + "x" + std::to_string(m.h));
    const cv::Mat src(m.h, m.w, CV_8UC3, const_cast<uint8_t*>(in.data.data()));
    ImageRGB8 o;
    o.width = m.w;
    o.height = m.h;
    o.data.resize(in.data.size());
    cv::Mat dst(m.h, m.w, CV_8UC3, o.data.data());
    cv::remap(src, dst, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0, 0, 0));
    *out = std::move(o);
  };
  one(left, "left", m.map1x, m.map1y, left_out);
  one(right, "right", m.map2x, m.map2y, right_out);
}

int Rectifier::width() const { return impl_->w; }
int Rectifier::height() const { return impl_->h; }
double Rectifier::focal() const { return impl_->P1.at<double>(0, 0); }
double Rectifier::baseline() const { return -impl_->P2.at<double>(0, 3) / impl_->P2.at<double>(0, 0); }
double Rectifier::cx() const { return impl_->P1.at<double>(0, 2); }
double Rectifier::cy() const { return impl_->P1.at<double>(1, 2); }

namespace {
template <size_t N>
std::array<double, N> flat(const cv::Mat& m) {
  std::array<double, N> a{};
  for (size_t i = 0; i < N; ++i) a[i] = m.at<double>(int(i) / m.cols, int(i) % m.cols);
  return a;
}
}  // namespace

std::array<double, 9> Rectifier::R1() const { return flat<9>(impl_->R1); }
std::array<double, 9> Rectifier::R2() const { return flat<9>(impl_->R2); }
std::array<double, 12> Rectifier::P1() const { return flat<12>(impl_->P1); }
std::array<double, 12> Rectifier::P2() const { return flat<12>(impl_->P2); }
std::array<double, 16> Rectifier::Q() const { return flat<16>(impl_->Q); }

}  // namespace dvanet
