// The dvanet_cl command-line tool, run as a separate process on small pairs (64x64 crops of the
// bundled example, maxdisp 64): each input form, each output's format and values against an
// in-process Model run, and each error case's exit code, message and absence of output files.
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "dvanet/dvanet.hpp"
#include "dvanet/weights.hpp"
#include "io/image.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"
#include "runtime/context.hpp"
#include "test_util.hpp"

#ifndef DVANET_CLI_PATH
#error "DVANET_CLI_PATH must name the built dvanet_cl (tests/CMakeLists.txt sets it)"
#endif
#ifndef DVANET_EXAMPLES_DIR
#error "DVANET_EXAMPLES_DIR must name the source tree's examples/ (tests/CMakeLists.txt sets it)"
#endif

namespace fs = std::filesystem;
using namespace dvanet;

namespace {

constexpr int kMaxdisp = 64;
constexpr int kSize = 64;

using dvt::shell_quote;
using dvt::slurp;
using dvt::write_file;

void write_rgb_png(const ImageRGB8& im, const std::string& path) {
  cv::Mat rgb(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.data.data())), bgr;
  cv::cvtColor(rgb, bgr, cv::COLOR_RGB2BGR);
  REQUIRE(cv::imwrite(path, bgr));
}

ImageRGB8 hconcat(const ImageRGB8& a, const ImageRGB8& b) {
  ImageRGB8 p;
  p.width = a.width + b.width;
  p.height = a.height;
  for (int y = 0; y < a.height; ++y) {
    p.data.insert(p.data.end(), a.data.begin() + long(size_t(y) * a.width * 3), a.data.begin() + long(size_t(y + 1) * a.width * 3));
    p.data.insert(p.data.end(), b.data.begin() + long(size_t(y) * b.width * 3), b.data.begin() + long(size_t(y + 1) * b.width * 3));
  }
  return p;
}

struct Result {
  int rc = -1;
  std::string out, err;
};

// Everything the tests share: the temp directory, the input files and the in-process reference.
struct Fixture {
  fs::path root;
  std::string weights;
  ImageRGB8 left, right;
  std::string left_png, right_png, pair_png;
  Outputs ref;
  long model_checks = 0, run_checks = 0;  // check() calls of a cached Model's construction / run
  int runs = 0;

  Fixture() {
    root = fs::temp_directory_path() / ("dvanet_test_cli_" + std::to_string(::getpid()));
    fs::remove_all(root);
    fs::create_directories(root / "in");
    weights = dvt::data_path("e2e/official/weights.ckpt");

    // 64x64 crops of the example's two views, at the same place in each half.
    const ImageRGB8 ex = io::load_image_rgb8(std::string(DVANET_EXAMPLES_DIR) + "/motorcycle_pair.png");
    ImageRGB8 l, r;
    io::split_side_by_side(ex, "example", &l, &r);
    left = io::crop_rgb8(l, 120, 40, kSize, kSize);
    right = io::crop_rgb8(r, 120, 40, kSize, kSize);
    left_png = in("left.png");
    right_png = in("right.png");
    pair_png = in("pair.png");
    write_rgb_png(left, left_png);
    write_rgb_png(right, right_png);
    write_rgb_png(hconcat(left, right), pair_png);

    const ModelOptions mo{dvt::test_device_index(), weights, kMaxdisp, false};
    {
      Model m(mo);  // compiles or loads the programs
      ref = m.run(left, right);
    }
    // A second Model finds every program in the on-disk cache, as each dvanet_cl process will.
    const long c0 = rt::checked_calls();
    Model m(mo);
    const long c1 = rt::checked_calls();
    m.run(left, right);
    model_checks = c1 - c0;
    run_checks = rt::checked_calls() - c1;
  }
  ~Fixture() {
    std::error_code ec;
    fs::remove_all(root, ec);
  }

  std::string in(const std::string& name) const { return (root / "in" / name).string(); }
  fs::path out(const std::string& name) const { return root / "out" / name; }

  // Runs dvanet_cl with `args` (and an optional environment prefix).
  Result run(const std::vector<std::string>& args, const std::string& env = "") {
    const fs::path o = root / ("stdout_" + std::to_string(runs)), e = root / ("stderr_" + std::to_string(runs));
    ++runs;
    std::string cmd = env.empty() ? "" : env + " ";
    cmd += shell_quote(DVANET_CLI_PATH);
    for (const auto& a : args) cmd += " " + shell_quote(a);
    cmd += " >" + shell_quote(o.string()) + " 2>" + shell_quote(e.string()) + " </dev/null";
    const int st = std::system(cmd.c_str());
    Result r;
    r.rc = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + (WIFSIGNALED(st) ? WTERMSIG(st) : 0);
    r.out = slurp(o);
    r.err = slurp(e);
    return r;
  }
  // The usual arguments for a run on the fixture pair.
  std::vector<std::string> base(const std::string& outdir) const {
    return {"--weights", weights, "--maxdisp", std::to_string(kMaxdisp), "-o", outdir};
  }
};

Fixture& fx() {
  static Fixture f;
  return f;
}

std::vector<std::string> sorted(std::vector<std::string> v) {
  std::sort(v.begin(), v.end());
  return v;
}

float le_f32(const std::string& s, size_t off) {
  uint32_t u = 0;
  for (int i = 0; i < 4; ++i) u |= uint32_t(uint8_t(s[off + i])) << (8 * i);
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}

