// Dataset readers of dvanet_eval (layouts: datasets.hpp; the default cameras and depth ranges are in
// defaults.cpp).
#include "eval/datasets.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "io/calib.hpp"
#include "io/image.hpp"
#include "io/npy.hpp"
#include "io/pfm.hpp"

namespace fs = std::filesystem;

namespace dvanet::eval {

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string lower(std::string s) {
  for (char& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

bool is_file(const fs::path& p) {
  std::error_code ec;
  return fs::is_regular_file(p, ec);
}
bool is_dir(const fs::path& p) {
  std::error_code ec;
  return fs::is_directory(p, ec);
}

// Files of `dir` (not recursive) whose extension (lower case) is one of `exts`, sorted.
std::vector<fs::path> files_in(const fs::path& dir, const std::vector<std::string>& exts) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (!it->is_regular_file(ec)) continue;
    const std::string e = lower(it->path().extension().string());
    if (std::find(exts.begin(), exts.end(), e) != exts.end()) out.push_back(it->path());
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::vector<fs::path> subdirs(const fs::path& dir) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec))
    if (it->is_directory(ec)) out.push_back(it->path());
  std::sort(out.begin(), out.end());
  return out;
}

std::string key_of(const fs::path& rel) {
  fs::path r = rel;
  r.replace_extension();
  return r.generic_string();
}

cv::Mat imread_file(const std::string& path, int flags) {
  if (!is_file(path)) throw InputError(path + ": no such file");
  std::ifstream f(path, std::ios::binary);
  std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  if (bytes.empty()) throw InputError(path + ": empty file");
  cv::Mat m;
  try {
    m = cv::imdecode(bytes, flags);
  } catch (const cv::Exception& e) {
    throw InputError(path + ": cannot decode the image (" + e.what() + ")");
  }
  if (m.empty()) throw InputError(path + ": cannot decode the image");
  return m;
}

// 16-bit PNG / 256 (KITTI, RSRD); 0 stays 0.
Disparity read_png16(const std::string& path) {
  const cv::Mat m = imread_file(path, cv::IMREAD_UNCHANGED);
  if (m.depth() != CV_16U || m.channels() != 1)
    throw InputError(path + ": a disparity PNG must be 16-bit gray (value / 256, KITTI convention); this one is " +
                     std::to_string(m.channels()) + "-channel " + (m.depth() == CV_8U ? "8-bit" : "non-16-bit"));
  Disparity d;
  d.width = m.cols;
  d.height = m.rows;
  d.data.resize(size_t(m.cols) * m.rows);
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x) d.data[size_t(y) * m.cols + x] = float(m.at<uint16_t>(y, x)) / 256.0f;
  return d;
}

void halve_rgb(ImageRGB8* im) {
  cv::Mat src(im->height, im->width, CV_8UC3, im->data.data());
  cv::Mat dst;
  cv::resize(src, dst, cv::Size(im->width / 2, im->height / 2), 0, 0, cv::INTER_AREA);
  ImageRGB8 out;
  out.width = dst.cols;
  out.height = dst.rows;
  out.data.assign(dst.data, dst.data + size_t(dst.cols) * dst.rows * 3);
  *im = std::move(out);
}

// Every second pixel (even rows and columns), times `scale`.
std::vector<float> subsample2(const std::vector<float>& v, int w, int h, float scale) {
  const int W = w / 2, H = h / 2;
  std::vector<float> out(size_t(W) * H);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) out[size_t(y) * W + x] = v[size_t(2 * y) * w + 2 * x] * scale;
  return out;
}

template <class T>
std::vector<T> crop_plane(const std::vector<T>& v, int w, int x, int y, int cw, int ch) {
  std::vector<T> out(size_t(cw) * ch);
  for (int r = 0; r < ch; ++r)
    std::copy_n(v.begin() + (size_t(y + r) * w + x), cw, out.begin() + size_t(r) * cw);
  return out;
}

std::string first_existing(const fs::path& base, const std::vector<std::string>& names) {
  for (const auto& n : names)
    if (is_file(base / n)) return (base / n).string();
  return "";
}

}  // namespace

