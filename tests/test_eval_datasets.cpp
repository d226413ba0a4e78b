// dvanet_eval's readers (src/eval/datasets.hpp), its plot (src/eval/plot.hpp) and the tool itself:
// the Middlebury 2014 Motorcycle pair under tests/data/middlebury/, tiny KITTI 2012/2015, RSRD and
// Scene Flow datasets written to a temporary folder, precomputed estimates, StereoSGBM and the model
// on a small crop.
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "dvanet/metrics.hpp"
#include "eval/datasets.hpp"
#include "eval/plot.hpp"
#include "io/npy.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
namespace ev = dvanet::eval;
namespace dm = dvanet::metrics;

namespace {

using dvt::slurp;
using dvt::TempDir;

std::string mk(const std::string& file) {
  fs::create_directories(fs::path(file).parent_path());
  return file;
}

void write_rgb(const std::string& path, int w, int h, unsigned seed) {
  std::mt19937 g(seed);
  cv::Mat m(h, w, CV_8UC3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) m.at<cv::Vec3b>(y, x)[c] = uint8_t(g() & 255);
  REQUIRE(cv::imwrite(mk(path), m));
}

// 16-bit PNG of raw values
void write_u16(const std::string& path, const std::vector<uint16_t>& v, int w, int h) {
  cv::Mat m(h, w, CV_16U);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) m.at<uint16_t>(y, x) = v[size_t(y) * w + x];
  REQUIRE(cv::imwrite(mk(path), m));
}

void write_text(const std::string& path, const std::string& s) { dvt::write_file(mk(path), s); }

// A disparity pattern in raw KITTI units (d * 256), with some invalid (0) pixels.
std::vector<uint16_t> kitti_disp(int w, int h, unsigned seed) {
  std::vector<uint16_t> v(size_t(w) * h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) v[size_t(y) * w + x] = uint16_t(((x + y) % 7 == 0) ? 0 : 256 * (5 + (x + seed) % 20) + 64);
  return v;
}

struct Cmd {
  int rc = -1;
  std::string out, err;
};

// dvanet_eval ARGS (one shell word list), with an optional environment prefix ("NAME=VALUE ...").
Cmd run_eval(const std::string& args, const std::string& env = "") {
  const std::string exe = std::string(DVANET_BINARY_DIR) + "/dvanet_eval";
  if (!fs::exists(exe)) FAIL("build the dvanet_eval target first: " << exe << " is missing");
  static int n = 0;
  const fs::path base = fs::temp_directory_path() / ("dvanet_eval_cmd_" + std::to_string(::getpid()) + "_" + std::to_string(n++));
  const std::string cmd = (env.empty() ? "" : env + " ") + exe + " " + args + " >" + base.string() + ".out 2>" + base.string() + ".err";
  Cmd c;
  const int st = std::system(cmd.c_str());
  c.rc = WIFEXITED(st) ? WEXITSTATUS(st) : -1;
  c.out = slurp(base.string() + ".out");
  c.err = slurp(base.string() + ".err");
  fs::remove(base.string() + ".out");
  fs::remove(base.string() + ".err");
  return c;
}

// dvanet_eval ARGS is refused: exit 2, `needle` in its message.
void check_exit2(const std::string& args, const std::string& needle) {
  const Cmd c = run_eval(args);
  INFO("dvanet_eval " << args << "\nstderr: " << c.err);
  CHECK(c.rc == 2);
  CHECK(c.err.find(needle) != std::string::npos);
}

// The first `"key": value` of a JSON text (the top-level figures come first); NaN for null.
double json_number(const std::string& js, const std::string& key) {
  const std::string k = "\"" + key + "\": ";
  const size_t p = js.find(k);
  if (p == std::string::npos) {
    FAIL("key " << key << " missing in the JSON");
    return NAN;
  }
  const std::string v = js.substr(p + k.size(), 32);
  if (v.rfind("null", 0) == 0) return NAN;
  return std::strtod(v.c_str(), nullptr);
}

// The first "curve" of a JSON text (the top-level method's): (z, rel_err) of each kept bin.
std::vector<std::pair<double, double>> json_curve(const std::string& js) {
  std::vector<std::pair<double, double>> c;
  const size_t a = js.find("\"curve\": ["), b = js.find(']', a);
  if (a == std::string::npos || b == std::string::npos) {
    FAIL("no curve in the JSON");
    return c;
  }
  const std::string s = js.substr(a, b - a);
  for (size_t p = s.find("{\"z\": "); p != std::string::npos; p = s.find("{\"z\": ", p + 1)) {
    const std::string e = s.substr(p);
    c.push_back({json_number(e, "z"), json_number(e, "rel_err")});
  }
  return c;
}

size_t count(const std::string& s, const std::string& sub) {
  size_t n = 0;
  for (size_t p = s.find(sub); p != std::string::npos; p = s.find(sub, p + 1)) ++n;
  return n;
}

const std::string kMoto = std::string(DVANET_TEST_DATA_DIR) + "/middlebury";

}  // namespace

// ------------------------------------------------------------------------------------------------
// Files
// ------------------------------------------------------------------------------------------------

TEST_CASE("read_disparity: PFM, 16-bit PNG and .npy; invalid values for ground truth and estimates") {
  TempDir t;
  const std::vector<float> v = {1.5f, INFINITY, 0.0f, NAN, 3.25f, 100.0f};
  dvanet::io::write_pfm(t / "d.pfm", v, 3, 2);
  auto gt = ev::read_disparity(t / "d.pfm", true);
  CHECK(gt.width == 3);
  CHECK(gt.height == 2);
  CHECK(gt.data == std::vector<float>{1.5f, 0.0f, 0.0f, 0.0f, 3.25f, 100.0f});  // non-finite -> 0
  auto est = ev::read_disparity(t / "d.pfm", false);
  CHECK(std::isinf(est.data[1]));  // estimates as stored
  CHECK(std::isnan(est.data[3]));

  write_u16(t / "d.png", {384, 0, 65535, 256, 1, 2560}, 3, 2);
  gt = ev::read_disparity(t / "d.png", true);
  CHECK(gt.data == std::vector<float>{1.5f, 0.0f, 65535.0f / 256, 1.0f, 1.0f / 256, 10.0f});

  dvanet::io::write_npy_f32(t / "d.npy", {1, 2, 3, 4, 5, 6}, {2, 3});
  CHECK(ev::read_disparity(t / "d.npy", true).data == std::vector<float>{1, 2, 3, 4, 5, 6});
  dvanet::io::write_npy_f32(t / "d1.npy", {1, 2, 3, 4, 5, 6}, {1, 2, 3});
  CHECK(ev::read_disparity(t / "d1.npy", true).width == 3);
  dvanet::io::write_npy_f32(t / "d3.npy", {1, 2, 3, 4, 5, 6}, {2, 1, 3});
  CHECK_THROWS_WITH_AS(ev::read_disparity(t / "d3.npy", true), doctest::Contains("shape (H, W)"), dvanet::InputError);

  cv::Mat m8(2, 3, CV_8U, cv::Scalar(7));
  cv::imwrite(t / "d8.png", m8);
  CHECK_THROWS_WITH_AS(ev::read_disparity(t / "d8.png", true), doctest::Contains("16-bit"), dvanet::InputError);
  CHECK_THROWS_WITH_AS(ev::read_disparity(t / "d.tiff", true), doctest::Contains("unknown disparity format"),
                       dvanet::InputError);
  CHECK_THROWS_WITH_AS(ev::read_disparity(t / "missing.png", true), doctest::Contains("missing.png"),
                       dvanet::InputError);
}