// The disparity PFM: header, little-endian, bottom row first, values = the in-process run.
void check_disp_pfm(const fs::path& p, const std::vector<float>& ref) {
  const std::string raw = slurp(p);
  const std::string header = "Pf\n64 64\n-1.0\n";
  REQUIRE(raw.size() == header.size() + size_t(kSize) * kSize * 4);
  CHECK(raw.substr(0, header.size()) == header);
  // the first row stored is the image's bottom row
  for (int x = 0; x < kSize; x += 9) {
    CHECK(le_f32(raw, header.size() + size_t(x) * 4) == doctest::Approx(ref[size_t(kSize - 1) * kSize + x]).epsilon(1e-6));
    CHECK(le_f32(raw, header.size() + (size_t(kSize - 1) * kSize + x) * 4) == doctest::Approx(ref[x]).epsilon(1e-6));
  }
  const auto pfm = io::read_pfm(p.string());
  CHECK(pfm.width == kSize);
  CHECK(pfm.height == kSize);
  CHECK(pfm.scale < 0);
  DVT_CHECK_CLOSE(pfm.data, ref, 1e-6, 0.0);
}

void check_disp_png(const fs::path& p, const std::vector<float>& ref) {
  const cv::Mat m = cv::imread(p.string(), cv::IMREAD_UNCHANGED);
  REQUIRE(m.type() == CV_16UC1);
  REQUIRE(m.cols == kSize);
  REQUIRE(m.rows == kSize);
  int bad = 0;
  for (int y = 0; y < kSize; ++y)
    for (int x = 0; x < kSize; ++x) {
      const double want = std::clamp(std::round(double(ref[size_t(y) * kSize + x]) * 256.0), 1.0, 65535.0);
      if (std::fabs(double(m.at<uint16_t>(y, x)) - want) > 1.0) ++bad;
    }
  CHECK(bad == 0);
}

// The colour PNG: exactly the turbo rendering of the in-process disparity (the colour map itself
// is checked against its published values in test_io).
void check_color_png(const fs::path& p, const std::vector<float>& ref) {
  const cv::Mat m = cv::imread(p.string(), cv::IMREAD_UNCHANGED);
  REQUIRE(m.type() == CV_8UC3);
  CHECK(m.cols == kSize);
  CHECK(m.rows == kSize);
  const cv::Mat want = cv::imdecode(io::encode_disparity_color_png(ref, kSize, kSize), cv::IMREAD_UNCHANGED);
  REQUIRE(want.size() == m.size());
  CHECK(cv::countNonZero(cv::Mat(m != want).reshape(1)) == 0);
}

// Depth PFM and PLY against f*b/(d+doffs) of the reference disparity.
void check_metric(const fs::path& depth_pfm, const fs::path& ply, double f, double b, double doffs, double cx, double cy) {
  const auto& ref = fx().ref.disparity;
  std::vector<float> want(ref.size());
  for (size_t i = 0; i < ref.size(); ++i) {
    const double den = double(ref[i]) + doffs;
    want[i] = den > 0 ? float(f * b / den) : std::numeric_limits<float>::infinity();
  }
  const auto z = io::read_pfm(depth_pfm.string());
  REQUIRE(z.data.size() == want.size());
  size_t valid = 0, bad = 0;
  for (size_t i = 0; i < want.size(); ++i) {
    if (std::isinf(want[i])) {
      if (!std::isinf(z.data[i])) ++bad;
      continue;
    }
    ++valid;
    if (std::fabs(z.data[i] - want[i]) > 1e-4 * std::fabs(want[i]) + 1e-6) ++bad;
  }
  CHECK(bad == 0);
  if (ply.empty()) return;

  const std::string raw = slurp(ply);
  CHECK(raw.rfind("ply\nformat binary_little_endian 1.0\n", 0) == 0);
  CHECK(raw.find("element vertex " + std::to_string(valid) + "\n") != std::string::npos);
  const auto cloud = io::read_ply(ply.string());
  REQUIRE(cloud.points.size() == valid);
  size_t k = 0, badp = 0;
  const auto& im = fx().left;
  for (int y = 0; y < kSize; ++y)
    for (int x = 0; x < kSize; ++x) {
      const size_t i = size_t(y) * kSize + x;
      if (std::isinf(want[i])) continue;
      const auto& p = cloud.points[k++];
      const double Z = want[i];
      const bool ok = std::fabs(p.z - Z) <= 1e-4 * Z && std::fabs(p.x - (x - cx) * Z / f) <= 1e-4 * Z &&
                      std::fabs(p.y - (y - cy) * Z / f) <= 1e-4 * Z && p.r == im.data[i * 3] && p.g == im.data[i * 3 + 1] &&
                      p.b == im.data[i * 3 + 2];
      if (!ok) ++badp;
    }
  CHECK(badp == 0);
}

// A failing run: its exit code, a one-line message with `needle`, and no output files.
void check_fails(const std::vector<std::string>& args, int rc, const std::string& needle, const std::string& env = "",
                 bool one_line = true) {
  const fs::path o = fx().root / "fail_out";
  std::error_code ec;
  fs::remove_all(o, ec);
  std::vector<std::string> a = fx().base(o.string());
  a.insert(a.end(), args.begin(), args.end());
  const Result r = fx().run(a, env);
  INFO("args: " << [&] {
    std::string s;
    for (const auto& x : args) s += x + " ";
    return s;
  }());
  INFO("stderr: " << r.err);
  CHECK(r.rc == rc);
  CHECK(r.err.find(needle) != std::string::npos);
  CHECK(r.err.rfind("dvanet_cl: ", 0) == 0);
  if (one_line) CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
  CHECK(dvt::files_in(o).empty());
}

}  // namespace