// ------------------------------------------------------------------------------------------------

DatasetKind parse_dataset_kind(const std::string& name) {
  const std::string n = lower(name);
  if (n == "kitti2015" || n == "kitti15") return DatasetKind::Kitti2015;
  if (n == "kitti2012" || n == "kitti12") return DatasetKind::Kitti2012;
  if (n == "middlebury" || n == "middlebury2014") return DatasetKind::Middlebury;
  if (n == "rsrd") return DatasetKind::Rsrd;
  if (n == "sceneflow" || n == "scene_flow") return DatasetKind::SceneFlow;
  throw InputError("unknown dataset '" + name + "': expected kitti2015, kitti2012, middlebury, rsrd or sceneflow");
}

const char* dataset_name(DatasetKind k) {
  switch (k) {
    case DatasetKind::Kitti2015: return "kitti2015";
    case DatasetKind::Kitti2012: return "kitti2012";
    case DatasetKind::Middlebury: return "middlebury";
    case DatasetKind::Rsrd: return "rsrd";
    case DatasetKind::SceneFlow: return "sceneflow";
  }
  return "?";
}

Disparity read_disparity(const std::string& path, bool ground_truth) {
  const std::string ext = lower(fs::path(path).extension().string());
  Disparity d;
  if (ext == ".pfm") {
    io::PfmImage p = io::read_pfm(path);
    d.width = p.width;
    d.height = p.height;
    if (p.channels == 1) {
      d.data = std::move(p.data);
    } else {
      d.data.resize(size_t(p.width) * p.height);
      for (size_t i = 0; i < d.data.size(); ++i) d.data[i] = p.data[i * size_t(p.channels)];
    }
  } else if (ext == ".png") {
    d = read_png16(path);
  } else if (ext == ".npy") {
    const io::NpyArray a = io::read_npy(path);
    std::vector<int64_t> s = a.shape;
    if (s.size() == 3 && s[0] == 1) s.erase(s.begin());
    if (s.size() != 2 || s[0] <= 0 || s[1] <= 0 || s[0] > 65536 || s[1] > 65536) {
      std::string sh;
      for (auto v : a.shape) sh += (sh.empty() ? "" : ", ") + std::to_string(v);
      throw InputError(path + ": a disparity .npy must have shape (H, W) or (1, H, W), not (" + sh + ")");
    }
    d.height = int(s[0]);
    d.width = int(s[1]);
    d.data.resize(a.data.size());
    for (size_t i = 0; i < a.data.size(); ++i) d.data[i] = float(a.data[i]);
  } else {
    throw InputError(path + ": unknown disparity format '" + ext + "' (expected .pfm, 16-bit .png or .npy)");
  }
  if (ground_truth)
    for (float& v : d.data)
      if (!std::isfinite(v)) v = 0.0f;
  return d;
}

std::vector<uint8_t> read_mask(const std::string& path, int width, int height) {
  std::vector<double> v;
  int w = 0, h = 0;
  if (lower(fs::path(path).extension().string()) == ".npy") {
    const io::NpyArray a = io::read_npy(path);
    if (a.shape.size() != 2) throw InputError(path + ": a mask .npy must be 2-D");
    h = int(a.shape[0]);
    w = int(a.shape[1]);
    v = a.data;
  } else {
    cv::Mat m = imread_file(path, cv::IMREAD_UNCHANGED);
    if (m.channels() > 1) cv::extractChannel(m, m, 0);
    m.convertTo(m, CV_64F);
    w = m.cols;
    h = m.rows;
    v.assign(m.begin<double>(), m.end<double>());
  }
  if (w != width || h != height)
    throw InputError(path + ": the mask is " + std::to_string(w) + "x" + std::to_string(h) + ", the ground truth " +
                     std::to_string(width) + "x" + std::to_string(height));
  const double mx = v.empty() ? 0 : *std::max_element(v.begin(), v.end());
  const double on = mx == 1.0 ? 1.0 : 255.0;
  std::vector<uint8_t> out(v.size());
  for (size_t i = 0; i < v.size(); ++i) out[i] = v[i] == on ? 1 : 0;
  return out;
}