TEST_CASE("read_mask: 255 = valid (Middlebury), 0/1 masks, size check") {
  TempDir t;
  cv::Mat m(1, 4, CV_8U);
  m.at<uint8_t>(0, 0) = 255;
  m.at<uint8_t>(0, 1) = 128;  // occluded
  m.at<uint8_t>(0, 2) = 0;
  m.at<uint8_t>(0, 3) = 255;
  cv::imwrite(t / "m.png", m);
  CHECK(ev::read_mask(t / "m.png", 4, 1) == std::vector<uint8_t>{1, 0, 0, 1});
  cv::Mat b(1, 3, CV_8U);
  b.at<uint8_t>(0, 0) = 1;
  b.at<uint8_t>(0, 1) = 0;
  b.at<uint8_t>(0, 2) = 1;
  cv::imwrite(t / "b.png", b);
  CHECK(ev::read_mask(t / "b.png", 3, 1) == std::vector<uint8_t>{1, 0, 1});
  CHECK_THROWS_WITH_AS(ev::read_mask(t / "m.png", 5, 1), doctest::Contains("the mask is 4x1"), dvanet::InputError);
}

TEST_CASE("KITTI calibration: focal and baseline from the projection matrices") {
  TempDir t;
  // KITTI 2015 000000: P_rect_02 tx = 44.85728, P_rect_03 tx = -339.5242, f = 721.5377
  // baseline = (44.85728 + 339.5242) / 721.5377 = 0.532725 m
  write_text(t / "c.txt",
             "calib_time: 09-Jan-2012 13:57:47\n"
             "P_rect_02: 7.215377e+02 0.000000e+00 6.095593e+02 4.485728e+01 0.000000e+00 7.215377e+02 "
             "1.728540e+02 2.163791e-01 0.000000e+00 0.000000e+00 1.000000e+00 2.745884e-03\n"
             "P_rect_03: 7.215377e+02 0.000000e+00 6.095593e+02 -3.395242e+02 0.000000e+00 7.215377e+02 "
             "1.728540e+02 2.199936e+00 0.000000e+00 0.000000e+00 1.000000e+00 2.729905e-03\n");
  const ev::Camera c = ev::read_kitti_calib(t / "c.txt", "P_rect_02", "P_rect_03");
  CHECK(c.focal == doctest::Approx(721.5377));
  CHECK(c.baseline == doctest::Approx((44.85728 + 339.5242) / 721.5377));
  CHECK(c.baseline == doctest::Approx(0.532725).epsilon(1e-5));
  CHECK_THROWS_WITH_AS(ev::read_kitti_calib(t / "c.txt", "P2", "P3"), doctest::Contains("no 'P2:' line"),
                       dvanet::InputError);
}

// ------------------------------------------------------------------------------------------------
// Middlebury: the committed Motorcycle pair
// ------------------------------------------------------------------------------------------------

TEST_CASE("Middlebury 2014: Motorcycle (tests/data/middlebury)") {
  const auto pairs = ev::list_pairs(ev::DatasetKind::Middlebury, kMoto, {});
  REQUIRE(pairs.size() == 1);
  const auto& p = pairs[0];
  CHECK(p.name == "Motorcycle");
  CHECK(p.camera.focal == doctest::Approx(994.978));
  CHECK(p.camera.baseline == doctest::Approx(193.001));
  CHECK(p.camera.doffs == doctest::Approx(31.086));
  CHECK(p.ndisp == 80);
  CHECK(p.vmin == 7.0);
  CHECK(p.vmax == 60.0);
  CHECK(!p.noc_mask.empty());
  // a scene folder itself works as the root too
  CHECK(ev::list_pairs(ev::DatasetKind::Middlebury, kMoto + "/Motorcycle", {}).size() == 1);

  ev::Sample s = ev::load_sample(ev::DatasetKind::Middlebury, p, {});
  CHECK(s.left.width == 741);
  CHECK(s.left.height == 500);
  CHECK(s.gt.width == 741);
  CHECK(s.mask.empty());
  size_t invalid = 0;
  float mx = 0;
  for (float v : s.gt.data) {
    invalid += v == 0.0f;
    mx = std::max(mx, v);
  }
  CHECK(invalid == 27226);  // the inf (unknown) pixels of disp0.pfm
  CHECK(mx == doctest::Approx(59.909).epsilon(1e-4));

  ev::DatasetOptions noc;
  noc.noc = true;
  s = ev::load_sample(ev::DatasetKind::Middlebury, p, noc);
  REQUIRE(s.mask.size() == s.gt.data.size());
  size_t on = 0, on_invalid = 0;
  for (size_t i = 0; i < s.mask.size(); ++i) {
    on += s.mask[i];
    on_invalid += s.mask[i] && s.gt.data[i] == 0.0f;
  }
  CHECK(on == 312643);  // mask0nocc.png == 255
  CHECK(on_invalid == 0);

  // default depth range: f*b = 994.978 * 193.001 = 192032 mm px;
  // zmin = 192032 / (60 + 31.086) = 2108 -> 2100, zmax = 192032 / (7 + 31.086) = 5042 -> 5100 mm;
  // 3000 mm: 50 mm bins give 60 bins (<= 60; 25 mm would give 120)
  const ev::DepthRange r = ev::default_depth_range(ev::DatasetKind::Middlebury, pairs);
  CHECK(r.zmin == 2100.0);
  CHECK(r.zmax == 5100.0);
  CHECK(r.res == 50.0);
  // without vmin/vmax: ndisp/10 .. ndisp: 192032/(80+31.086) = 1728.7 -> 1700; 192032/(8+31.086) = 4913 -> 5000
  ev::MiddleburyCalib c;
  c.camera = p.camera;
  c.ndisp = 80;
  const ev::DepthRange r2 = ev::middlebury_depth_range({c});
  CHECK(r2.zmin == 1700.0);
  CHECK(r2.zmax == 5000.0);
  CHECK(r2.res == 100.0);  // 3300 / 50 = 66 bins > 60

  // estimates named after the scene
  TempDir t;
  CHECK(ev::find_estimate(t.path.string(), p).empty());
  dvanet::io::write_pfm(t / "Motorcycle.pfm", s.gt.data, 741, 500);
  CHECK(ev::find_estimate(t.path.string(), p) == t / "Motorcycle.pfm");
  ev::Sample cs = s;
  ev::crop_sample(&cs, 100, 50, 64, 32);
  CHECK(cs.off_x == 100);
  CHECK(cs.off_y == 50);
  const auto e = ev::load_estimate(t / "Motorcycle.pfm", cs);  // full size estimate, cropped
  CHECK(e.width == 64);
  CHECK(e.data[0] == s.gt.data[50 * 741 + 100]);
  CHECK(cs.gt.data == e.data);
  CHECK_THROWS_AS(ev::crop_sample(&cs, 10, 10, 64, 32), dvanet::InputError);
}

// ------------------------------------------------------------------------------------------------
// KITTI 2015 / 2012 (tiny datasets written here)
// ------------------------------------------------------------------------------------------------