TEST_CASE("dvanet_cl PAIR: every output, checked against an in-process Model run") {
  auto& f = fx();
  const fs::path o = f.out("pair");
  std::vector<std::string> a = f.base(o.string());
  a.insert(a.end(), {f.pair_png, "--focal", "80", "--baseline", "0.3", "--doffs", "1.5", "--ply"});
  const Result r = f.run(a);
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  CHECK(r.out.find("pair_disp.pfm") != std::string::npos);
  CHECK(dvt::files_in(o) == sorted({"pair_disp.pfm", "pair_disp.png", "pair_disp_color.png", "pair_depthnorm.pfm", "pair_depth.pfm",
                               "pair.ply"}));
  check_disp_pfm(o / "pair_disp.pfm", f.ref.disparity);
  check_disp_png(o / "pair_disp.png", f.ref.disparity);
  check_color_png(o / "pair_disp_color.png", f.ref.disparity);
  const auto dn = io::read_pfm((o / "pair_depthnorm.pfm").string());
  DVT_CHECK_CLOSE(dn.data, f.ref.depth_norm, 1e-6, 0.0);
  // no calibration file: cx, cy are the image centre
  check_metric(o / "pair_depth.pfm", o / "pair.ply", 80, 0.3, 1.5, (kSize - 1) / 2.0, (kSize - 1) / 2.0);
}

TEST_CASE("dvanet_cl LEFT RIGHT with --calib, --no-color, --profile") {
  auto& f = fx();
  const std::string calib = f.in("calib.txt");
  write_file(calib,
             "cam0=[80 0 30.5; 0 80 28; 0 0 1]\ncam1=[80 0 32.5; 0 80 28; 0 0 1]\ndoffs=2\nbaseline=0.3\nwidth=64\nheight=64\n"
             "ndisp=64\nisint=0\nvmin=1\nvmax=60\n");
  const fs::path o = f.out("lr");
  std::vector<std::string> a = f.base(o.string());
  a.insert(a.end(), {f.left_png, f.right_png, "--calib", calib, "--ply", "--no-color", "--profile"});
  const Result r = f.run(a);
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  CHECK(dvt::files_in(o) == sorted({"left_disp.pfm", "left_disp.png", "left_depthnorm.pfm", "left_depth.pfm", "left.ply"}));
  check_disp_pfm(o / "left_disp.pfm", f.ref.disparity);
  check_disp_png(o / "left_disp.png", f.ref.disparity);
  check_metric(o / "left_depth.pfm", o / "left.ply", 80, 0.3, 2.0, 30.5, 28.0);
  CHECK(r.out.find("stages (ms)") != std::string::npos);
  CHECK(r.out.find("layers by kernel time") != std::string::npos);
  CHECK(r.out.find("feature_extraction") != std::string::npos);

  // --focal / --baseline / --doffs override the file's values one by one (README: "the options
  // above override it"); the principal point stays the file's
  const fs::path o3 = f.out("lr_override");
  std::vector<std::string> c = f.base(o3.string());
  c.insert(c.end(), {f.left_png, f.right_png, "--calib", calib, "--focal", "100", "--doffs", "0.5", "--ply", "--no-color", "-q"});
  const Result ro = f.run(c);
  INFO("stderr (--focal --doffs over --calib): " << ro.err);
  REQUIRE(ro.rc == 0);
  check_metric(o3 / "left_depth.pfm", o3 / "left.ply", 100, 0.3, 0.5, 30.5, 28.0);
  const fs::path o4 = f.out("lr_override_b");
  c = f.base(o4.string());
  c.insert(c.end(), {f.left_png, f.right_png, "--calib", calib, "--baseline", "0.6", "--no-color", "-q"});
  const Result rb = f.run(c);
  INFO("stderr (--baseline over --calib): " << rb.err);
  REQUIRE(rb.rc == 0);
  check_metric(o4 / "left_depth.pfm", "", 80, 0.6, 2.0, 30.5, 28.0);

  // -q: nothing on stdout
  const fs::path o2 = f.out("lr_quiet");
  std::vector<std::string> b = f.base(o2.string());
  b.insert(b.end(), {f.left_png, f.right_png, "-q", "--no-color"});
  const Result q = f.run(b);
  CHECK(q.rc == 0);
  CHECK(q.out.empty());
  CHECK(dvt::files_in(o2) == sorted({"left_disp.pfm", "left_disp.png", "left_depthnorm.pfm"}));
}

TEST_CASE("dvanet_cl --left-dir/--right-dir: pairs by name, a missing partner reported, the others processed") {
  auto& f = fx();
  const fs::path ld = f.root / "dirs" / "L", rd = f.root / "dirs" / "R";
  fs::create_directories(ld);
  fs::create_directories(rd);
  fs::copy_file(f.left_png, ld / "a.png");
  fs::copy_file(f.right_png, rd / "a.png");
  fs::copy_file(f.left_png, ld / "b.png");
  fs::copy_file(f.right_png, rd / "b.png");
  fs::copy_file(f.left_png, ld / "c.png");  // no partner
  fs::copy_file(f.right_png, rd / "d.png");  // no partner either
  write_file((ld / "notes.txt").string(), "not an image");
  const fs::path o = f.out("dirs");
  std::vector<std::string> a = f.base(o.string());
  a.insert(a.end(), {"--left-dir", ld.string(), "--right-dir", rd.string(), "--no-color"});
  const Result r = f.run(a);
  INFO("stdout: " << r.out);
  INFO("stderr: " << r.err);
  CHECK(r.rc == 3);  // folder mode: 3 when any pair failed (issue 19)
  CHECK(r.err.find("c.png: no partner") != std::string::npos);
  CHECK(r.err.find("d.png has no partner") != std::string::npos);
  CHECK(r.err.find("a.png:") != std::string::npos);  // one progress line per pair (stderr is no TTY)
  CHECK(r.out.find("3 pairs: 2 processed, 0 skipped, 1 failed") != std::string::npos);
  CHECK(r.out.find("median") != std::string::npos);
  CHECK(dvt::files_in(o) ==
        sorted({"a_disp.pfm", "a_disp.png", "a_depthnorm.pfm", "b_disp.pfm", "b_disp.png", "b_depthnorm.pfm"}));
  check_disp_pfm(o / "a_disp.pfm", f.ref.disparity);
  check_disp_pfm(o / "b_disp.pfm", f.ref.disparity);
}