Camera read_kitti_calib(const std::string& path, const std::string& left_key, const std::string& right_key) {
  std::ifstream f(path);
  if (!f) throw InputError(path + ": cannot open the KITTI calibration file");
  std::map<std::string, std::vector<double>> rows;
  std::string line;
  while (std::getline(f, line)) {
    const size_t c = line.find(':');
    if (c == std::string::npos) continue;
    std::istringstream ss(line.substr(c + 1));
    std::vector<double> v;
    double x;
    while (ss >> x) v.push_back(x);
    rows[line.substr(0, c)] = v;
  }
  auto get = [&](const std::string& k) -> const std::vector<double>& {
    auto it = rows.find(k);
    if (it == rows.end()) throw InputError(path + ": no '" + k + ":' line");
    if (it->second.size() != 12)
      throw InputError(path + ": '" + k + ":' has " + std::to_string(it->second.size()) + " numbers, expected 12");
    return it->second;
  };
  const auto& pl = get(left_key);
  const auto& pr = get(right_key);
  Camera cam;
  cam.focal = pl[0];
  if (!(cam.focal > 0)) throw InputError(path + ": '" + left_key + "' has a non-positive focal length");
  cam.baseline = (pl[3] - pr[3]) / cam.focal;
  if (!(cam.baseline > 0))
    throw InputError(path + ": '" + left_key + "' and '" + right_key + "' give a non-positive baseline");
  return cam;
}

MiddleburyCalib read_middlebury_calib(const std::string& path) {
  const io::Calib c = io::read_calib(path);
  MiddleburyCalib m;
  m.camera.focal = c.focal;
  m.camera.baseline = c.baseline;
  m.camera.doffs = c.doffs;
  m.ndisp = c.ndisp;
  std::ifstream f(path);
  std::string line;
  while (std::getline(f, line)) {
    const size_t e = line.find('=');
    if (e == std::string::npos) continue;
    std::string k = line.substr(0, e);
    k.erase(std::remove_if(k.begin(), k.end(), [](char ch) { return std::isspace(static_cast<unsigned char>(ch)); }),
            k.end());
    if (k != "vmin" && k != "vmax") continue;
    char* end = nullptr;
    const std::string val = line.substr(e + 1);
    const double v = std::strtod(val.c_str(), &end);
    if (end == val.c_str() || !std::isfinite(v)) throw InputError(path + ": " + k + ": '" + val + "' is not a number");
    (k == "vmin" ? m.vmin : m.vmax) = v;
  }
  return m;
}

// ------------------------------------------------------------------------------------------------
// Pair lists
// ------------------------------------------------------------------------------------------------