TEST_CASE("KITTI 2015 reader: image_2/3, disp_occ_0/disp_noc_0, calib_cam_to_cam") {
  TempDir t;
  const int W = 40, H = 24;
  const std::string r = t / "training";
  for (const char* id : {"000000_10", "000000_11", "000001_10"}) {
    write_rgb(r + "/image_2/" + id + ".png", W, H, 1);
    write_rgb(r + "/image_3/" + id + ".png", W, H, 2);
  }
  const auto occ0 = kitti_disp(W, H, 0), occ1 = kitti_disp(W, H, 3);
  write_u16(r + "/disp_occ_0/000000_10.png", occ0, W, H);
  write_u16(r + "/disp_occ_0/000001_10.png", occ1, W, H);
  auto noc0 = occ0;
  for (size_t i = 0; i < noc0.size(); i += 5) noc0[i] = 0;
  write_u16(r + "/disp_noc_0/000000_10.png", noc0, W, H);
  write_text(r + "/calib_cam_to_cam/000000.txt",
             "P_rect_02: 700 0 300 35 0 700 100 0 0 0 1 0\nP_rect_03: 700 0 300 -350 0 700 100 0 0 0 1 0\n");

  // the dataset root or its training folder
  const auto pairs = ev::list_pairs(ev::DatasetKind::Kitti2015, t.path.string(), {});
  REQUIRE(pairs.size() == 2);  // 000000_11 has no ground truth
  CHECK(pairs[0].name == "000000_10");
  CHECK(pairs[1].name == "000001_10");
  CHECK(pairs[0].camera.focal == 700.0);
  CHECK(pairs[0].camera.baseline == doctest::Approx(0.55));  // (35 + 350) / 700
  CHECK_FALSE(pairs[1].camera.known());                       // no calib file: the defaults apply
  const auto s = ev::load_sample(ev::DatasetKind::Kitti2015, pairs[0], {});
  CHECK(s.gt.width == W);
  for (size_t i = 0; i < occ0.size(); ++i) REQUIRE(s.gt.data[i] == float(occ0[i]) / 256.0f);
  CHECK(s.left.data.size() == size_t(W) * H * 3);

  ev::DatasetOptions noc;
  noc.noc = true;
  const auto np = ev::list_pairs(ev::DatasetKind::Kitti2015, r, noc);
  REQUIRE(np.size() == 1);
  CHECK(np[0].gt.find("disp_noc_0") != std::string::npos);
  CHECK(ev::load_sample(ev::DatasetKind::Kitti2015, np[0], noc).gt.data[0] == 0.0f);

  const ev::DepthRange dr = ev::default_depth_range(ev::DatasetKind::Kitti2015, pairs);
  CHECK(dr.zmin == 7.0);
  CHECK(dr.zmax == 50.0);
  CHECK(dr.res == 0.15);
  CHECK(ev::default_camera(ev::DatasetKind::Kitti2015).focal == 719.0);
  CHECK(ev::default_camera(ev::DatasetKind::Kitti2015).baseline == 0.537);

  // estimates: <image stem>.png
  TempDir e;
  write_u16(e / "000000_10.png", occ0, W, H);
  CHECK(ev::find_estimate(e.path.string(), pairs[0]) == e / "000000_10.png");
  CHECK(ev::find_estimate(e.path.string(), pairs[1]).empty());

  CHECK_THROWS_WITH_AS(ev::list_pairs(ev::DatasetKind::Kitti2015, e.path.string(), {}),
                       doctest::Contains("no KITTI views"), dvanet::InputError);
}

TEST_CASE("KITTI 2012 reader: colored_0/1, disp_occ/disp_noc, calib P2/P3") {
  TempDir t;
  const int W = 36, H = 20;
  write_rgb(t / "colored_0/000003_10.png", W, H, 1);
  write_rgb(t / "colored_1/000003_10.png", W, H, 2);
  const auto d = kitti_disp(W, H, 1);
  write_u16(t / "disp_occ/000003_10.png", d, W, H);
  write_u16(t / "disp_noc/000003_10.png", d, W, H);
  write_text(t / "calib/000003.txt",
             "P0: 707 0 600 0 0 707 180 0 0 0 1 0\nP1: 707 0 600 -380 0 707 180 0 0 0 1 0\n"
             "P2: 707 0 600 46 0 707 180 0 0 0 1 0\nP3: 707 0 600 -336 0 707 180 0 0 0 1 0\n");
  const auto pairs = ev::list_pairs(ev::DatasetKind::Kitti2012, t.path.string(), {});
  REQUIRE(pairs.size() == 1);
  CHECK(pairs[0].camera.focal == 707.0);
  CHECK(pairs[0].camera.baseline == doctest::Approx(382.0 / 707));  // (46 + 336) / 707, colour cameras
  CHECK(pairs[0].gt.find("disp_occ") != std::string::npos);
  const auto s = ev::load_sample(ev::DatasetKind::Kitti2012, pairs[0], {});
  CHECK(s.gt.data[1] == float(d[1]) / 256.0f);
}

// ------------------------------------------------------------------------------------------------
// RSRD (dense subset)
// ------------------------------------------------------------------------------------------------

TEST_CASE("RSRD reader: *_half folders, full-resolution folders halved, the paper's crop of 28 rows") {
  TempDir t;
  const int W = 40, H = 60;  // half resolution (the real one is 960 x 540)
  auto disp = kitti_disp(W, H, 2);
  std::vector<uint16_t> depth(disp.size());
  for (size_t i = 0; i < depth.size(); ++i) depth[i] = uint16_t(256 * 3 + i % 256);
  for (const std::string seq : {"train/2023-04-08-A", "test"}) {
    write_rgb(t / (seq + "/left_half/1680001.jpg"), W, H, 1);
    write_rgb(t / (seq + "/right_half/1680001.jpg"), W, H, 2);
    write_u16(t / (seq + "/disparity_half/1680001.png"), disp, W, H);
    write_u16(t / (seq + "/depth_half/1680001.png"), depth, W, H);
  }
  // full resolution: 80 x 120, halved on reading
  std::vector<uint16_t> full(size_t(2 * W) * 2 * H);
  for (int y = 0; y < 2 * H; ++y)
    for (int x = 0; x < 2 * W; ++x) full[size_t(y) * 2 * W + x] = uint16_t(256 * (10 + (x + y) % 30));
  write_rgb(t / "train/B/left/1680002.jpg", 2 * W, 2 * H, 3);
  write_rgb(t / "train/B/right/1680002.jpg", 2 * W, 2 * H, 4);
  write_u16(t / "train/B/disparity/1680002.png", full, 2 * W, 2 * H);

  const auto pairs = ev::list_pairs(ev::DatasetKind::Rsrd, t.path.string(), {});
  REQUIRE(pairs.size() == 3);
  CHECK(pairs[0].key == "test/1680001");
  CHECK(pairs[1].key == "train/2023-04-08-A/1680001");
  CHECK(pairs[2].key == "train/B/1680002");
  CHECK_FALSE(pairs[0].name_unique);  // the same stem in two folders
  CHECK(pairs[2].name_unique);
  CHECK(pairs[2].halve);

  const auto s = ev::load_sample(ev::DatasetKind::Rsrd, pairs[1], {});
  CHECK(s.gt.width == W);
  CHECK(s.gt.height == H - ev::kRsrdCropTop);  // 60 - 28 = 32
  CHECK(s.left.height == H - ev::kRsrdCropTop);
  CHECK(s.src_height == H);
  CHECK(s.off_y == 28);
  for (int y = 0; y < s.gt.height; ++y)
    for (int x = 0; x < W; ++x) {
      REQUIRE(s.gt.data[size_t(y) * W + x] == float(disp[size_t(y + 28) * W + x]) / 256.0f);
      REQUIRE(s.depth[size_t(y) * W + x] == float(depth[size_t(y + 28) * W + x]) / 256.0f);
    }

  const auto sf = ev::load_sample(ev::DatasetKind::Rsrd, pairs[2], {});
  CHECK(sf.gt.width == W);
  CHECK(sf.gt.height == H - 28);
  CHECK(sf.left.width == W);
  // half-resolution pixel (x, y + 28) = full (2x, 2(y + 28)), disparity halved
  CHECK(sf.gt.data[0] == float(full[size_t(2 * 28) * 2 * W]) / 256.0f / 2.0f);
  CHECK(sf.gt.data[size_t(3) * W + 5] == float(full[size_t(2 * 31) * 2 * W + 10]) / 256.0f / 2.0f);

  // estimates: before the crop (cropped here) or after it; anything else is refused
  TempDir e;
  std::vector<float> est(size_t(W) * H);
  for (size_t i = 0; i < est.size(); ++i) est[i] = float(i);
  dvanet::io::write_pfm(mk(e / "train/2023-04-08-A/1680001.pfm"), est, W, H);
  const std::string f = ev::find_estimate(e.path.string(), pairs[1]);
  CHECK(f == e / "train/2023-04-08-A/1680001.pfm");
  const auto le = ev::load_estimate(f, s);
  CHECK(le.height == 32);
  CHECK(le.data[0] == float(28 * W));
  dvanet::io::write_pfm(e / "small.pfm", std::vector<float>(size_t(W) * 32, 1.0f), W, 32);
  CHECK(ev::load_estimate(e / "small.pfm", s).height == 32);
  dvanet::io::write_pfm(e / "bad.pfm", std::vector<float>(100, 1.0f), 10, 10);
  CHECK_THROWS_WITH_AS(ev::load_estimate(e / "bad.pfm", s), doctest::Contains("40x60 before the crop"),
                       dvanet::InputError);

  const auto dr = ev::default_depth_range(ev::DatasetKind::Rsrd, pairs);
  CHECK(dr.zmin == 2.0);
  CHECK(dr.zmax == 8.0);
  CHECK(dr.res == 0.15);
  CHECK(ev::default_camera(ev::DatasetKind::Rsrd).focal == 1001.46);
  CHECK(ev::default_camera(ev::DatasetKind::Rsrd).baseline == 0.1188);
}