TEST_CASE("dvanet_cl: help, version, devices") {
  auto& f = fx();
  Result r = f.run({"--help"});
  CHECK(r.rc == 0);
  CHECK(r.out.find("usage: dvanet_cl") != std::string::npos);
  CHECK(r.out.find("--left-dir") != std::string::npos);
  r = f.run({"--version"});
  CHECK(r.rc == 0);
  CHECK(r.out.find("dvanet_cl ") == 0);
  r = f.run({"--list-devices"});
  CHECK(r.rc == 0);
  CHECK(r.out.find("platform") != std::string::npos);
  CHECK(r.out.find("OpenCL") != std::string::npos);
  CHECK(r.out.find("\n*  0  ") != std::string::npos);  // the default marked
  // no OpenCL platform at all
  const std::string no_icd = "OCL_ICD_VENDORS=" + shell_quote((f.root / "no_icd").string());
  fs::create_directories(f.root / "no_icd");
  r = f.run({"--list-devices"}, no_icd);
  CHECK(r.rc == 3);
  CHECK(r.err.find("pocl-opencl-icd") != std::string::npos);
}

TEST_CASE("dvanet_cl: usage errors exit 2 naming the option") {
  auto& f = fx();
  check_fails({}, 2, "no input");
  check_fails({f.pair_png, "--maxdisp", "100"}, 2, "--maxdisp 100");
  check_fails({f.pair_png, "--maxdisp", "0"}, 2, "--maxdisp 0");
  check_fails({f.pair_png, "--maxdisp", "abc"}, 2, "--maxdisp abc");
  check_fails({f.pair_png, "--frobnicate"}, 2, "unknown option --frobnicate");
  check_fails({f.pair_png, "-d"}, 2, "option -d needs a value");
  check_fails({f.pair_png, "--ply"}, 2, "--ply needs calibration");
  check_fails({f.pair_png, "--focal", "80"}, 2, "--focal needs --baseline");
  check_fails({f.left_png, f.right_png, f.pair_png}, 2, "too many inputs");
  check_fails({"--left-dir", f.root.string()}, 2, "--left-dir and --right-dir go together");
  check_fails({f.pair_png, "-o", f.pair_png}, 2, "exists and is not a directory");
}

TEST_CASE("dvanet_cl: input errors exit 2 naming the file") {
  auto& f = fx();
  check_fails({f.in("nope.png")}, 2, "nope.png: cannot open");
  check_fails({f.left_png, f.in("nope.png")}, 2, "nope.png: cannot open");
  check_fails({(f.root / "in").string()}, 2, "is a directory");
  // truncated PNG and JPEG, empty file
  const std::string png = slurp(f.left_png);
  write_file(f.in("cut.png"), png.substr(0, png.size() / 2));
  check_fails({f.in("cut.png"), f.right_png}, 2, "cut.png: truncated PNG");
  cv::Mat bgr(kSize, kSize, CV_8UC3, cv::Scalar(10, 200, 30));
  std::vector<uint8_t> jpg;
  REQUIRE(cv::imencode(".jpg", bgr, jpg));
  write_file(f.in("cut.jpg"), std::string(jpg.begin(), jpg.begin() + long(jpg.size() * 2 / 3)));
  check_fails({f.in("cut.jpg"), f.right_png}, 2, "cut.jpg: truncated JPEG");
  write_file(f.in("empty.png"), "");
  check_fails({f.in("empty.png")}, 2, "empty.png: empty file");
  write_file(f.in("garbage.png"), "this is not an image at all");
  check_fails({f.in("garbage.png")}, 2, "garbage.png: cannot decode");
  // sizes
  cv::Mat small(48, 64, CV_8UC3, cv::Scalar(1, 2, 3));
  REQUIRE(cv::imwrite(f.in("r48.png"), small));
  check_fails({f.left_png, f.in("r48.png")}, 2, "must have the same size");
  cv::Mat odd(64, 129, CV_8UC3, cv::Scalar(1, 2, 3));
  REQUIRE(cv::imwrite(f.in("odd.png"), odd));
  check_fails({f.in("odd.png")}, 2, "odd.png: side-by-side image has odd width 129");
  cv::Mat tiny(20, 40, CV_8UC3, cv::Scalar(1, 2, 3));
  REQUIRE(cv::imwrite(f.in("tiny.png"), tiny));
  check_fails({f.in("tiny.png")}, 2, "is 20x20, below the minimum of 32x32");
  cv::Mat one(1, 1, CV_8UC3, cv::Scalar(1, 2, 3));
  REQUIRE(cv::imwrite(f.in("one.png"), one));
  check_fails({f.in("one.png"), f.in("one.png")}, 2, "is 1x1, below the minimum of 32x32");
  // a header declaring 100000 x 100000 pixels
  {
    std::string h = "\x89PNG\r\n\x1a\n";
    auto be = [](uint32_t v) {
      std::string s(4, '\0');
      for (int i = 0; i < 4; ++i) s[i] = char(v >> (24 - 8 * i));
      return s;
    };
    auto chunk = [&](const std::string& type, const std::string& data) {
      const std::string td = type + data;
      return be(uint32_t(data.size())) + td + be(io::png_crc32(reinterpret_cast<const uint8_t*>(td.data()), td.size()));
    };
    const std::string png_huge = h + chunk("IHDR", be(100000) + be(100000) + std::string("\x08\x02\0\0\0", 5)) +
                                 chunk("IDAT", std::string("\x78\x9c\x03\0\0\0\0\x01", 8)) + chunk("IEND", "");
    write_file(f.in("huge.png"), png_huge);
  }
  check_fails({f.in("huge.png")}, 2, "huge.png: declared size 100000x100000");
  // calibration
  write_file(f.in("bad_calib.txt"), "cam0=[80 0 30; 0 80 28]\nbaseline=0.3\n");
  check_fails({f.pair_png, "--calib", f.in("bad_calib.txt")}, 2, "bad_calib.txt:1: cam0: must be a 3x3 matrix");
  check_fails({f.pair_png, "--calib", f.in("no_calib.txt")}, 2, "no_calib.txt: cannot open");
}

