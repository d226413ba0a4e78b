// dvanet_cl --confidence, --min-confidence, --lr-check and --scale (apps/dvanet_cl/stereo.cpp), run
// as a separate process with the bundled model on a synthetic two-layer scene of known disparity
// (dvt::layered_scene): the files written, each format's marking of the invalid pixels against an
// in-process Model run with the same options, folder mode, and the option errors. (A file of its own
// rather than more of test_cli.cpp, which is at the size limit.)
#include <doctest/doctest.h>

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "dvanet/dvanet.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"
#include "test_util.hpp"

#ifndef DVANET_CLI_PATH
#error "DVANET_CLI_PATH must name the built dvanet_cl (tests/CMakeLists.txt sets it)"
#endif

namespace fs = std::filesystem;
using namespace dvanet;

namespace {

const std::string kModel = std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.safetensors";
constexpr int kW = 160, kH = 128;

struct Result {
  int rc = -1;
  std::string out, err;
};

struct Env {
  fs::path root;
  dvt::LayeredScene scene;  // background 8 px, rectangle [70,120) x [32,96) at 24 px
  std::string left_png, right_png;
  int runs = 0;
  Env() {
    root = fs::temp_directory_path() / ("dvanet_test_cli_stereo_" + std::to_string(::getpid()));
    fs::remove_all(root);
    fs::create_directories(root / "in");
    scene = dvt::layered_scene(kW, kH, 8, 24, 70, 120, 32, 96, 3);
    left_png = write(scene.left, "scene_l.png");
    right_png = write(scene.right, "scene_r.png");
  }
  ~Env() {
    std::error_code ec;
    fs::remove_all(root, ec);
  }
  std::string write(const ImageRGB8& im, const std::string& name) const {
    const std::string p = (root / "in" / name).string();
    cv::Mat rgb(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.data.data())), bgr;
    cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
    REQUIRE(cv::imwrite(p, bgr));
    return p;
  }
  Result run(std::vector<std::string> args) {
    const fs::path o = root / ("stdout_" + std::to_string(runs)), e = root / ("stderr_" + std::to_string(runs));
    ++runs;
    std::string cmd = dvt::shell_quote(DVANET_CLI_PATH) + " -d " + dvt::test_device_arg() + " -w " +
                      dvt::shell_quote(kModel) + " --maxdisp 64";
    for (const auto& a : args) cmd += " " + dvt::shell_quote(a);
    cmd += " >" + dvt::shell_quote(o.string()) + " 2>" + dvt::shell_quote(e.string()) + " </dev/null";
    const int st = std::system(cmd.c_str());
    Result r;
    r.rc = WIFEXITED(st) ? WEXITSTATUS(st) : 128;
    r.out = dvt::slurp(o);
    r.err = dvt::slurp(e);
    return r;
  }
};

Env& env() {
  static Env e;
  return e;
}

}  // namespace