// ------------------------------------------------------------------------------------------------
// Scene Flow
// ------------------------------------------------------------------------------------------------

TEST_CASE("Scene Flow reader: disparity/.../left/*.pfm with frames_cleanpass images") {
  TempDir t;
  const int W = 32, H = 24;
  std::vector<float> d(size_t(W) * H);
  for (size_t i = 0; i < d.size(); ++i) d[i] = float(1 + i % 50) + 0.25f;
  for (const char* seq : {"TEST/A/0000", "TEST/A/0001"}) {
    const std::string s = seq;
    dvanet::io::write_pfm(mk(t / ("disparity/" + s + "/left/0006.pfm")), d, W, H);
    dvanet::io::write_pfm(mk(t / ("disparity/" + s + "/right/0006.pfm")), d, W, H);  // not a pair
    write_rgb(t / ("frames_cleanpass/" + s + "/left/0006.png"), W, H, 1);
    write_rgb(t / ("frames_cleanpass/" + s + "/right/0006.png"), W, H, 2);
  }
  const auto pairs = ev::list_pairs(ev::DatasetKind::SceneFlow, t.path.string(), {});
  REQUIRE(pairs.size() == 2);
  CHECK(pairs[0].key == "TEST/A/0000/left/0006");
  CHECK(pairs[0].name == "0006");
  CHECK_FALSE(pairs[0].name_unique);
  CHECK(pairs[0].right.find("right/0006.png") != std::string::npos);
  const auto s = ev::load_sample(ev::DatasetKind::SceneFlow, pairs[1], {});
  CHECK(s.gt.data == d);
  CHECK_FALSE(ev::default_depth_range(ev::DatasetKind::SceneFlow, pairs).known());  // no WRDE by default

  // estimates by relative path; a flat <stem>.pfm is ambiguous and not used
  TempDir e;
  dvanet::io::write_pfm(e / "0006.pfm", d, W, H);
  CHECK(ev::find_estimate(e.path.string(), pairs[0]).empty());
  dvanet::io::write_pfm(mk(e / "TEST/A/0001/left/0006.pfm"), d, W, H);
  CHECK(ev::find_estimate(e.path.string(), pairs[1]) == e / "TEST/A/0001/left/0006.pfm");

  ev::DatasetOptions fin;
  fin.final_pass = true;
  CHECK_THROWS_WITH_AS(ev::list_pairs(ev::DatasetKind::SceneFlow, t.path.string(), fin),
                       doctest::Contains("frames_finalpass"), dvanet::InputError);
  CHECK_THROWS_WITH_AS(ev::parse_dataset_kind("eth3d"), doctest::Contains("kitti2015, kitti2012"), dvanet::InputError);
  CHECK(ev::parse_dataset_kind("KITTI2012") == ev::DatasetKind::Kitti2012);
}

// ------------------------------------------------------------------------------------------------
// The plot
// ------------------------------------------------------------------------------------------------

TEST_CASE("plot: nice ticks") {
  CHECK(ev::nice_ticks(0, 1, 5) == std::vector<double>{0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0});
  // raw step (5000 - 2100) / 8 = 362.5 -> 500: 2000 .. 5000
  CHECK(ev::nice_ticks(2100, 5000, 8) == std::vector<double>{2000, 2500, 3000, 3500, 4000, 4500, 5000});
  // raw 43 / 8 = 5.4 -> 10: 0 .. 50
  CHECK(ev::nice_ticks(7, 50, 8) == std::vector<double>{0, 10, 20, 30, 40, 50});
  // 2..8 by 6 / 8 = 0.75 -> 1
  CHECK(ev::nice_ticks(2, 8, 8).size() == 7);
  const auto w = ev::nice_ticks(3, 3, 5);  // degenerate range widened
  CHECK(w.size() >= 2);
  CHECK(w.front() <= 3);
  CHECK(w.back() >= 3);
}

TEST_CASE("plot: segments shaded, one coloured curve per method, legend, PNG") {
  ev::PlotSeries a{"dvanet", {2.5, 3.5, 4.5, 5.5, 6.5, 7.5}, {0.4, 0.5, 0.7, 0.8, 1.0, 1.3}};
  ev::PlotSeries b{"sgbm", {2.5, 3.5, 4.5, 5.5, 6.5, 7.5}, {0.6, 0.8, NAN, 1.5, 1.9, 2.4}};
  ev::PlotOptions o;
  o.segments[0][0] = 2;
  o.segments[0][1] = 4;
  o.segments[1][0] = 4;
  o.segments[1][1] = 6;
  o.segments[2][0] = 6;
  o.segments[2][1] = 8;
  const ev::PlotFrame f = ev::plot_frame({a, b}, o);
  CHECK(f.x0 <= 2.0);
  CHECK(f.x1 >= 8.0);
  CHECK(f.y0 == 0.0);
  CHECK(f.y1 >= 2.4);
  const cv::Mat im = ev::render_plot({a, b}, o);
  CHECK(im.cols == 960);
  CHECK(im.rows == 600);
  CHECK(im.type() == CV_8UC3);
  auto px = [&](cv::Point p) {
    const cv::Vec3b v = im.at<cv::Vec3b>(p);
    return cv::Scalar(v[0], v[1], v[2]);
  };
  // each segment's shading fills most of a column through its middle (not a tick column)
  for (int s = 0; s < 3; ++s) {
    const int x = f.to_pixel(o.segments[s][0] + 0.37 * (o.segments[s][1] - o.segments[s][0]), 0).x;
    int n = 0;
    for (int y = f.area.y + 1; y < f.area.y + f.area.height - 1; ++y) n += px({x, y}) == ev::segment_color(s);
    INFO("segment " << s);
    CHECK(n > f.area.height / 2);
  }
  // the markers have the series' colours; the NaN of "sgbm" leaves a gap (no marker)
  for (size_t i = 0; i < a.z.size(); ++i) CHECK(px(f.to_pixel(a.z[i], a.value[i])) == ev::series_color(0));
  for (size_t i = 0; i < b.z.size(); ++i)
    if (std::isfinite(b.value[i])) CHECK(px(f.to_pixel(b.z[i], b.value[i])) == ev::series_color(1));
  CHECK(ev::series_color(0) != ev::series_color(1));
  // the legend: both colours inside a box at the top left of the plot area
  int c0 = 0, c1 = 0;
  for (int y = f.area.y; y < f.area.y + 70; ++y)
    for (int x = f.area.x; x < f.area.x + 60; ++x) {
      c0 += px({x, y}) == ev::series_color(0);
      c1 += px({x, y}) == ev::series_color(1);
    }
  CHECK(c0 > 10);
  CHECK(c1 > 10);

  const auto png = ev::encode_plot_png({a, b}, o);
  const cv::Mat back = cv::imdecode(png, cv::IMREAD_COLOR);
  CHECK(back.cols == 960);
  CHECK(cv::norm(back, im, cv::NORM_INF) == 0);

  // nothing to draw: a message, no crash
  ev::PlotOptions e;
  e.message = "no depth bin with >= 10 images";
  const cv::Mat em = ev::render_plot({}, e);
  int red = 0;
  for (int y = 0; y < em.rows; ++y)
    for (int x = 0; x < em.cols; ++x) {
      const cv::Vec3b v = em.at<cv::Vec3b>(y, x);
      red += v[2] > v[0] + 40 && v[2] > v[1] + 40;  // the message's dark red, antialiased
    }
  CHECK(red > 20);
}