TEST_CASE("dvanet_cl: weights errors exit 2 naming the file") {
  auto& f = fx();
  const fs::path o = f.root / "fail_out";
  // missing
  std::vector<std::string> a = {"--weights", f.in("missing.ckpt"), "--maxdisp", "64", "-o", o.string(), f.pair_png};
  Result r = f.run(a);
  CHECK(r.rc == 2);
  CHECK(r.err.find("missing.ckpt: no such file") != std::string::npos);
  // corrupt: a truncated checkpoint, and random bytes
  const std::string ck = slurp(f.weights);
  write_file(f.in("truncated.ckpt"), ck.substr(0, ck.size() / 3));
  a[1] = f.in("truncated.ckpt");
  r = f.run(a);
  INFO("stderr: " << r.err);
  CHECK(r.rc == 2);
  CHECK(r.err.find("truncated.ckpt") != std::string::npos);
  CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
  write_file(f.in("noise.ckpt"), std::string(4096, '\x5a'));
  a[1] = f.in("noise.ckpt");
  r = f.run(a);
  CHECK(r.rc == 2);
  CHECK(r.err.find("noise.ckpt") != std::string::npos);
  // wrong keys: a well-formed .safetensors holding one unrelated tensor
  const std::string hdr = R"({"not_a_dvanet_key":{"dtype":"F32","shape":[1],"data_offsets":[0,4]}})";
  std::string st(8, '\0');
  for (int i = 0; i < 8; ++i) st[i] = char((uint64_t(hdr.size()) >> (8 * i)) & 0xff);
  st += hdr + std::string(4, '\0');
  write_file(f.in("wrong_keys.safetensors"), st);
  a[1] = f.in("wrong_keys.safetensors");
  r = f.run(a);
  INFO("stderr: " << r.err);
  CHECK(r.rc == 2);
  CHECK(r.err.find("wrong_keys.safetensors") != std::string::npos);
  CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
  CHECK(dvt::files_in(o).empty());
}

TEST_CASE("dvanet_cl: device and runtime errors exit 3 (2 for a bad device index), leaving no files") {
  auto& f = fx();
  // device index out of range: the library lists the valid ones
  check_fails({f.pair_png, "-d", "99"}, 2, "device index 99 is out of range; valid devices: 0: ");
  // no OpenCL platform
  fs::create_directories(f.root / "no_icd");
  check_fails({f.pair_png}, 3, "no OpenCL platform found",
              "OCL_ICD_VENDORS=" + shell_quote((f.root / "no_icd").string()));
  // an input whose volumes exceed the device's memory
  {
    cv::Mat big(4096, 4096, CV_8UC3, cv::Scalar(90, 120, 150));
    REQUIRE(cv::imwrite(f.in("big.png"), big));
  }
  check_fails({f.in("big.png"), f.in("big.png"), "--maxdisp", "1024"}, 3, "use a smaller --maxdisp");
  // the network fails half-way through the run (fault injection at the n-th OpenCL call)
  REQUIRE(f.run_checks > 10);
  const long n = f.model_checks + f.run_checks / 2;
  INFO("fault at check() call " << n << " (model " << f.model_checks << ", run " << f.run_checks << ")");
  check_fails({f.pair_png, "--ply", "--focal", "80", "--baseline", "0.3"}, 3, "CL_OUT_OF_RESOURCES",
              "DVANET_FAULT_INJECT=" + std::to_string(n) + ":CL_OUT_OF_RESOURCES");
  // an output file that cannot be written: the outputs' names are taken by directories
  const fs::path o = f.root / "blocked";
  fs::create_directories(o / "pair_depthnorm.pfm");
  std::vector<std::string> a = f.base(o.string());
  a.push_back(f.pair_png);
  const Result r = f.run(a);
  INFO("stderr: " << r.err);
  CHECK(r.rc == 3);
  CHECK(r.err.find("pair_depthnorm.pfm") != std::string::npos);
  CHECK(dvt::files_in(o) == std::vector<std::string>{"pair_depthnorm.pfm"});  // nothing else, no temporaries
}