TEST_CASE("dvanet_cl --confidence --min-confidence --lr-check: every output marks the invalid pixels") {
  auto& e = env();
  const fs::path o = e.root / "out_valid";
  const Result r = e.run({e.left_png, e.right_png, "-o", o.string(), "--confidence", "--min-confidence", "0.3",
                          "--lr-check", "1", "--focal", "100", "--baseline", "0.1", "--ply"});
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  CHECK(r.out.find("pixels invalid") != std::string::npos);
  CHECK(dvt::files_in(o) == std::vector<std::string>{"scene_l.ply", "scene_l_conf.pfm", "scene_l_conf.png", "scene_l_depth.pfm",
                                                "scene_l_depthnorm.pfm", "scene_l_disp.pfm", "scene_l_disp.png",
                                                "scene_l_disp_color.png"});
  // The same run in-process.
  ModelOptions mo{dvt::test_device_index(), kModel, 64, false};
  Model m(mo);
  RunOptions ro;
  ro.confidence = true;
  ro.min_confidence = 0.3f;
  ro.lr_check = 1.0f;
  const Outputs ref = m.run(e.scene.left, e.scene.right, ro);
  REQUIRE(ref.valid.size() == size_t(kW) * kH);
  const size_t n = ref.valid.size();
  size_t n_invalid = 0, strip = 0, strip_bad = 0;
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const size_t i = size_t(y) * kW + x;
      n_invalid += ref.valid[i] ? 0 : 1;
      if (x >= 56 && x < 68 && y >= 36 && y < 92) ++strip, strip_bad += ref.valid[i] ? 0 : 1;
    }
  // A minority of the pixels is invalid, the occluded strip mostly (measured 15.3 % of all pixels
  // invalid, 90.3 % of the strip).
  INFO("invalid " << n_invalid << " of " << n << ", strip " << strip_bad << " of " << strip);
  CHECK(n_invalid > n / 20);
  CHECK(n_invalid < n * 3 / 10);
  CHECK(strip_bad * 10 >= strip * 6);

  // PFM: +inf exactly at the invalid pixels, the in-process values elsewhere.
  const auto pfm = io::read_pfm((o / "scene_l_disp.pfm").string());
  REQUIRE(pfm.data.size() == n);
  size_t bad = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!ref.valid[i]) bad += std::isinf(pfm.data[i]) && pfm.data[i] > 0 ? 0 : 1;
    else bad += std::fabs(pfm.data[i] - ref.disparity[i]) <= 1e-6f ? 0 : 1;  // measured: identical
  }
  CHECK(bad == 0);
  // PNG16: 0 exactly at the invalid pixels, >= 1 elsewhere.
  const cv::Mat png = cv::imread((o / "scene_l_disp.png").string(), cv::IMREAD_UNCHANGED);
  REQUIRE(png.type() == CV_16UC1);
  bad = 0;
  for (size_t i = 0; i < n; ++i) bad += (png.at<uint16_t>(int(i / kW), int(i % kW)) == 0) == !ref.valid[i] ? 0 : 1;
  CHECK(bad == 0);
  // Colour: black at the invalid pixels; the whole image equals the rendering of the marked disparity.
  const cv::Mat col = cv::imread((o / "scene_l_disp_color.png").string(), cv::IMREAD_UNCHANGED);
  REQUIRE(col.type() == CV_8UC3);
  bad = 0;
  for (size_t i = 0; i < n; ++i)
    if (!ref.valid[i]) bad += col.at<cv::Vec3b>(int(i / kW), int(i % kW)) == cv::Vec3b(0, 0, 0) ? 0 : 1;
  CHECK(bad == 0);
  const cv::Mat want = cv::imdecode(io::encode_disparity_color_png(ref.disparity, kW, kH), cv::IMREAD_UNCHANGED);
  CHECK(cv::countNonZero(cv::Mat(col != want).reshape(1)) == 0);
  // Depth: +inf at the invalid pixels; PLY: one point per valid pixel (all have positive disparity here).
  const auto depth = io::read_pfm((o / "scene_l_depth.pfm").string());
  REQUIRE(depth.data.size() == n);
  size_t finite_depth = 0;
  bad = 0;
  for (size_t i = 0; i < n; ++i) {
    if (!ref.valid[i]) bad += std::isinf(depth.data[i]) ? 0 : 1;
    finite_depth += std::isfinite(depth.data[i]) && depth.data[i] > 0 ? 1 : 0;
  }
  CHECK(bad == 0);
  CHECK(finite_depth == n - n_invalid);
  CHECK(io::read_ply((o / "scene_l.ply").string()).points.size() == finite_depth);
  // Confidence: the PFM is Outputs::confidence (never marked), the PNG round(255 c).
  const auto conf = io::read_pfm((o / "scene_l_conf.pfm").string());
  CHECK(conf.data == ref.confidence);
  const cv::Mat cpng = cv::imread((o / "scene_l_conf.png").string(), cv::IMREAD_UNCHANGED);
  REQUIRE(cpng.type() == CV_8UC1);
  bad = 0;
  for (size_t i = 0; i < n; ++i) bad += cpng.at<uint8_t>(int(i / kW), int(i % kW)) == std::lround(255.0 * ref.confidence[i]) ? 0 : 1;
  CHECK(bad == 0);
}