// ------------------------------------------------------------------------------------------------
// The tool
// ------------------------------------------------------------------------------------------------

TEST_CASE("dvanet_eval: help and argument errors") {
  Cmd c = run_eval("--help");
  CHECK(c.rc == 0);
  CHECK(c.out.find("usage: dvanet_eval") != std::string::npos);
  check_exit2("", "nothing to evaluate");
  check_exit2("--dataset eth3d /tmp", "unknown dataset");
  check_exit2("--est a.pfm --gt b.pfm --zmin 1", "--zmin, --zmax and --res go together");
  check_exit2("--dataset middlebury " + kMoto + " --method sgbm --est-dir /nonexistent/dir", "/nonexistent/dir");
  check_exit2("--dataset middlebury " + kMoto + " --method model --weights /nonexistent.ckpt", "nonexistent.ckpt");
}

TEST_CASE("dvanet_eval: one pair, figures and WRDE computed by hand, mask, the min-images note") {
  TempDir t;
  // 20 x 20, gt 10 px (PFM), est 8 px (16-bit PNG: 2048 / 256). Error 2 px everywhere:
  // EPE 2, >1 px 1, >2 px 0 (2 > 2 is false), D1 0 (not > 3 px).
  // f*b = 100: z_gt 10, z_est 12.5, 25 % in the bin (0, 10] of [0, 30] by 10.
  dvanet::io::write_pfm(t / "gt.pfm", std::vector<float>(400, 10.0f), 20, 20);
  write_u16(t / "est.png", std::vector<uint16_t>(400, 2048), 20, 20);
  const std::string cam = " --focal 100 --baseline 1 --zmin 0 --zmax 30 --res 10";
  Cmd c = run_eval("--est " + t / "est.png" + " --gt " + t / "gt.pfm" + cam + " --min-images 1 --json " + t / "a.json");
  REQUIRE(c.rc == 0);
  const std::string js = slurp(t / "a.json");
  CHECK(json_number(js, "epe") == doctest::Approx(2.0));
  CHECK(json_number(js, "bad1") == 1.0);
  CHECK(json_number(js, "bad2") == 0.0);
  CHECK(json_number(js, "bad3") == 0.0);
  CHECK(json_number(js, "bad4") == 0.0);
  CHECK(json_number(js, "d1") == 0.0);
  CHECK(json_number(js, "wrde") == doctest::Approx(25.0));
  CHECK(std::isnan(json_number(js, "wrde_near")));
  CHECK(json_number(js, "wrde_far") == doctest::Approx(25.0));
  CHECK(json_number(js, "pairs") == 1);
  CHECK(json_number(js, "valid_pixels") == 400);
  CHECK(js.find("\"curve\": [{\"z\": 5, \"rel_err\": 25") != std::string::npos);
  CHECK(c.out.find("25.000") != std::string::npos);
  CHECK(c.out.find("WRDE: depth 0..30 m in 10 m bins") != std::string::npos);  // the default unit: m

  // the paper's min-images (10) leaves no bin with one pair: a clear note, WRDE null
  c = run_eval("--est " + t / "est.png" + " --gt " + t / "gt.pfm" + cam + " --json " + t / "b.json");
  REQUIRE(c.rc == 0);
  CHECK(c.out.find("no depth bin was seen in >= 10 images") != std::string::npos);
  CHECK(c.out.find("--min-images 1") != std::string::npos);
  CHECK(std::isnan(json_number(slurp(t / "b.json"), "wrde")));

  // a mask keeping the left half: 200 valid pixels
  cv::Mat m(20, 20, CV_8U, cv::Scalar(0));
  m(cv::Rect(0, 0, 10, 20)).setTo(255);
  cv::imwrite(t / "mask.png", m);
  c = run_eval("--est " + t / "est.png" + " --gt " + t / "gt.pfm" + " --mask " + t / "mask.png" + " --json " +
               t / "c.json");
  REQUIRE(c.rc == 0);
  CHECK(json_number(slurp(t / "c.json"), "valid_pixels") == 200);
  CHECK(c.out.find("WRDE: not computed") != std::string::npos);

  // sizes must match
  write_u16(t / "small.png", std::vector<uint16_t>(100, 2048), 10, 10);
  check_exit2("--est " + t / "small.png" + " --gt " + t / "gt.pfm", "the estimate is 10x10");
}