namespace {

std::vector<PairSpec> list_kitti(DatasetKind kind, const fs::path& root0, const DatasetOptions& o) {
  fs::path root = root0;
  if (is_dir(root / "training") && !is_dir(root / "image_2") && !is_dir(root / "colored_0")) root = root / "training";
  struct Views {
    const char *left, *right, *kl, *kr;
  };
  const Views views[] = {{"image_2", "image_3", "2", "3"}, {"colored_0", "colored_1", "2", "3"},
                         {"image_0", "image_1", "0", "1"}};
  const Views* v = nullptr;
  for (const auto& c : views)
    if (is_dir(root / c.left) && is_dir(root / c.right)) {
      v = &c;
      break;
    }
  if (!v)
    throw InputError(root.string() + ": no KITTI views (image_2 + image_3, colored_0 + colored_1 or image_0 + image_1)");
  std::vector<std::string> gt_dirs = o.noc ? std::vector<std::string>{"disp_noc_0", "disp_noc"}
                                           : std::vector<std::string>{"disp_occ_0", "disp_occ"};
  if (kind == DatasetKind::Kitti2012) std::reverse(gt_dirs.begin(), gt_dirs.end());
  fs::path gt_dir;
  for (const auto& g : gt_dirs)
    if (is_dir(root / g)) {
      gt_dir = root / g;
      break;
    }
  if (gt_dir.empty())
    throw InputError(root.string() + ": no ground-truth folder (" + gt_dirs[0] + " or " + gt_dirs[1] + ")");
  std::vector<PairSpec> out;
  for (const auto& l : files_in(root / v->left, {".png"})) {
    const std::string file = l.filename().string();
    const fs::path gt = gt_dir / file;
    if (!is_file(gt)) continue;
    PairSpec p;
    p.name = p.key = l.stem().string();
    p.left = l.string();
    p.right = (root / v->right / file).string();
    p.gt = gt.string();
    // calibration: per frame "000000" (the stem before "_10")
    std::string id = p.name;
    const size_t us = id.rfind('_');
    if (us != std::string::npos) id = id.substr(0, us);
    const fs::path c15 = root / "calib_cam_to_cam" / (id + ".txt");
    const fs::path c12 = root / "calib" / (id + ".txt");
    if (is_file(c15)) {
      p.calib = c15.string();
      p.camera = read_kitti_calib(p.calib, std::string("P_rect_0") + v->kl, std::string("P_rect_0") + v->kr);
    } else if (is_file(c12)) {
      p.calib = c12.string();
      p.camera = read_kitti_calib(p.calib, std::string("P") + v->kl, std::string("P") + v->kr);
    }
    out.push_back(std::move(p));
  }
  if (out.empty())
    throw InputError(root.string() + ": no pair: no PNG of " + v->left + " has a ground truth in " +
                     gt_dir.filename().string());
  return out;
}

PairSpec middlebury_scene(const fs::path& dir, const DatasetOptions& o) {
  PairSpec p;
  p.name = p.key = dir.filename().string();
  p.left = (dir / "im0.png").string();
  p.right = (dir / "im1.png").string();
  p.gt = first_existing(dir, {"disp0.pfm", "disp0GT.pfm"});
  if (p.gt.empty()) throw InputError(dir.string() + ": no disp0.pfm (or disp0GT.pfm)");
  if (!is_file(p.right)) throw InputError(dir.string() + ": no im1.png");
  p.noc_mask = first_existing(dir, {"mask0nocc.png"});
  if (o.noc && p.noc_mask.empty())
    throw InputError(dir.string() + ": the non-occluded subset needs mask0nocc.png, which this scene lacks");
  p.calib = (dir / "calib.txt").string();
  if (!is_file(p.calib)) throw InputError(dir.string() + ": no calib.txt");
  const MiddleburyCalib c = read_middlebury_calib(p.calib);
  p.camera = c.camera;
  p.ndisp = c.ndisp;
  p.vmin = c.vmin;
  p.vmax = c.vmax;
  return p;
}

std::vector<PairSpec> list_middlebury(const fs::path& root, const DatasetOptions& o) {
  std::vector<PairSpec> out;
  if (is_file(root / "im0.png")) {
    out.push_back(middlebury_scene(root, o));
    return out;
  }
  for (const auto& d : subdirs(root))
    if (is_file(d / "im0.png")) out.push_back(middlebury_scene(d, o));
  if (out.empty())
    throw InputError(root.string() + ": no Middlebury scene (a folder with im0.png, im1.png, disp0.pfm, calib.txt)");
  return out;
}

void find_rsrd(const fs::path& dir, int depth, std::vector<fs::path>* seqs) {
  if (is_dir(dir / "left_half") || is_dir(dir / "left")) {
    seqs->push_back(dir);
    return;
  }
  if (depth <= 0) return;
  for (const auto& d : subdirs(dir)) find_rsrd(d, depth - 1, seqs);
}

std::vector<PairSpec> list_rsrd(const fs::path& root) {
  std::vector<fs::path> seqs;
  find_rsrd(root, 4, &seqs);
  std::vector<PairSpec> out;
  for (const auto& s : seqs) {
    const bool half = is_dir(s / "left_half");
    const std::string sfx = half ? "_half" : "";
    for (const auto& l : files_in(s / ("left" + sfx), {".jpg", ".jpeg", ".png"})) {
      const std::string stem = l.stem().string();
      PairSpec p;
      p.left = l.string();
      p.right = (s / ("right" + sfx) / l.filename()).string();
      p.gt = (s / ("disparity" + sfx) / (stem + ".png")).string();
      if (!is_file(p.gt)) continue;
      const fs::path dp = s / ("depth" + sfx) / (stem + ".png");
      if (is_file(dp)) p.depth = dp.string();
      p.name = stem;
      std::error_code ec;
      const fs::path rel = fs::relative(s, root, ec);
      p.key = (rel.empty() || rel == ".") ? stem : (rel / stem).generic_string();
      p.halve = !half;
      out.push_back(std::move(p));
    }
  }
  if (out.empty())
    throw InputError(root.string() + ": no RSRD pair (folders left_half, right_half, disparity_half[, depth_half] "
                     "or left, right, disparity[, depth], up to 4 levels below)");
  return out;
}

std::vector<PairSpec> list_sceneflow(const fs::path& root, const DatasetOptions& o) {
  const fs::path disp = root / "disparity";
  const std::string pass = o.final_pass ? "frames_finalpass" : "frames_cleanpass";
  const fs::path frames = root / pass;
  if (!is_dir(disp) || !is_dir(frames))
    throw InputError(root.string() + ": a Scene Flow root holds disparity/ and " + pass + "/");
  std::vector<PairSpec> out;
  std::error_code ec;
  for (fs::recursive_directory_iterator it(disp, ec), end; !ec && it != end; it.increment(ec)) {
    if (!it->is_regular_file(ec) || lower(it->path().extension().string()) != ".pfm") continue;
    if (it->path().parent_path().filename() != "left") continue;
    const fs::path rel = fs::relative(it->path(), disp, ec);
    fs::path img = frames / rel;
    img.replace_extension(".png");
    if (!is_file(img)) continue;
    PairSpec p;
    p.left = img.string();
    p.right = (img.parent_path().parent_path() / "right" / img.filename()).string();
    p.gt = it->path().string();
    p.name = it->path().stem().string();
    p.key = key_of(rel);
    out.push_back(std::move(p));
  }
  if (out.empty())
    throw InputError(root.string() + ": no Scene Flow pair (disparity/.../left/NAME.pfm with " + pass +
                     "/.../left/NAME.png)");
  return out;
}

}  // namespace