// The promises a user relies on without reading the code: the bundled model is the default, a
// .safetensors file through --weights, -d, the default maxdisp, 16-bit / gray / RGBA inputs, the
// maxdisp limit, a failing rerun keeps the previous outputs, and a disabled cache writes nothing.
TEST_CASE("dvanet_cl: the bundled model is the default weights, and the same as --weights FILE.safetensors -d N") {
  auto& f = fx();
  const std::string bundled = std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.safetensors";
  const ModelOptions mo{dvt::test_device_index(), bundled, kMaxdisp, false};
  const Outputs want = Model(mo).run(f.left, f.right);
  CHECK(want.disparity != f.ref.disparity);  // really another model than the fixture's
  const fs::path o1 = f.out("bundled_default"), o2 = f.out("bundled_explicit");
  Result r = f.run({"--maxdisp", std::to_string(kMaxdisp), "-o", o1.string(), "-q", f.pair_png});
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  check_disp_pfm(o1 / "pair_disp.pfm", want.disparity);
  r = f.run({"-w", bundled, "-d", dvt::test_device_arg(), "--maxdisp", std::to_string(kMaxdisp), "-o", o2.string(), "-q",
             f.pair_png});
  REQUIRE(r.rc == 0);
  CHECK(slurp(o1 / "pair_disp.pfm") == slurp(o2 / "pair_disp.pfm"));
}

TEST_CASE("dvanet_cl: without --maxdisp the run uses the model's own range (192 for an original checkpoint)") {
  auto& f = fx();
  const ModelOptions mo{dvt::test_device_index(), f.weights, 192, false};
  const Outputs want = Model(mo).run(f.left, f.right);
  CHECK(want.disparity != f.ref.disparity);  // 192 gives another answer than 64 here
  const fs::path o = f.out("default_maxdisp");
  Result r = f.run({"--weights", f.weights, "-o", o.string(), f.pair_png});
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  CHECK(r.out.find("maxdisp 192") != std::string::npos);
  check_disp_pfm(o / "pair_disp.pfm", want.disparity);

  // the same weights with "maxdisp": "64" in their metadata: the run takes 64, and --info says so
  const std::string w64 = f.in("w64.safetensors");
  save_safetensors(w64, load_weights(f.weights), false, {{"maxdisp", "64"}, {"trained_on", "test"}});
  const fs::path o64 = f.out("meta_maxdisp");
  r = f.run({"--weights", w64, "-o", o64.string(), f.pair_png});
  REQUIRE(r.rc == 0);
  CHECK(r.out.find("maxdisp 64") != std::string::npos);
  check_disp_pfm(o64 / "pair_disp.pfm", f.ref.disparity);
  r = f.run({"--info", "-w", w64});
  CHECK(r.rc == 0);
  CHECK(r.out.find("maxdisp  64 (from the metadata)") != std::string::npos);
  CHECK(r.out.find("metadata trained_on: test") != std::string::npos);
  r = f.run({"--info", "-w", f.weights});
  CHECK(r.rc == 0);
  CHECK(r.out.find("PyTorch checkpoint") != std::string::npos);
  CHECK(r.out.find("maxdisp  192 (not in the file") != std::string::npos);
  // an invalid maxdisp in the metadata is refused naming the file
  const std::string wbad = f.in("wbad.safetensors");
  save_safetensors(wbad, load_weights(f.weights), false, {{"maxdisp", "100"}});
  check_fails({"--weights", wbad, "--maxdisp", "0", f.pair_png}, 2, "--maxdisp 0");
  const fs::path ob = f.root / "bad_meta_out";
  r = f.run({"--weights", wbad, "-o", ob.string(), f.pair_png});
  INFO("stderr: " << r.err);
  CHECK(r.rc == 2);
  CHECK(r.err.find("wbad.safetensors") != std::string::npos);
  CHECK(r.err.find("maxdisp") != std::string::npos);
  CHECK(dvt::files_in(ob).empty());
}

TEST_CASE("dvanet_cl: 16-bit, gray and RGBA inputs give the answer of their 8-bit RGB equivalent") {
  auto& f = fx();
  cv::Mat l8, r8;
  cv::cvtColor(cv::Mat(kSize, kSize, CV_8UC3, f.left.data.data()), l8, cv::COLOR_RGB2BGR);
  cv::cvtColor(cv::Mat(kSize, kSize, CV_8UC3, f.right.data.data()), r8, cv::COLOR_RGB2BGR);
  // 16-bit: v * 257 reads back as v (round(v16 / 257)); RGBA: alpha ignored
  cv::Mat l16, r16, la, ra, lg, rg;
  l8.convertTo(l16, CV_16UC3, 257.0);
  r8.convertTo(r16, CV_16UC3, 257.0);
  cv::cvtColor(l8, la, cv::COLOR_BGR2BGRA);
  cv::cvtColor(r8, ra, cv::COLOR_BGR2BGRA);
  for (int y = 0; y < kSize; ++y)
    for (int x = 0; x < kSize; ++x) la.at<cv::Vec4b>(y, x)[3] = uint8_t((x * 7 + y) & 255), ra.at<cv::Vec4b>(y, x)[3] = 3;
  cv::cvtColor(l8, lg, cv::COLOR_BGR2GRAY);
  cv::cvtColor(r8, rg, cv::COLOR_BGR2GRAY);
  REQUIRE(cv::imwrite(f.in("l16.png"), l16));
  REQUIRE(cv::imwrite(f.in("r16.png"), r16));
  REQUIRE(cv::imwrite(f.in("la.png"), la));
  REQUIRE(cv::imwrite(f.in("ra.png"), ra));
  REQUIRE(cv::imwrite(f.in("lg.png"), lg));
  REQUIRE(cv::imwrite(f.in("rg.png"), rg));
  // gray: the network sees the gray value in all three channels
  auto gray_rgb = [](const cv::Mat& g) {
    ImageRGB8 im;
    im.width = g.cols;
    im.height = g.rows;
    for (int y = 0; y < g.rows; ++y)
      for (int x = 0; x < g.cols; ++x) im.data.insert(im.data.end(), 3, g.at<uint8_t>(y, x));
    return im;
  };
  const ModelOptions mo{dvt::test_device_index(), f.weights, kMaxdisp, false};
  const Outputs want_gray = Model(mo).run(gray_rgb(lg), gray_rgb(rg));
  CHECK(want_gray.disparity != f.ref.disparity);
  struct In {
    const char *l, *r;
    const std::vector<float>* want;
  } ins[] = {{"l16.png", "r16.png", &f.ref.disparity}, {"la.png", "ra.png", &f.ref.disparity},
             {"lg.png", "rg.png", &want_gray.disparity}};
  for (const auto& in : ins) {
    const std::string l = in.l;
    CAPTURE(l);
    const fs::path o = f.out("formats");
    std::error_code ec;
    fs::remove_all(o, ec);
    std::vector<std::string> a = f.base(o.string());
    a.insert(a.end(), {f.in(in.l), f.in(in.r)});
    const Result r = f.run(a);
    INFO("stderr: " << r.err);
    REQUIRE(r.rc == 0);
    const std::string stem = l.substr(0, l.size() - 4);
    check_disp_pfm(o / (stem + "_disp.pfm"), *in.want);
  }
}