TEST_CASE("dvanet_eval: one pair with --calib (camera and depth range), --max-disp-gt, --min-pixels, --unit") {
  TempDir t;
  // 20 x 20: gt 15 px in columns 0..5, 40 px in columns 6..19; the estimate 2 px less everywhere.
  std::vector<float> gt(400), est(400);
  for (int y = 0; y < 20; ++y)
    for (int x = 0; x < 20; ++x) {
      gt[size_t(y) * 20 + x] = x < 6 ? 15.0f : 40.0f;
      est[size_t(y) * 20 + x] = gt[size_t(y) * 20 + x] - 2.0f;
    }
  dvanet::io::write_pfm(t / "gt.pfm", gt, 20, 20);
  dvanet::io::write_pfm(t / "est.pfm", est, 20, 20);
  // calib.txt: f 1000 px, baseline 100 mm, doffs 4 px, vmin 6, vmax 46. Depth range (as for
  // --dataset middlebury): 1e5 / (46 + 4) = 2000 .. 1e5 / (6 + 4) = 10000 mm, bins of 200 mm (the
  // smallest step giving at most 60 bins: 100 mm gives 80). WRDE bins by the ground truth's depth,
  // inside the 5 % border (columns and rows 1..18):
  //   15 px: z 1e5 / 19 = 5263.2 mm, bin (5200, 5400], 5 x 18 = 90 pixels, error 19 / 17 - 1 = 11.765 %
  //   40 px: z 1e5 / 44 = 2272.7 mm, bin (2200, 2400], 13 x 18 = 234 pixels, error 44 / 42 - 1 = 4.762 %
  // (with doffs dropped: 15.4 % and 5.3 %, in bins (6600, 6800] and (2400, 2600]).
  write_text(t / "calib.txt",
             "cam0=[1000 0 10; 0 1000 10; 0 0 1]\ncam1=[1000 0 14; 0 1000 10; 0 0 1]\ndoffs=4\nbaseline=100\nwidth=20\n"
             "height=20\nndisp=64\nisint=0\nvmin=6\nvmax=46\n");
  const std::string pair = "--est " + t / "est.pfm" + " --gt " + t / "gt.pfm" + " --calib " + t / "calib.txt" + " --min-images 1";
  Cmd c = run_eval(pair + " --json " + t / "a.json");
  INFO(c.out << c.err);
  REQUIRE(c.rc == 0);
  std::string js = slurp(t / "a.json");
  CHECK(json_number(js, "valid_pixels") == 400);  // the default --max-disp-gt (192) keeps both
  CHECK(json_number(js, "epe") == doctest::Approx(2.0));
  CHECK(json_number(js, "zmin") == 2000);
  CHECK(json_number(js, "zmax") == 10000);
  CHECK(json_number(js, "res") == 200);
  CHECK(js.find("\"unit\": \"mm\"") != std::string::npos);  // --calib: mm
  CHECK(json_number(js, "min_pixels") == 10);
  auto curve = json_curve(js);
  REQUIRE(curve.size() == 2);
  CHECK(curve[0].first == 2300);
  CHECK(curve[0].second == doctest::Approx(100.0 * (44.0 / 42.0 - 1)).epsilon(1e-9));
  CHECK(curve[1].first == 5300);
  CHECK(curve[1].second == doctest::Approx(100.0 * (19.0 / 17.0 - 1)).epsilon(1e-9));
  CHECK(c.out.find("WRDE: depth 2000..10000 mm in 200 mm bins") != std::string::npos);
  CHECK(c.out.find("f 1000 px, b 100 mm, doffs 4 px") != std::string::npos);

  // --min-pixels: an image counts in a bin with MORE than N pixels there (the 15 px bin has 90)
  c = run_eval(pair + " --min-pixels 89 --json " + t / "b.json");
  REQUIRE(c.rc == 0);
  CHECK(json_curve(slurp(t / "b.json")).size() == 2);
  c = run_eval(pair + " --min-pixels 90 --json " + t / "b.json");
  REQUIRE(c.rc == 0);
  js = slurp(t / "b.json");
  CHECK(json_number(js, "min_pixels") == 90);
  curve = json_curve(js);
  REQUIRE(curve.size() == 1);
  CHECK(curve[0].first == 2300);

  // --max-disp-gt: valid ground truth is 0.1 < gt < D, so 40 drops the 40 px columns (6 x 20 pixels
  // stay, all 2 px off); <= 0: no bound. WRDE does not use it (both bins stay).
  c = run_eval(pair + " --max-disp-gt 40 --json " + t / "c.json");
  REQUIRE(c.rc == 0);
  js = slurp(t / "c.json");
  CHECK(json_number(js, "valid_pixels") == 120);
  CHECK(json_number(js, "max_disp_gt") == 40);
  CHECK(json_curve(js).size() == 2);
  CHECK(c.out.find("0.1 < gt < 40") != std::string::npos);
  c = run_eval(pair + " --max-disp-gt 40.5 --json " + t / "c.json");
  REQUIRE(c.rc == 0);
  CHECK(json_number(slurp(t / "c.json"), "valid_pixels") == 400);
  // the default in one-pair mode: --maxdisp when given (gt < 32: 120 pixels), else 192
  c = run_eval(pair + " --maxdisp 32 --json " + t / "c.json");
  REQUIRE(c.rc == 0);
  CHECK(json_number(slurp(t / "c.json"), "valid_pixels") == 120);
  c = run_eval(pair + " --maxdisp 32 --max-disp-gt 0 --json " + t / "c.json");
  REQUIRE(c.rc == 0);
  js = slurp(t / "c.json");
  CHECK(json_number(js, "valid_pixels") == 400);
  CHECK(js.find("\"max_disp_gt\": null") != std::string::npos);

  // --unit: the label of the depth figures (the numbers stay in the calibration's unit)
  c = run_eval(pair + " --unit furlong --json " + t / "d.json");
  REQUIRE(c.rc == 0);
  js = slurp(t / "d.json");
  CHECK(js.find("\"unit\": \"furlong\"") != std::string::npos);
  CHECK(json_number(js, "zmax") == 10000);
  CHECK(c.out.find("WRDE: depth 2000..10000 furlong in 200 furlong bins") != std::string::npos);

  // --calib and --focal/--baseline do not combine in dvanet_eval (it has no rule for which wins)
  check_exit2(pair + " --focal 500 --baseline 1", "give either --calib or --focal/--baseline");
  check_exit2(pair + " --min-pixels -1", "--min-pixels must be >= 0");
}

TEST_CASE("dvanet_eval: Middlebury with precomputed estimates (--est-dir), two methods, JSON and plot") {
  TempDir t;
  const auto pairs = ev::list_pairs(ev::DatasetKind::Middlebury, kMoto, {});
  const ev::Sample s = ev::load_sample(ev::DatasetKind::Middlebury, pairs[0], {});
  // method A: gt + 1.5 px (invalid pixels: 20); method B: gt + 0.5 px
  std::vector<float> ea(s.gt.data), eb(s.gt.data);
  for (size_t i = 0; i < ea.size(); ++i) {
    ea[i] = s.gt.data[i] > 0 ? s.gt.data[i] + 1.5f : 20.0f;
    eb[i] = s.gt.data[i] > 0 ? s.gt.data[i] + 0.5f : 20.0f;
  }
  dvanet::io::write_pfm(mk(t / "plus15/Motorcycle.pfm"), ea, 741, 500);
  dvanet::io::write_pfm(mk(t / "plus05/Motorcycle.pfm"), eb, 741, 500);
  Cmd c = run_eval("--dataset middlebury " + kMoto + " --est-dir " + t / "plus15" + " --est-dir " + t / "plus05" +
                   " --label half --min-images 1 --json " + t / "m.json" + " --plot " + t / "m.png" + " --curve");
  INFO(c.err);
  REQUIRE(c.rc == 0);
  const std::string js = slurp(t / "m.json");
  // over the 741 * 500 - 27226 = 343274 known pixels: every error is 1.5 px (float32 rounding aside)
  CHECK(json_number(js, "epe") == doctest::Approx(1.5).epsilon(1e-5));
  CHECK(json_number(js, "bad1") == 1.0);
  CHECK(json_number(js, "bad2") == 0.0);
  CHECK(json_number(js, "bad4") == 0.0);
  CHECK(json_number(js, "valid_pixels") == 343274);
  CHECK(json_number(js, "pairs") == 1);
  // WRDE: the same as the library on the same maps; z error 1.5 / (d + 1.5 + doffs) lies in
  // 1.5 / (60 + 32.586) = 1.6 % .. 1.5 / (7 + 32.586) = 3.8 %
  dm::WrdeConfig wc;
  wc.focal = 994.978;
  wc.baseline = 193.001;
  wc.doffs = 31.086;
  wc.zmin = 2100;
  wc.zmax = 5100;
  wc.res = 50;
  wc.min_images = 1;
  dm::WrdeAccumulator acc(wc);
  acc.add(ea, s.gt.data, 741, 500);
  const auto r = acc.result();
  CHECK(json_number(js, "wrde") == doctest::Approx(r.wrde).epsilon(1e-12));
  CHECK(json_number(js, "wrde_near") == doctest::Approx(r.near).epsilon(1e-12));
  CHECK(json_number(js, "wrde_far") == doctest::Approx(r.far).epsilon(1e-12));
  CHECK(r.wrde > 1.6);
  CHECK(r.wrde < 3.8);
  CHECK(count(js, "\"method\": ") == 3);  // top level + 2 under "methods"
  CHECK(js.find("\"method\": \"half\"") != std::string::npos);
  CHECK(count(js, "\"rel_err\": ") == 3 * size_t(r.kept_bins));  // top level + 2 methods
  CHECK(c.out.find("plus15") != std::string::npos);
  CHECK(c.out.find("half") != std::string::npos);
  CHECK(c.out.find("curve of plus15") != std::string::npos);
  const cv::Mat plot = cv::imread(t / "m.png");
  CHECK(plot.cols == 960);
  CHECK(plot.rows == 600);

  // --crop with full-size estimates, and the non-occluded subset
  c = run_eval("--dataset middlebury " + kMoto + " --est-dir " + t / "plus15" +
               " --crop 64x48+300+200 --subset noc --json " + t / "n.json");
  REQUIRE(c.rc == 0);
  const std::string jn = slurp(t / "n.json");
  CHECK(json_number(jn, "epe") == doctest::Approx(1.5).epsilon(1e-5));
  CHECK(json_number(jn, "valid_pixels") <= 64 * 48);
  CHECK(c.out.find("crop 64x48+300+200") != std::string::npos);

  // a folder without the scene's estimate
  fs::create_directories(t / "empty");
  check_exit2("--dataset middlebury " + kMoto + " --est-dir " + t / "empty", "no estimate for pair Motorcycle");
}