std::vector<PairSpec> list_pairs(DatasetKind kind, const std::string& root, const DatasetOptions& o) {
  if (!is_dir(root)) throw InputError(root + ": no such directory");
  std::vector<PairSpec> out;
  switch (kind) {
    case DatasetKind::Kitti2015:
    case DatasetKind::Kitti2012: out = list_kitti(kind, root, o); break;
    case DatasetKind::Middlebury: out = list_middlebury(root, o); break;
    case DatasetKind::Rsrd: out = list_rsrd(root); break;
    case DatasetKind::SceneFlow: out = list_sceneflow(root, o); break;
  }
  std::sort(out.begin(), out.end(), [](const PairSpec& a, const PairSpec& b) { return a.key < b.key; });
  std::map<std::string, int> names;
  for (const auto& p : out) ++names[p.name];
  for (auto& p : out) p.name_unique = names[p.name] == 1;
  return out;
}

Sample load_sample(DatasetKind kind, const PairSpec& p, const DatasetOptions& o) {
  Sample s;
  s.left = io::load_image_rgb8(p.left);
  s.right = io::load_image_rgb8(p.right);
  if (s.left.width != s.right.width || s.left.height != s.right.height)
    throw InputError(p.right + ": the right view is " + std::to_string(s.right.width) + "x" +
                     std::to_string(s.right.height) + ", the left " + std::to_string(s.left.width) + "x" +
                     std::to_string(s.left.height));
  s.gt = kind == DatasetKind::Rsrd ? read_png16(p.gt) : read_disparity(p.gt, true);
  for (float& v : s.gt.data)
    if (!std::isfinite(v)) v = 0.0f;
  if (kind == DatasetKind::Rsrd && !p.depth.empty()) {
    Disparity d = read_png16(p.depth);
    if (d.width != s.gt.width || d.height != s.gt.height)
      throw InputError(p.depth + ": the depth map is " + std::to_string(d.width) + "x" + std::to_string(d.height) +
                       ", the disparity " + std::to_string(s.gt.width) + "x" + std::to_string(s.gt.height));
    s.depth = std::move(d.data);
  }
  if (s.gt.width != s.left.width || s.gt.height != s.left.height)
    throw InputError(p.gt + ": the ground truth is " + std::to_string(s.gt.width) + "x" + std::to_string(s.gt.height) +
                     ", the views " + std::to_string(s.left.width) + "x" + std::to_string(s.left.height));
  if (kind == DatasetKind::Middlebury && o.noc) s.mask = read_mask(p.noc_mask, s.gt.width, s.gt.height);
  if (p.halve) {
    halve_rgb(&s.left);
    halve_rgb(&s.right);
    const int w = s.gt.width, h = s.gt.height;
    s.gt.data = subsample2(s.gt.data, w, h, 0.5f);
    if (!s.depth.empty()) s.depth = subsample2(s.depth, w, h, 1.0f);
    s.gt.width = w / 2;
    s.gt.height = h / 2;
  }
  s.src_width = s.gt.width;
  s.src_height = s.gt.height;
  if (kind == DatasetKind::Rsrd && s.gt.height > kRsrdCropTop)
    crop_sample(&s, 0, kRsrdCropTop, s.gt.width, s.gt.height - kRsrdCropTop);
  return s;
}