TEST_CASE("dvanet_cl: maxdisp above the limit is refused, naming it") {
  check_fails({fx().pair_png, "--maxdisp", "1088"}, 2, "at most 1024");
  check_fails({fx().pair_png, "--maxdisp", "999999999999"}, 2, "--maxdisp 999999999999");
}

TEST_CASE("dvanet_cl: a failing rerun into the same folder leaves the previous outputs intact") {
  auto& f = fx();
  const fs::path o = f.out("rerun");
  std::vector<std::string> a = f.base(o.string());
  a.push_back(f.pair_png);
  REQUIRE(f.run(a).rc == 0);
  std::map<std::string, std::string> before;
  for (const auto& n : dvt::files_in(o)) before[n] = slurp(o / n);
  REQUIRE(before.size() == 4);
  // the same pair, failing mid-run (an OpenCL call fails inside the network)
  const Result r = f.run(a, "DVANET_FAULT_INJECT=" + std::to_string(f.model_checks + f.run_checks / 2) + ":CL_OUT_OF_RESOURCES");
  INFO("stderr: " << r.err);
  CHECK(r.rc == 3);
  std::map<std::string, std::string> after;
  for (const auto& n : dvt::files_in(o)) after[n] = slurp(o / n);
  CHECK(after == before);  // the same files, byte for byte, and no temporaries left
}

TEST_CASE("dvanet_cl: DVANET_CL_CACHE_DIR=off writes nothing to any cache location") {
  auto& f = fx();
  const fs::path home = f.root / "home", xdg = f.root / "xdg";
  fs::create_directories(home);
  fs::create_directories(xdg);
  const fs::path o = f.out("nocache");
  std::vector<std::string> a = f.base(o.string());
  a.push_back(f.pair_png);
  // (PoCL keeps a kernel cache of its own under $XDG_CACHE_HOME/pocl: pointed elsewhere here, since
  // the promise is about dvanet-cl's files.)
  const std::string pocl = "POCL_CACHE_DIR=" + shell_quote((f.root / "pocl_cache").string());
  const Result r = f.run(a, pocl + " DVANET_CL_CACHE_DIR=off HOME=" + shell_quote(home.string()) +
                                " XDG_CACHE_HOME=" + shell_quote(xdg.string()));
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  check_disp_pfm(o / "pair_disp.pfm", f.ref.disparity);
  CHECK(dvt::files_in(home).empty());
  CHECK(dvt::files_in(xdg).empty());
  // and with the cache on, the same run does write there (so the check above can fail)
  const Result r2 =
      f.run(a, "env -u DVANET_CL_CACHE_DIR " + pocl + " HOME=" + shell_quote(home.string()) +
                   " XDG_CACHE_HOME=" + shell_quote(xdg.string()));
  REQUIRE(r2.rc == 0);
  CHECK(dvt::files_in(xdg) == std::vector<std::string>{"dvanet-cl"});
}

TEST_CASE("dvanet_cl --precision fp16: the in-process fp16 answer; a bad value or variable exits 2 naming it") {
  auto& f = fx();
  const fs::path o = f.out("fp16");
  std::vector<std::string> a = f.base(o.string());
  a.insert(a.end(), {f.pair_png, "--precision", "fp16", "--no-color"});
  const Result r = f.run(a);
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  ModelOptions mo{dvt::test_device_index(), f.weights, kMaxdisp, false};
  mo.precision = Precision::FP16;
  const Outputs ref16 = Model(mo).run(f.left, f.right);
  check_disp_pfm(o / "pair_disp.pfm", ref16.disparity);  // the same device and path: the same values
  CHECK(ref16.disparity != f.ref.disparity);                // and not the fp32 ones
  // --precision=fp32 is the default: the fp32 answer
  const fs::path o32 = f.out("fp32");
  std::vector<std::string> b = f.base(o32.string());
  b.insert(b.end(), {f.pair_png, "--precision=fp32", "--no-color"});
  REQUIRE(f.run(b).rc == 0);
  check_disp_pfm(o32 / "pair_disp.pfm", f.ref.disparity);
  check_fails({f.pair_png, "--precision", "fp8"}, 2, "--precision fp8: expected fp32 or fp16");
  check_fails({f.pair_png, "--precision"}, 2, "option --precision needs a value");
  check_fails({f.pair_png}, 2, "DVANET_PRECISION='half': expected fp32 or fp16", "DVANET_PRECISION=half");
  check_fails({f.pair_png}, 2, "precision fp16 cannot run the conv3d path clblast",
              "DVANET_PRECISION=fp16 DVANET_CONV3D=clblast");
}