TEST_CASE("dvanet_eval: StereoSGBM on Motorcycle") {
  TempDir t;
  const Cmd c = run_eval("--dataset middlebury " + kMoto + " --method sgbm --json " + t / "s.json");
  INFO(c.out << c.err);
  REQUIRE(c.rc == 0);
  const std::string js = slurp(t / "s.json");
  // a classic baseline: not exact, but far from random on this well-textured pair
  const double epe = json_number(js, "epe"), bad2 = json_number(js, "bad2");
  MESSAGE("StereoSGBM on Motorcycle: EPE " << epe << " px, bad-2.0 " << 100 * bad2 << " %, bad-4.0 "
                                           << 100 * json_number(js, "bad4") << " %");
  CHECK(epe < 3.0);
  CHECK(bad2 < 0.2);
  CHECK(json_number(js, "bad4") <= bad2);
  CHECK(json_number(js, "filled_fraction") > 0.0);
  CHECK(json_number(js, "filled_fraction") < 0.5);
  CHECK(json_number(js, "valid_pixels") == 343274);
  // one pair and the paper's min-images: the note, no WRDE
  CHECK(c.out.find("no depth bin was seen in >= 10 images") != std::string::npos);
}

TEST_CASE("dvanet_eval: --sgbm-ndisp and --sgbm-block reach StereoSGBM; --final-pass reads frames_finalpass") {
  TempDir t;
  // A Scene Flow folder with one pair, a textured plane at disparity 40 (128 x 48), and only the
  // final pass's images: every run below needs --final-pass. Ground truth 0 (invalid) where the
  // match leaves the right view (x < 40).
  const int W = 128, H = 48;
  const auto sc = dvt::layered_scene(W, H, 40, 40, 0, 0, 0, 0, 3);
  std::vector<float> gt(sc.disp);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < 40; ++x) gt[size_t(y) * W + x] = 0;
  const fs::path seq = t.path / "sf";
  dvanet::io::write_pfm(mk(seq / "disparity/TEST/A/0000/left/0006.pfm"), gt, W, H);
  dvt::write_bytes(mk(seq / "frames_finalpass/TEST/A/0000/left/0006.png"), dvanet::io::encode_rgb_png(sc.left));
  dvt::write_bytes(mk(seq / "frames_finalpass/TEST/A/0000/right/0006.png"), dvanet::io::encode_rgb_png(sc.right));
  const std::string sgbm = "--dataset sceneflow " + seq.string() + " --method sgbm --final-pass --quiet";
  // the default numDisparities (--maxdisp, 192, capped at the largest multiple of 16 below the
  // width: 112) finds the plane
  Cmd c = run_eval(sgbm + " --json " + t / "a.json");
  INFO(c.out << c.err);
  REQUIRE(c.rc == 0);
  std::string js = slurp(t / "a.json");
  CHECK(json_number(js, "pairs") == 1);
  CHECK(json_number(js, "valid_pixels") == (W - 40) * H);
  const double epe_default = json_number(js, "epe");
  MESSAGE("StereoSGBM on the plane at 40 px: EPE " << epe_default << ", bad-4 " << json_number(js, "bad4"));
  // a margin on behaviour, not a tolerance: found (measured 2026-12-25: EPE 0.0081 px; 0.0078 with
  // --sgbm-ndisp 48 --sgbm-block 7) or not
  // (below: every pixel >= 9 px off)
  CHECK(epe_default < 1.0);
  CHECK(c.out.find("numDisparities 112, blockSize 5") != std::string::npos);
  // --sgbm-ndisp 20 (rounded up to 32): no disparity above 31 can come out, so every valid pixel
  // is at least 9 px off
  c = run_eval(sgbm + " --sgbm-ndisp 20 --json " + t / "b.json");
  REQUIRE(c.rc == 0);
  js = slurp(t / "b.json");
  CHECK(json_number(js, "bad4") == 1.0);
  CHECK(json_number(js, "epe") >= 9.0);
  CHECK(c.out.find("numDisparities 32, blockSize 5") != std::string::npos);
  // --sgbm-ndisp 48 finds it again; --sgbm-block 7 is named in the note
  c = run_eval(sgbm + " --sgbm-ndisp 48 --sgbm-block 7 --json " + t / "c.json");
  REQUIRE(c.rc == 0);
  const double epe48 = json_number(slurp(t / "c.json"), "epe");
  MESSAGE("--sgbm-ndisp 48 --sgbm-block 7: EPE " << epe48);
  CHECK(epe48 < 1.0);
  CHECK(c.out.find("numDisparities 48, blockSize 7") != std::string::npos);
  // the block reaches StereoSGBM: on a 40-pixel crop a 25-pixel block leaves no multiple of 16 of
  // disparities below the width (40 - 25 < 16), a 9-pixel block does
  check_exit2(sgbm + " --crop 40x48+88+0 --sgbm-block 25", "StereoSGBM needs images wider than 41 pixels, this one is 40");
  c = run_eval(sgbm + " --crop 40x48+88+0 --sgbm-block 9");
  CHECK(c.rc == 0);
  check_exit2(sgbm + " --sgbm-block 4", "--sgbm-block must be odd");
  // without --final-pass: the clean pass, which this folder does not have
  check_exit2("--dataset sceneflow " + seq.string() + " --method sgbm --quiet", "holds disparity/ and frames_cleanpass/");
}

TEST_CASE("dvanet_eval: the model on a small crop, next to StereoSGBM (the default methods), --device, exit 3") {
  // random weights (the official fixture's): the numbers are meaningless, the path is what is tested
  TempDir t;
  const std::string w = dvt::data_path("e2e/official/weights.ckpt");
  const std::string dev = std::to_string(dvt::test_device_index());
  const std::string args = "--dataset middlebury " + kMoto + " --weights " + w + " --maxdisp 64 --crop 64x64+340+220 --min-images 1";
  // neither --method nor --est-dir: model and sgbm, in that order
  Cmd c = run_eval(args + " --device " + dev + " --json " + t / "m.json");
  INFO(c.out << c.err);
  REQUIRE(c.rc == 0);
  CHECK(c.err.find("(maxdisp 64, device " + dev + ")") != std::string::npos);
  const std::string js = slurp(t / "m.json");
  CHECK(js.find("\"method\": \"model\"") < js.find("\"methods\""));  // the model's figures at the top
  CHECK(std::isfinite(json_number(js, "epe")));
  CHECK(json_number(js, "pairs") == 1);
  CHECK(json_number(js, "valid_pixels") > 0);
  CHECK(count(js, "\"method\": ") == 3);  // top level + model and sgbm under "methods"
  CHECK(count(js, "\"method\": \"sgbm\"") == 1);
  CHECK(js.find("\"method\": \"model\"", js.find("\"methods\"")) < js.find("\"method\": \"sgbm\""));
  CHECK(js.find("skipped\": \"") == std::string::npos);
  CHECK(c.out.find("model ") != std::string::npos);
  // --device: an index past the last device is refused (exit 2), which a run on device 0 would not
  // be; "sgbm,model" is two methods (sgbm alone would not load the model)
  check_exit2(args + " --method sgbm,model --device 99", "device index 99 is out of range");
  // OpenCL and device errors exit 3: no OpenCL platform at all
  fs::create_directories(t / "no_icd");
  c = run_eval(args + " --method model", "OCL_ICD_VENDORS=" + dvt::shell_quote(t / "no_icd"));
  CHECK(c.rc == 3);
  CHECK(c.err.find("no OpenCL platform found") != std::string::npos);
  CHECK(std::count(c.err.begin(), c.err.end(), '\n') == 1);
  // (sgbm alone needs no OpenCL)
  c = run_eval(args + " --method sgbm --quiet", "OCL_ICD_VENDORS=" + dvt::shell_quote(t / "no_icd"));
  CHECK(c.rc == 0);

  // The same figures in process: the crop of the pair through a Model with the same weights and
  // maxdisp, the metrics over the original evaluation's valid pixels (0.1 < gt < maxdisp).
  const auto pairs = ev::list_pairs(ev::DatasetKind::Middlebury, kMoto, {});
  REQUIRE(pairs.size() == 1);
  ev::Sample smp = ev::load_sample(ev::DatasetKind::Middlebury, pairs[0], {});
  ev::crop_sample(&smp, 340, 220, 64, 64);
  dvanet::ModelOptions mo;
  mo.device = dvt::test_device_index();
  mo.weights = w;
  mo.maxdisp = 64;
  const auto out = dvanet::Model(mo).run(smp.left, smp.right);
  const auto valid = dvanet::metrics::valid_mask(smp.gt.data, 64.0, smp.mask.empty() ? nullptr : &smp.mask);
  const auto m = dvanet::metrics::disparity_metrics(out.disparity, smp.gt.data, valid);
  MESSAGE("in process: EPE " << m.epe << " over " << m.valid_pixels << " px; dvanet_eval: " << json_number(js, "epe"));
  CHECK(json_number(js, "valid_pixels") == double(m.valid_pixels));
  CHECK(json_number(js, "epe") == doctest::Approx(m.epe).epsilon(1e-5));
  CHECK(json_number(js, "bad2") == doctest::Approx(m.bad2).epsilon(1e-5));
}