TEST_CASE("dvanet_cl --scale 0.5 on a side-by-side pair and in folder mode") {
  auto& e = env();
  const auto plane = dvt::layered_scene(kW, kH, 20, 20, 0, 0, 0, 0, 5);
  ImageRGB8 sbs{2 * kW, kH, {}};
  for (int y = 0; y < kH; ++y) {
    sbs.data.insert(sbs.data.end(), plane.left.data.begin() + y * kW * 3, plane.left.data.begin() + (y + 1) * kW * 3);
    sbs.data.insert(sbs.data.end(), plane.right.data.begin() + y * kW * 3, plane.right.data.begin() + (y + 1) * kW * 3);
  }
  const std::string pair = e.write(sbs, "plane.png");
  const fs::path o = e.root / "out_scale";
  const Result r = e.run({pair, "-o", o.string(), "--scale", "0.5", "--no-color"});
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  CHECK(dvt::files_in(o) == std::vector<std::string>{"plane_depthnorm.pfm", "plane_disp.pfm", "plane_disp.png"});
  const auto pfm = io::read_pfm((o / "plane_disp.pfm").string());
  REQUIRE(pfm.width == kW);
  REQUIRE(pfm.height == kH);
  double err = 0;
  size_t cnt = 0;
  for (int y = 8; y < kH - 8; ++y)
    for (int x = 28; x < kW - 8; ++x) err += std::fabs(pfm.data[size_t(y) * kW + x] - 20.0f), ++cnt;
  CHECK(err / double(cnt) <= 1.0);  // measured 0.53 px (test_stereo: the same plane through the API)

  // Folder mode with the options: every pair gets its confidence files.
  const fs::path ld = e.root / "dirs" / "L", rd = e.root / "dirs" / "R", od = e.root / "out_dirs";
  fs::create_directories(ld);
  fs::create_directories(rd);
  fs::copy_file(e.left_png, ld / "a.png");
  fs::copy_file(e.right_png, rd / "a.png");
  const Result d = e.run({"--left-dir", ld.string(), "--right-dir", rd.string(), "-o", od.string(), "--confidence",
                          "--lr-check", "2", "--scale", "0.75", "--no-color"});
  INFO("stderr: " << d.err);
  REQUIRE(d.rc == 0);
  CHECK(dvt::files_in(od) == std::vector<std::string>{"a_conf.pfm", "a_conf.png", "a_depthnorm.pfm", "a_disp.pfm", "a_disp.png"});
  const auto dd = io::read_pfm((od / "a_disp.pfm").string());
  CHECK(std::count_if(dd.data.begin(), dd.data.end(), [](float v) { return std::isinf(v); }) > 0);
}

TEST_CASE("dvanet_cl: --min-confidence, --lr-check and --scale refuse nonsense, exit 2, no files") {
  auto& e = env();
  struct C {
    std::vector<std::string> args;
    std::string needle;
  };
  const std::vector<C> cases = {
      {{"--min-confidence", "1.5"}, "--min-confidence 1.5"}, {{"--min-confidence", "-0.1"}, "--min-confidence -0.1"},
      {{"--min-confidence", "abc"}, "--min-confidence"},     {{"--lr-check", "0"}, "--lr-check 0"},
      {{"--lr-check", "-2"}, "--lr-check -2"},               {{"--lr-check", "inf"}, "--lr-check"},
      {{"--scale", "0"}, "--scale 0"},                       {{"--scale", "1.5"}, "--scale 1.5"},
      {{"--scale", "nan"}, "--scale"},                       {{"--confidence=1"}, "--confidence takes no value"},
      {{"--scale"}, "option --scale needs a value"},
  };
  for (const auto& c : cases) {
    const fs::path o = e.root / "out_fail";
    std::vector<std::string> a = {e.left_png, e.right_png, "-o", o.string()};
    a.insert(a.end(), c.args.begin(), c.args.end());
    const Result r = e.run(a);
    INFO(c.needle << " stderr: " << r.err);
    CHECK(r.rc == 2);
    CHECK(r.err.find(c.needle) != std::string::npos);
    CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
    CHECK(dvt::files_in(o).empty());
  }
  // --help describes them.
  const Result h = e.run({"--help"});
  CHECK(h.rc == 0);
  for (const char* k : {"--confidence", "--min-confidence", "--lr-check", "twice", "--scale"})
    CHECK(h.out.find(k) != std::string::npos);
}