namespace {
// The layer names of a --json plan, in order (each layer object starts with {"name": "...").
std::vector<std::string> json_layers(const std::string& j) {
  std::vector<std::string> v;
  const std::string key = "{\"name\": \"";
  for (size_t p = j.find(key); p != std::string::npos; p = j.find(key, p + 1)) {
    const size_t b = p + key.size(), e = j.find('"', b);
    v.push_back(j.substr(b, e - b));
  }
  return v;
}
}  // namespace

TEST_CASE("dvanet_cl --plan: the layers a profiled run times, for this device and for a GPU profile with no OpenCL") {
  auto& f = fx();
  // This device: the planned layers are exactly those an in-process profiled run of the pair times.
  ModelOptions mo;
  mo.device = dvt::test_device_index();
  mo.weights = f.weights;
  mo.maxdisp = kMaxdisp;
  mo.profiling = true;
  Model m(mo);
  const Outputs prof = m.run(f.left, f.right);
  std::vector<std::string> timed;
  for (const auto& [k, v] : prof.layer_ms) timed.push_back(k);
  const fs::path j1 = f.root / "plan_here.json";
  const Result r = f.run({"--plan", "-d", dvt::test_device_arg(), "--weights", f.weights, "--maxdisp",
                          std::to_string(kMaxdisp), "--size", std::to_string(f.left.height) + "x" + std::to_string(f.left.width),
                          "--json", j1.string()});
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  auto planned = json_layers(slurp(j1));
  const size_t n_planned = planned.size();
  std::sort(planned.begin(), planned.end());
  CHECK(std::unique(planned.begin(), planned.end()) == planned.end());  // each layer once
  CHECK(planned == timed);
  CHECK(r.out.find(std::to_string(n_planned) + " layers, ") != std::string::npos);

  // A GPU profile with no OpenCL platform at all (ocl-icd finds no vendor file): the H100's plan of
  // a KITTI-sized pair at maxdisp 192, its programs dumped; the same 97 layers as at 64x64 here
  // (the network has no size-dependent layers; the GPU runs other kernels for them).
  const fs::path j2 = f.root / "plan_h100.json", dump = f.root / "plan_h100_programs";
  const fs::path novendors = f.root / "no_icd_vendors";
  fs::create_directories(novendors);
  const Result g = f.run({"--plan", "nvidia-h100", "--weights", f.weights, "--size", "384x1248", "--maxdisp", "192",
                          "--json", j2.string(), "--dump-programs", dump.string()},
                         "OCL_ICD_VENDORS=" + shell_quote(novendors.string()));
  INFO("stderr: " << g.err);
  REQUIRE(g.rc == 0);
  const std::string j = slurp(j2);
  CHECK(json_layers(j).size() == n_planned);
  CHECK(n_planned == 97);
  CHECK(j.find("\"profile\": \"nvidia-h100\"") != std::string::npos);
  CHECK(j.find("\"device_class\": \"gpu\"") != std::string::npos);
  CHECK(j.find("\"program\": \"conv3d_winograd\", \"kernel\": \"conv3d_wino_chunked\"") != std::string::npos);
  CHECK(j.find("\"conv3d_interleaved") != std::string::npos);  // the GPU mapping of the direct conv3d
  CHECK(fs::is_regular_file(dump / "plan.json"));
  int cl_files = 0;
  for (const auto& e : fs::directory_iterator(dump)) cl_files += e.path().extension() == ".cl";
  CHECK(g.out.find(std::to_string(cl_files) + " programs") != std::string::npos);
  // The same command without the profile needs a device: with none it fails as a run would.
  const Result nodev = f.run({"--plan", "--weights", f.weights, "--size", "64x64"},
                             "OCL_ICD_VENDORS=" + shell_quote(novendors.string()));
  CHECK(nodev.rc == 3);

  // Errors: an unknown profile (exit 2, naming it and the known ones), plan options without --plan,
  // a second argument, a bad size; an unwritable --json leaves nothing.
  const Result bad = f.run({"--plan", "nvidia-h1000", "--weights", f.weights});
  CHECK(bad.rc == 2);
  CHECK(bad.err.find("nvidia-h1000") != std::string::npos);
  CHECK(bad.err.find("amd-mi250") != std::string::npos);
  check_fails({f.pair_png, "--json", "x.json"}, 2, "go with --plan");
  const Result two = f.run({"--plan", "nvidia-h100", "amd-mi250"});
  CHECK(two.rc == 2);
  CHECK(two.err.find("at most one argument") != std::string::npos);
  const Result sz = f.run({"--plan", "--size", "20x1248"});
  CHECK(sz.rc == 2);
  CHECK(sz.err.find("--size 20x1248") != std::string::npos);
  const Result unw = f.run({"--plan", "nvidia-h100", "--weights", f.weights, "--size", "64x64", "--json",
                            (f.root / "missing_dir" / "p.json").string()});
  CHECK(unw.rc == 3);
  CHECK_FALSE(fs::exists(f.root / "missing_dir"));

  // --list-profiles: every profile, one a line.
  const Result lp = f.run({"--list-profiles"});
  CHECK(lp.rc == 0);
  for (const auto& [name, desc] : list_device_profiles()) CHECK(lp.out.find(name + " ") != std::string::npos);
  CHECK(size_t(std::count(lp.out.begin(), lp.out.end(), '\n')) == list_device_profiles().size());
}