TEST_CASE("dvanet_eval: a KITTI folder with PNG estimates; calib files where present, the defaults elsewhere") {
  TempDir t;
  const int W = 40, H = 24;
  for (const char* id : {"000000_10", "000001_10"}) {
    write_rgb(t / (std::string("image_2/") + id + ".png"), W, H, 1);
    write_rgb(t / (std::string("image_3/") + id + ".png"), W, H, 2);
    write_u16(t / (std::string("disp_occ_0/") + id + ".png"), kitti_disp(W, H, 0), W, H);
  }
  write_text(t / "calib_cam_to_cam/000000.txt",
             "P_rect_02: 700 0 300 35 0 700 100 0 0 0 1 0\nP_rect_03: 700 0 300 -350 0 700 100 0 0 0 1 0\n");
  // estimates: gt + 2 px where valid
  auto d = kitti_disp(W, H, 0);
  for (auto& v : d)
    if (v) v = uint16_t(v + 512);
  write_u16(t / "est/000000_10.png", d, W, H);
  // the second pair's estimate: gt + 4 px
  for (auto& v : d)
    if (v) v = uint16_t(v + 512);
  write_u16(t / "est/000001_10.png", d, W, H);
  Cmd c = run_eval("--dataset kitti2015 " + t.path.string() + " --est-dir " + t / "est" + " --json " + t / "k.json");
  INFO(c.out << c.err);
  REQUIRE(c.rc == 0);
  std::string js = slurp(t / "k.json");
  CHECK(json_number(js, "pairs") == 2);
  CHECK(json_number(js, "epe") == doctest::Approx(3.0));  // the mean of the pairs' 2 and 4 px
  CHECK(json_number(js, "bad1") == 1.0);
  CHECK(json_number(js, "bad2") == doctest::Approx(0.5));  // > 2 px: the second pair only
  CHECK(c.out.find("1 of 2 pairs") != std::string::npos);
  CHECK(c.out.find("7..50 m in 0.15 m bins") != std::string::npos);
  // --limit 1: the first pair in key order only
  c = run_eval("--dataset kitti2015 " + t.path.string() + " --est-dir " + t / "est" + " --limit 1 --json " + t / "l.json");
  REQUIRE(c.rc == 0);
  js = slurp(t / "l.json");
  CHECK(json_number(js, "pairs") == 1);
  CHECK(json_number(js, "epe") == doctest::Approx(2.0));
  CHECK(c.out.find("kitti2015 at " + t.path.string() + ": 1 pair") != std::string::npos);
  c = run_eval("--dataset kitti2015 " + t.path.string() + " --est-dir " + t / "est" + " --limit 5 --json " + t / "l.json");
  REQUIRE(c.rc == 0);
  CHECK(json_number(slurp(t / "l.json"), "pairs") == 2);
  check_exit2("--dataset kitti2015 " + t.path.string() + " --est-dir " + t / "est" + " --limit -1", "--limit must be >= 0");
}

TEST_CASE("dvanet_eval: RSRD and Scene Flow folders with precomputed estimates") {
  TempDir t;
  const int W = 40, H = 60;
  // RSRD: gt 20 px (z = 1001.46 * 0.1188 / 20 = 5.95 m), estimates of the uncropped 40 x 60 frame
  // at 20.5 px: error 0.5 px, relative depth error 1 - 20 / 20.5 = 2.439 %
  write_rgb(t / "rsrd/train/S/left_half/17.jpg", W, H, 1);
  write_rgb(t / "rsrd/train/S/right_half/17.jpg", W, H, 2);
  write_u16(t / "rsrd/train/S/disparity_half/17.png", std::vector<uint16_t>(size_t(W) * H, 20 * 256), W, H);
  dvanet::io::write_pfm(mk(t / "rsrd_est/17.pfm"), std::vector<float>(size_t(W) * H, 20.5f), W, H);
  Cmd c = run_eval("--dataset rsrd " + t / "rsrd" + " --est-dir " + t / "rsrd_est" + " --min-images 1 --json " +
                   t / "r.json");
  INFO(c.out << c.err);
  REQUIRE(c.rc == 0);
  std::string js = slurp(t / "r.json");
  CHECK(json_number(js, "valid_pixels") == W * (H - 28));  // the paper's crop
  CHECK(json_number(js, "epe") == doctest::Approx(0.5));
  CHECK(json_number(js, "wrde") == doctest::Approx(100.0 * (1 - 20.0 / 20.5)));
  CHECK(c.out.find("2..8 m in 0.15 m bins") != std::string::npos);
  CHECK(c.out.find("f 1001.46 px, b 0.1188 m") != std::string::npos);
  CHECK(c.out.find("< 64") != std::string::npos);  // valid gt below the RSRD maxdisp 64

  // Scene Flow: estimates mirror the disparity tree; no WRDE unless a depth range is given
  std::vector<float> d(size_t(32) * 24, 12.0f);
  for (const char* seq : {"TEST/A/0000", "TEST/B/0001"}) {
    const std::string s = seq;
    dvanet::io::write_pfm(mk(t / ("sf/disparity/" + s + "/left/0006.pfm")), d, 32, 24);
    write_rgb(t / ("sf/frames_cleanpass/" + s + "/left/0006.png"), 32, 24, 1);
    write_rgb(t / ("sf/frames_cleanpass/" + s + "/right/0006.png"), 32, 24, 2);
    dvanet::io::write_pfm(mk(t / ("sf_est/" + s + "/left/0006.pfm")), std::vector<float>(d.size(), 14.5f), 32, 24);
  }
  c = run_eval("--dataset sceneflow " + t / "sf" + " --est-dir " + t / "sf_est" + " --filter TEST/B --json " +
               t / "s.json");
  REQUIRE(c.rc == 0);
  js = slurp(t / "s.json");
  CHECK(json_number(js, "pairs") == 1);
  CHECK(json_number(js, "epe") == doctest::Approx(2.5));
  CHECK(json_number(js, "bad2") == 1.0);
  CHECK(json_number(js, "bad3") == 0.0);
  CHECK(js.find("\"wrde_config\": null") != std::string::npos);
  CHECK(c.out.find("WRDE: not computed") != std::string::npos);
}