void crop_sample(Sample* s, int x, int y, int w, int h) {
  const int W = s->gt.width, H = s->gt.height;
  if (x < 0 || y < 0 || w <= 0 || h <= 0 || x + w > W || y + h > H)
    throw InputError("crop " + std::to_string(w) + "x" + std::to_string(h) + "+" + std::to_string(x) + "+" +
                     std::to_string(y) + " does not fit the " + std::to_string(W) + "x" + std::to_string(H) + " pair");
  s->left = io::crop_rgb8(s->left, x, y, w, h);
  s->right = io::crop_rgb8(s->right, x, y, w, h);
  s->gt.data = crop_plane(s->gt.data, W, x, y, w, h);
  s->gt.width = w;
  s->gt.height = h;
  if (!s->mask.empty()) s->mask = crop_plane(s->mask, W, x, y, w, h);
  if (!s->depth.empty()) s->depth = crop_plane(s->depth, W, x, y, w, h);
  s->off_x += x;
  s->off_y += y;
}

std::string find_estimate(const std::string& dir, const PairSpec& p) {
  static const char* exts[] = {".pfm", ".png", ".npy"};
  for (const char* e : exts) {
    const fs::path f = fs::path(dir) / (p.key + e);
    if (is_file(f)) return f.string();
  }
  if (p.name_unique)
    for (const char* e : exts) {
      const fs::path f = fs::path(dir) / (p.name + e);
      if (is_file(f)) return f.string();
    }
  return "";
}

Disparity load_estimate(const std::string& path, const Sample& s) {
  Disparity d = read_disparity(path, false);
  if (d.width == s.gt.width && d.height == s.gt.height) return d;
  if (d.width == s.src_width && d.height == s.src_height) {
    d.data = crop_plane(d.data, d.width, s.off_x, s.off_y, s.gt.width, s.gt.height);
    d.width = s.gt.width;
    d.height = s.gt.height;
    return d;
  }
  std::string msg = path + ": the estimate is " + std::to_string(d.width) + "x" + std::to_string(d.height) +
                    ", the ground truth " + std::to_string(s.gt.width) + "x" + std::to_string(s.gt.height);
  if (s.src_width != s.gt.width || s.src_height != s.gt.height)
    msg += " (or " + std::to_string(s.src_width) + "x" + std::to_string(s.src_height) + " before the crop)";
  throw InputError(msg);
}

}  // namespace dvanet::eval
