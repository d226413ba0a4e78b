// Rectification from an OpenCV stereo calibration (include/dvanet/rectify.hpp, dvanet_cl --rectify).
//
// The known answer: a textured fronto-parallel plane at depth Z0 seen by a left camera and by a right
// camera at baseline B whose orientation is rotated by a known small rotation (and whose intrinsics,
// and in one case distortion, differ). Both views are rendered exactly by casting each pixel's ray
// onto the plane (3x3 supersampled); the calibration (K1, D1, K2, D2, R, T) is written with
// cv::FileStorage. After rectification every patch of the left view must be found in the right view
// on the same row (< 0.5 px; before: several px) at the disparity f_rect * B / Z_rect that the
// geometry predicts, and the CLI's metric depth must match the plane's depth in the rectified frame.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <limits>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

#include "dvanet/rectify.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"
#include "test_util.hpp"

#ifndef DVANET_CLI_PATH
#error "DVANET_CLI_PATH must name the built dvanet_cl (tests/CMakeLists.txt sets it)"
#endif

using namespace dvanet;
namespace fs = std::filesystem;

namespace {

constexpr int kW = 128, kH = 96;
constexpr double kZ0 = 0.5, kB = 0.1;  // plane depth and baseline (metres): disparity about 21 px

// Smooth value noise on the plane (metres), two octaves, one phase per colour channel.
double lattice(int i, int j, int c) {
  unsigned h = unsigned(i) * 73856093u ^ unsigned(j) * 19349663u ^ unsigned(c + 1) * 83492791u;
  h = (h ^ (h >> 13)) * 1274126177u;
  return double((h ^ (h >> 16)) & 1023u) / 1023.0;
}
double noise(double x, double y, int c) {
  const double fx = std::floor(x), fy = std::floor(y);
  const double tx = x - fx, ty = y - fy;
  const double sx = tx * tx * (3 - 2 * tx), sy = ty * ty * (3 - 2 * ty);
  const int i = int(fx), j = int(fy);
  const double a = lattice(i, j, c), b = lattice(i + 1, j, c), d = lattice(i, j + 1, c), e = lattice(i + 1, j + 1, c);
  return (a + (b - a) * sx) * (1 - sy) + (d + (e - d) * sx) * sy;
}
double texture(double X, double Y, int c) { return 255.0 * (0.65 * noise(X / 0.012, Y / 0.012, c) + 0.35 * noise(X / 0.035, Y / 0.035, c + 3)); }

struct Camera {
  cv::Matx33d K, R = cv::Matx33d::eye();  // R: world (left camera) -> camera
  cv::Vec3d C{0, 0, 0};                   // centre in world coordinates
  std::vector<double> D;                  // distortion (may be empty)
};

// Renders the plane Z = kZ0 (world = left camera coordinates) as `cam` sees it.
ImageRGB8 render(const Camera& cam) {
  const int S = 3;
  std::vector<cv::Point2d> px;
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x)
      for (int sy = 0; sy < S; ++sy)
        for (int sx = 0; sx < S; ++sx) px.emplace_back(x + (sx + 0.5) / S - 0.5, y + (sy + 0.5) / S - 0.5);
  std::vector<cv::Point2d> norm;  // normalised, undistorted image coordinates of each sample
  if (cam.D.empty()) {
    const cv::Matx33d Ki = cam.K.inv();
    for (const auto& p : px) {
      const cv::Vec3d r = Ki * cv::Vec3d(p.x, p.y, 1);
      norm.emplace_back(r[0] / r[2], r[1] / r[2]);
    }
  } else {
    cv::undistortPoints(px, norm, cam.K, cam.D, cv::noArray(), cv::noArray(),
                        cv::TermCriteria(cv::TermCriteria::COUNT | cv::TermCriteria::EPS, 100, 1e-14));
  }
  ImageRGB8 im;
  im.width = kW;
  im.height = kH;
  im.data.resize(size_t(kW) * kH * 3);
  for (int i = 0; i < kW * kH; ++i) {
    double acc[3] = {0, 0, 0};
    for (int s = 0; s < S * S; ++s) {
      const cv::Point2d& n = norm[size_t(i) * S * S + s];
      const cv::Vec3d rw = cam.R.t() * cv::Vec3d(n.x, n.y, 1);
      const double t = (kZ0 - cam.C[2]) / rw[2];
      const cv::Vec3d Xw = cam.C + t * rw;
      for (int c = 0; c < 3; ++c) acc[c] += texture(Xw[0], Xw[1], c);
    }
    for (int c = 0; c < 3; ++c) im.data[size_t(i) * 3 + c] = uint8_t(std::lround(std::clamp(acc[c] / (S * S), 0.0, 255.0)));
  }
  return im;
}

struct Scene {
  Camera left, right;
  StereoCalibration cal;
  ImageRGB8 l, r;
};

// The rig: right camera at (B, 0, 0), rotated by `rvec` (radians), other intrinsics, distortion d2.
Scene make_scene(cv::Vec3d rvec, std::vector<double> d2 = {}) {
  Scene s;
  s.left.K = cv::Matx33d(100, 0, 63.5, 0, 100, 47.5, 0, 0, 1);
  s.right.K = cv::Matx33d(104, 0, 66.0, 0, 103, 45.0, 0, 0, 1);
  cv::Matx33d Rr;
  cv::Rodrigues(rvec, Rr);
  s.right.R = Rr;
  s.right.C = cv::Vec3d(kB, 0, 0);
  s.right.D = d2;
  s.l = render(s.left);
  s.r = render(s.right);
  const cv::Vec3d T = -(Rr * s.right.C);  // X2 = R X1 + T
  for (int i = 0; i < 9; ++i) {
    s.cal.K1[size_t(i)] = s.left.K.val[i];
    s.cal.K2[size_t(i)] = s.right.K.val[i];
    s.cal.R[size_t(i)] = Rr.val[i];
  }
  s.cal.T = {T[0], T[1], T[2]};
  s.cal.D1 = {0, 0, 0, 0, 0};
  s.cal.D2 = d2.empty() ? std::vector<double>{0, 0, 0, 0, 0} : d2;
  s.cal.image_width = kW;
  s.cal.image_height = kH;
  return s;
}

const cv::Vec3d kRot(0.02, -0.03, 0.015);  // 1.1, 1.7, 0.9 degrees

// The plane's depth and disparity at rectified left pixel (u, v): the ray R1^T K_rect^-1 (u, v, 1)
// meets Z = kZ0 at t = kZ0 / r_z, and its depth in the rectified frame is t (the ray's z there is 1).
double rect_depth(const Rectifier& r, double u, double v) {
  const auto R1 = r.R1();
  const cv::Matx33d M(R1.data());
  const cv::Vec3d ray((u - r.cx()) / r.focal(), (v - r.cy()) / r.focal(), 1);
  return kZ0 / (M.t() * ray)[2];
}

float gray(const ImageRGB8& im, int x, int y) {
  const uint8_t* p = &im.data[(size_t(y) * im.width + x) * 3];
  return float(p[0] + p[1] + p[2]) / 3.0f;
}

struct Match {
  double dx = 0, dy = 0;
};
// Where the 11x11 patch of `a` at (x, y) lies in `b`: SSD over dx in [0, 40], dy in [-8, 8], then a
// parabola through the neighbours of the minimum in each direction (sub-pixel).
Match find_patch(const ImageRGB8& a, const ImageRGB8& b, int x, int y) {
  const int R = 5;
  auto ssd = [&](int dx, int dy) {
    double s = 0;
    for (int j = -R; j <= R; ++j)
      for (int i = -R; i <= R; ++i) {
        const double d = gray(a, x + i, y + j) - gray(b, x + i - dx, y + j + dy);
        s += d * d;
      }
    return s;
  };
  int bx = 0, by = 0;
  double best = std::numeric_limits<double>::infinity();
  for (int dy = -8; dy <= 8; ++dy)
    for (int dx = 0; dx <= 40; ++dx)
      if (const double s = ssd(dx, dy); s < best) best = s, bx = dx, by = dy;
  auto sub = [](double m, double c, double p) { return (m - 2 * c + p) > 0 ? 0.5 * (m - p) / (m - 2 * c + p) : 0.0; };
  Match m;
  m.dx = bx + sub(ssd(bx - 1, by), best, ssd(bx + 1, by));
  m.dy = by + sub(ssd(bx, by - 1), best, ssd(bx, by + 1));
  return m;
}

struct Alignment {
  double max_dy = 0, mean_dy = 0, max_ddisp = 0;
  int n = 0;
};
// Patches on a grid over the part of the view that has a partner (x >= 48).
Alignment alignment(const ImageRGB8& l, const ImageRGB8& r, const Rectifier* rect) {
  Alignment a;
  for (int y = 20; y <= kH - 20; y += 8)
    for (int x = 56; x <= kW - 14; x += 8) {
      const Match m = find_patch(l, r, x, y);
      a.max_dy = std::max(a.max_dy, std::fabs(m.dy));
      a.mean_dy += std::fabs(m.dy);
      if (rect) a.max_ddisp = std::max(a.max_ddisp, std::fabs(m.dx - rect->focal() * rect->baseline() / rect_depth(*rect, x, y)));
      ++a.n;
    }
  a.mean_dy /= a.n;
  return a;
}

// The calibration as cv::FileStorage writes it; `names` picks K1/M1 etc.
void write_calibration(const std::string& path, const StereoCalibration& c, bool intrinsics, bool extrinsics,
                       bool m_names = false, bool sizes = true) {
  cv::FileStorage fs(path, cv::FileStorage::WRITE);
  REQUIRE(fs.isOpened());
  if (intrinsics) {
    fs << (m_names ? "M1" : "K1") << cv::Mat(3, 3, CV_64F, const_cast<double*>(c.K1.data()));
    fs << "D1" << cv::Mat(1, int(c.D1.size()), CV_64F, const_cast<double*>(c.D1.data()));
    fs << (m_names ? "M2" : "K2") << cv::Mat(3, 3, CV_64F, const_cast<double*>(c.K2.data()));
    fs << "D2" << cv::Mat(1, int(c.D2.size()), CV_64F, const_cast<double*>(c.D2.data()));
  }
  if (extrinsics) {
    fs << "R" << cv::Mat(3, 3, CV_64F, const_cast<double*>(c.R.data()));
    fs << "T" << cv::Mat(3, 1, CV_64F, const_cast<double*>(c.T.data()));
    fs << "R1" << cv::Mat::eye(3, 3, CV_64F);  // as OpenCV's sample writes them: ignored (recomputed)
  }
  if (sizes) fs << "image_width" << c.image_width << "image_height" << c.image_height;
}

bool same(const StereoCalibration& a, const StereoCalibration& b) {
  return a.K1 == b.K1 && a.K2 == b.K2 && a.D1 == b.D1 && a.D2 == b.D2 && a.R == b.R && a.T == b.T && a.image_width == b.image_width &&
         a.image_height == b.image_height;
}

std::string bundled() { return std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.safetensors"; }

}  // namespace

TEST_CASE("rectify: a pair whose right camera is rotated comes out row-aligned at the disparity the geometry predicts") {
  const Scene s = make_scene(kRot);
  const Rectifier rect(s.cal, kW, kH);
  // The rectified projection: a common principal point (zero disparity), the baseline |T| = B.
  const auto P1 = rect.P1(), P2 = rect.P2();
  CHECK(P2[2] == doctest::Approx(P1[2]).epsilon(1e-12));
  CHECK(P2[6] == doctest::Approx(P1[6]).epsilon(1e-12));
  CHECK(rect.baseline() == doctest::Approx(kB).epsilon(1e-9));
  CHECK(rect.focal() == P1[0]);
  CHECK(std::fabs(P2[7]) < 1e-12);  // horizontal rig: no vertical offset
  ImageRGB8 l, r;
  rect.rectify(s.l, s.r, &l, &r);
  // Before: the rotation and the other principal point shift rows by several pixels.
  const Alignment before = alignment(s.l, s.r, nullptr);
  const Alignment after = alignment(l, r, &rect);
  MESSAGE("before: max |dy| " << before.max_dy << " px; after (" << after.n << " patches): max |dy| " << after.max_dy << ", mean "
                              << after.mean_dy << ", max |disparity - f B / Z| " << after.max_ddisp << " px; f_rect "
                              << rect.focal());
  CHECK(before.max_dy > 2.0);
  // 2026-12-18, Intel Xeon: measured max |dy| 0.19 px, max disparity error 0.17 px (bilinear
  // resampling and the parabola's bias); bars at about twice that, inside the issue's 0.5 px.
  CHECK(after.max_dy < 0.4);
  CHECK(after.max_ddisp < 0.35);
}

TEST_CASE("rectify: lens distortion of the right camera is undone too") {
  const Scene s = make_scene(kRot, {-0.25, 0.08, 0.001, -0.002, 0});
  const Rectifier rect(s.cal, kW, kH);
  ImageRGB8 l, r;
  rect.rectify(s.l, s.r, &l, &r);
  const Alignment after = alignment(l, r, &rect);
  // The same scene without telling the rectifier about the distortion: rows drift apart.
  StereoCalibration wrong = s.cal;
  wrong.D2 = {0, 0, 0, 0, 0};
  ImageRGB8 l2, r2;
  const Rectifier rect2(wrong, kW, kH);
  rect2.rectify(s.l, s.r, &l2, &r2);
  const Alignment ignored = alignment(l2, r2, &rect2);
  MESSAGE("distortion: max |dy| " << after.max_dy << ", max disparity error " << after.max_ddisp << " px; ignoring it: max |dy| "
                                  << ignored.max_dy << ", max disparity error " << ignored.max_ddisp);
  // 2026-12-18: measured max |dy| 0.12 px, max disparity error 0.084 px; ignoring the distortion
  // 0.99 / 1.29 px.
  CHECK(after.max_dy < 0.25);
  CHECK(after.max_ddisp < 0.2);
  CHECK(std::max(ignored.max_dy, ignored.max_ddisp) > 0.8);
}

TEST_CASE("rectify: calibration files: one YAML file, intrinsics.yml + extrinsics.xml with M1/M2, a Rodrigues R") {
  const Scene s = make_scene(kRot);
  dvt::TempDir dir("dvanet_rectify");
  write_calibration(dir / "calib.yml", s.cal, true, true);
  write_calibration(dir / "intrinsics.yml", s.cal, true, false, true, false);
  write_calibration(dir / "extrinsics.xml", s.cal, false, true, false, true);
  const StereoCalibration one = load_stereo_calibration({dir / "calib.yml"});
  const StereoCalibration two = load_stereo_calibration({dir / "intrinsics.yml", dir / "extrinsics.xml"});
  CHECK(same(one, s.cal));
  CHECK(same(two, s.cal));
  CHECK(dvt::slurp(dir / "intrinsics.yml").find("M1: !!opencv-matrix") != std::string::npos);  // really the alias
  CHECK(dvt::slurp(dir / "extrinsics.xml").rfind("<?xml", 0) == 0);
  // without image_width/height: no size stated, any size accepted
  write_calibration(dir / "nosize.yml", s.cal, true, true, false, false);
  CHECK(load_stereo_calibration({dir / "nosize.yml"}).image_width == 0);
  // R as a Rodrigues 3-vector, D as a plain sequence of 4, T as a plain sequence
  const std::string k = "!!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 100., 0., 63.5, 0., 100., 47.5, 0., 0., 1. ]\n";
  const StereoCalibration rv = parse_stereo_calibration(
      {{"rodrigues.yml", "%YAML:1.0\n---\nK1: " + k + "K2: " + k + "D1: [0, 0, 0, 0]\nD2: [0.1, 0, 0, 0]\nR: [0.02, -0.03, 0.015]\nT: [-0.1, 0, 0]\n"}});
  cv::Matx33d Rr;
  cv::Rodrigues(kRot, Rr);
  for (int i = 0; i < 9; ++i) CHECK(rv.R[size_t(i)] == doctest::Approx(Rr.val[i]).epsilon(1e-12));
  CHECK(rv.D1.size() == 4);
  CHECK(rv.D2[0] == 0.1);
  CHECK(rv.T[0] == -0.1);
}

TEST_CASE("rectify: malformed calibration files are refused naming the file and the key") {
  const Scene s = make_scene(kRot);
  dvt::TempDir dir("dvanet_rectify");
  write_calibration(dir / "good.yml", s.cal, true, true);
  const std::string good = dvt::slurp(dir / "good.yml");
  auto parse = [](const std::string& name, const std::string& text) {
    return dvt::error_of([&] { parse_stereo_calibration({{name, text}}); });
  };
  // `good` with the block of `key` (up to the next top-level key) replaced by `block`.
  auto with = [&](const std::string& key, const std::string& block) {
    const size_t a = good.find("\n" + key + ":");
    REQUIRE(a != std::string::npos);
    size_t b = a + 1;
    while ((b = good.find('\n', b + 1)) != std::string::npos && b + 1 < good.size() && good[b + 1] == ' ') {
    }
    return good.substr(0, a + 1) + block + (b == std::string::npos ? "" : good.substr(b));
  };
  const std::string mat = "!!opencv-matrix\n   rows: %R\n   cols: %C\n   dt: d\n   data: [ %D ]";
  auto m = [&](int r, int c, const std::string& d) {
    std::string t = mat;
    t.replace(t.find("%R"), 2, std::to_string(r));
    t.replace(t.find("%C"), 2, std::to_string(c));
    t.replace(t.find("%D"), 2, d);
    return t;
  };
  CHECK(dvt::error_of([&] { parse_stereo_calibration({{"good.yml", good}}); }) == "(no InputError)");
  // missing keys, with the alias named
  CHECK(parse("a.yml", with("T", "")).find("a.yml: no key T") != std::string::npos);
  CHECK(parse("a.yml", with("K2", "")).find("a.yml: no key K2 (or M2)") != std::string::npos);
  CHECK(parse("a.yml", with("D1", "")).find("no key D1") != std::string::npos);
  // wrong sizes
  CHECK(parse("a.yml", with("K1", "K1: " + m(2, 3, "1, 0, 0, 0, 1, 0"))).find("a.yml: K1: must be a 3x3 matrix, got 2x3") != std::string::npos);
  CHECK(parse("a.yml", with("K1", "K1: " + m(3, 3, "1, 0, 0, 0, 1, 0, 0, 0"))).find("a.yml: K1: data holds 8 values for a 3x3 matrix") !=
        std::string::npos);
  CHECK(parse("a.yml", with("D2", "D2: " + m(1, 3, "0, 0, 0"))).find("a.yml: D2: must hold 4, 5, 8, 12 or 14") != std::string::npos);
  CHECK(parse("a.yml", with("T", "T: " + m(2, 1, "1, 0"))).find("a.yml: T: must be a 3-vector, got 2x1") != std::string::npos);
  CHECK(parse("a.yml", with("R", "R: " + m(2, 2, "1, 0, 0, 1"))).find("a.yml: R: must be a 3x3 rotation matrix") != std::string::npos);
  // a huge declared matrix is refused before anything is allocated
  CHECK(parse("a.yml", with("K1", "K1: " + m(100000, 100000, "1"))).find("a.yml: K1: unexpected matrix size 100000x100000") !=
        std::string::npos);
  CHECK(parse("a.yml", with("K1", "K1: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: \"3d\"\n   data: [ 1 ]"))
            .find("K1: expected a single-channel matrix") != std::string::npos);
  // non-finite values, bad values
  CHECK(parse("a.yml", with("K2", "K2: " + m(3, 3, "100., 0., .nan, 0., 100., 47.5, 0., 0., 1."))).find("a.yml: K2: non-finite value") !=
        std::string::npos);
  CHECK(parse("a.yml", with("T", "T: " + m(3, 1, "-.Inf, 0., 0."))).find("a.yml: T: non-finite value") != std::string::npos);
  CHECK(parse("a.yml", with("K1", "K1: " + m(3, 3, "100., 0., 63.5, 0., 100., 47.5, 0., 0., 2."))).find("a.yml: K1: must be a camera matrix") !=
        std::string::npos);
  CHECK(parse("a.yml", with("K1", "K1: " + m(3, 3, "-100., 0., 63.5, 0., 100., 47.5, 0., 0., 1."))).find("K1: the focal lengths") !=
        std::string::npos);
  CHECK(parse("a.yml", with("R", "R: " + m(3, 3, "2., 0., 0., 0., 2., 0., 0., 0., 2."))).find("a.yml: R: is not a rotation") != std::string::npos);
  CHECK(parse("a.yml", with("T", "T: " + m(3, 1, "0., 0., 0."))).find("a.yml: T: is zero") != std::string::npos);
  CHECK(parse("a.yml", with("K1", "K1: \"text\"")).find("a.yml: K1: expected a matrix") != std::string::npos);
  CHECK(parse("a.yml", with("image_width", "image_width: -5")).find("a.yml: image_width: expected a positive integer") != std::string::npos);
  CHECK(parse("a.yml", with("image_height", "")).find("image_width and image_height go together") != std::string::npos);
  // files OpenCV cannot parse, empty and binary files
  CHECK(parse("cut.yml", good.substr(0, good.size() / 2) + "\n  [[[").find("cut.yml:") == 0);
  CHECK(parse("x.xml", "<?xml version=\"1.0\"?>\n<opencv_storage>\n<K1 type_id=\"opencv-matrix\"><rows>3</rows>").find("x.xml:3: <K1> does not end") !=
        std::string::npos);
  CHECK(parse("y.xml", "<opencv_storage>\n<K1><rows>3</cols></K1></opencv_storage>").find("y.xml:2: </cols> closes <rows>") != std::string::npos);
  CHECK(parse("y.xml", "<opencv_storage><K1><a><b>1</b></a></K1></opencv_storage>").find("<b>: too deeply nested") != std::string::npos);
  CHECK(parse("y.xml", "<storage></storage>").find("the root element is <storage>") != std::string::npos);
  CHECK(parse("j.json", "{ \"K1\": 1 }").find("j.json:1: JSON FileStorage files are not supported") != std::string::npos);
  CHECK(parse("t.yml", "K1: !!opencv-matrix\n\trows: 3\n").find("t.yml:2: a tab in the indentation") != std::string::npos);
  CHECK(parse("t.yml", "K1: { rows: 3 }\n").find("t.yml:1: K1: flow maps") != std::string::npos);
  CHECK(parse("t.yml", "T: [1, 0, 0]\nT: [2, 0, 0]\n").find("t.yml:2: T: given twice") != std::string::npos);
  CHECK(parse("t.yml", "T: [1, 0,\n  0\n").find("t.yml:1: T: a sequence '[' that does not end") != std::string::npos);
  {
    std::string many;
    for (int i = 0; i < 5000; ++i) many += "k" + std::to_string(i) + ": 1\n";
    CHECK(parse("many.yml", many).find("many.yml:4097: more than 4096 keys") != std::string::npos);
  }
  CHECK(parse("t.yml", "T: [1, abc, 0]\n").find("t.yml: T: 'abc' is not a number") != std::string::npos);
  CHECK(parse("e.yml", "").find("e.yml: empty calibration file") != std::string::npos);
  CHECK(parse("b.yml", std::string("\x89PNG\r\n\x1a\n\0\0\0", 12)).find("b.yml: not a text file") != std::string::npos);
  CHECK(parse("big.yml", std::string(2 << 20, ' ') + "x").find("big.yml: 2097153 bytes, too large") != std::string::npos);
  // what fuzz_stereo_calib found in cv::FileStorage (fuzz/regressions/stereo_calib/, the reason for
  // io::parse_filestorage): its XML reader crashed on a tag cut off after '=', its YAML reader threw
  // std::length_error on an empty key and looped forever on a 51-byte file
  CHECK(parse("t.xml", "<?xml version=\"1.0\"?>\n<opencv_storage>\n<K1 type_id=").find("t.xml:3: the tag <K1 does not end") != std::string::npos);
  CHECK(parse("k.yml", "%YAML:1.0\n---\nD1: !!opencv-matrix\n   rows: 1\n   : 5\n").find("k.yml:5: expected 'key: value'") != std::string::npos);
  CHECK(parse("h.yml", std::string("%YAML:1.rtavix\n   rows:-avix\nws:-1\n   c\xff" "2222222296\n")).find("h.yml:2: expected 'key: value'") !=
        std::string::npos);
  CHECK(parse("list.yml", "%YAML:1.0\n---\n- 1\n- 2\n").find("list.yml:3: block sequences") != std::string::npos);
  // two files: a key given twice with different values; K1 and M1 in one file
  write_calibration(dir / "other.yml", make_scene(cv::Vec3d(0, 0, 0.01)).cal, false, true, false, false);
  const std::string e = dvt::error_of([&] { load_stereo_calibration({dir / "good.yml", dir / "other.yml"}); });
  CHECK(e.find("other.yml: R: differs from its value in " + (dir / "good.yml")) != std::string::npos);
  CHECK(parse("a.yml", good + "M1: " + m(3, 3, "1., 0., 0., 0., 1., 0., 0., 0., 1.") + "\n").find("a.yml: K1: given twice (as K1 and M1)") !=
        std::string::npos);
  // missing file, a directory
  CHECK(dvt::error_of([&] { load_stereo_calibration({dir / "none.yml"}); }).find("none.yml: cannot open calibration file") != std::string::npos);
  CHECK(dvt::error_of([&] { load_stereo_calibration({dir.path.string()}); }).find(dir.path.string() + ": ") != std::string::npos);
  CHECK(dvt::error_of([&] { load_stereo_calibration({}); }).find("no calibration file") != std::string::npos);
}

TEST_CASE("rectify: the Rectifier refuses other image sizes, vertical and reversed rigs") {
  const Scene s = make_scene(kRot);
  CHECK(dvt::error_of([&] { Rectifier(s.cal, 2 * kW, kH); }).find("the calibration is for 128x96 images") != std::string::npos);
  StereoCalibration v = s.cal;
  v.T = {0, -0.1, 0};
  CHECK(dvt::error_of([&] { Rectifier(v, kW, kH); }).find("vertical rig") != std::string::npos);
  StereoCalibration rev = s.cal;
  rev.T = {0.1, 0, 0};
  CHECK(dvt::error_of([&] { Rectifier(rev, kW, kH); }).find("the right camera is to the left") != std::string::npos);
  const Rectifier r(s.cal, kW, kH);
  ImageRGB8 a, b;
  const ImageRGB8 small = dvt::textured(64, 64, 0);
  CHECK(dvt::error_of([&] { r.rectify(small, s.r, &a, &b); }).find("the left view is 64x64, the rectifier was made for 128x96") !=
        std::string::npos);
}

TEST_CASE("dvanet_cl --rectify: rectified views, disparity and metric depth of the plane in the rectified left frame") {
  const Scene s = make_scene(kRot);
  dvt::TempDir dir("dvanet_rectify_cli");
  write_calibration(dir / "calib.yml", s.cal, true, true);
  write_calibration(dir / "intrinsics.yml", s.cal, true, false, true, false);
  write_calibration(dir / "extrinsics.yml", s.cal, false, true, false, true);
  dvt::write_bytes(dir / "left.png", io::encode_rgb_png(s.l));
  dvt::write_bytes(dir / "right.png", io::encode_rgb_png(s.r));
  const std::vector<std::string> base = {"-w", bundled(), "-d", dvt::test_device_arg(), "--maxdisp", "64"};
  auto args = [&](const std::string& out, std::vector<std::string> more) {
    std::vector<std::string> a = base;
    a.insert(a.end(), {"-o", out});
    a.insert(a.end(), more.begin(), more.end());
    return a;
  };
  const std::string out = dir / "out";
  const auto r = dvt::run_process(DVANET_CLI_PATH, args(out, {"--rectify", dir / "calib.yml", "--ply", dir / "left.png", dir / "right.png"}),
                                  dir.path.string());
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  std::vector<std::string> files;
  for (const auto& e : fs::directory_iterator(out)) files.push_back(e.path().filename().string());
  std::sort(files.begin(), files.end());
  CHECK(files == std::vector<std::string>{"left.ply", "left_depth.pfm", "left_depthnorm.pfm", "left_disp.pfm", "left_disp.png",
                                          "left_disp_color.png", "left_rect_left.png", "left_rect_right.png"});
  // the rectified views are the library's
  const Rectifier rect(s.cal, kW, kH);
  ImageRGB8 l, rr;
  rect.rectify(s.l, s.r, &l, &rr);
  CHECK(io::load_image_rgb8(out + "/left_rect_left.png").data == l.data);
  CHECK(io::load_image_rgb8(out + "/left_rect_right.png").data == rr.data);
  // disparity and depth against the plane, where the right view has a partner (x >= 32) and away
  // from the bottom and top rows
  const auto disp = io::read_pfm(out + "/left_disp.pfm"), depth = io::read_pfm(out + "/left_depth.pfm");
  REQUIRE(disp.data.size() == size_t(kW) * kH);
  REQUIRE(depth.data.size() == size_t(kW) * kH);
  std::vector<double> derr, zrel;
  double zmodel_bad = 0;
  for (int y = 8; y < kH - 8; ++y)
    for (int x = 32; x < kW - 4; ++x) {
      const size_t i = size_t(y) * kW + x;
      const double z = rect_depth(rect, x, y), d = rect.focal() * kB / z;
      derr.push_back(std::fabs(disp.data[i] - d));
      zrel.push_back(std::fabs(depth.data[i] - z) / z);
      // depth is f_rect * B / disparity exactly (doffs 0): the CLI's camera is the rectified one
      if (std::fabs(depth.data[i] - rect.focal() * rect.baseline() / disp.data[i]) > 1e-5 * z) ++zmodel_bad;
    }
  std::sort(derr.begin(), derr.end());
  std::sort(zrel.begin(), zrel.end());
  const double dmed = derr[derr.size() / 2], zmed = zrel[zrel.size() / 2], d90 = derr[derr.size() * 9 / 10];
  MESSAGE("disparity error vs the plane: median " << dmed << " px, 90th percentile " << d90 << " px; depth: median relative error "
                                                  << zmed);
  CHECK(zmodel_bad == 0);
  // 2026-12-18, Intel Xeon, bundled model (stage 3): median 0.125 px, 90th percentile 0.19 px,
  // depth median 0.55 %; the bars (4-5x) leave room for a retrained bundled model (the plane is
  // at about 23 px).
  CHECK(dmed < 0.5);
  CHECK(d90 < 1.0);
  CHECK(zmed < 0.025);
  // the PLY holds one point per finite depth
  size_t finite = 0;
  for (float z : depth.data) finite += std::isfinite(z) && z > 0;
  CHECK(io::read_ply(out + "/left.ply").points.size() == finite);

  // the split files (M1/M2 names) give the same rectified views
  const std::string out2 = dir / "out2";
  const auto r2 = dvt::run_process(
      DVANET_CLI_PATH, args(out2, {"-q", "--rectify", dir / "intrinsics.yml", "--rectify", dir / "extrinsics.yml", dir / "left.png", dir / "right.png"}),
      dir.path.string());
  REQUIRE(r2.rc == 0);
  CHECK(dvt::slurp(out2 + "/left_rect_right.png") == dvt::slurp(out + "/left_rect_right.png"));
  CHECK(dvt::slurp(out2 + "/left_disp.pfm") == dvt::slurp(out + "/left_disp.pfm"));

  // folder mode: the same pair rectified (one Rectifier per image size)
  fs::create_directories(dir.path / "L");
  fs::create_directories(dir.path / "R");
  fs::copy_file(dir / "left.png", dir.path / "L" / "p.png");
  fs::copy_file(dir / "right.png", dir.path / "R" / "p.png");
  const std::string out3 = dir / "out3";
  const auto r3 = dvt::run_process(
      DVANET_CLI_PATH, args(out3, {"-q", "--no-color", "--rectify", dir / "calib.yml", "--left-dir", dir / "L", "--right-dir", dir / "R"}),
      dir.path.string());
  INFO("stderr (folders): " << r3.err);
  REQUIRE(r3.rc == 0);
  CHECK(dvt::slurp(out3 + "/p_rect_left.png") == dvt::slurp(out + "/left_rect_left.png"));
  CHECK(dvt::slurp(out3 + "/p_depth.pfm") == dvt::slurp(out + "/left_depth.pfm"));
}

TEST_CASE("dvanet_cl --rectify: errors exit 2 with one line naming the file and key, and write nothing") {
  const Scene s = make_scene(kRot);
  dvt::TempDir dir("dvanet_rectify_cli");
  write_calibration(dir / "calib.yml", s.cal, true, true);
  write_calibration(dir / "intrinsics.yml", s.cal, true, false);
  dvt::write_bytes(dir / "left.png", io::encode_rgb_png(s.l));
  dvt::write_bytes(dir / "right.png", io::encode_rgb_png(s.r));
  dvt::write_bytes(dir / "wide.png", io::encode_rgb_png(dvt::textured(2 * kW, kH, 0)));
  dvt::write_file(dir / "garbage.yml", "K1: [1, 2\n  ]]] {{");
  struct Case {
    std::vector<std::string> args;
    std::string needle;
  } cases[] = {
      {{"--rectify", dir / "intrinsics.yml"}, "intrinsics.yml: no key R"},
      {{"--rectify", dir / "garbage.yml"}, "garbage.yml:2: text after the end of a sequence"},
      {{"--rectify", dir / "missing.yml"}, "missing.yml: cannot open calibration file"},
      {{"--rectify", dir / "calib.yml", "--calib", dir / "calib.yml"}, "--calib cannot be combined with --rectify"},
      {{"--rectify", dir / "calib.yml", "--focal", "100", "--baseline", "1"}, "--focal cannot be combined with --rectify"},
      {{"--rectify"}, "option --rectify needs a value"},
  };
  for (const auto& c : cases) {
    std::vector<std::string> a = {"-o", dir / "out"};
    a.insert(a.end(), c.args.begin(), c.args.end());
    if (c.args.size() > 1) a.insert(a.end(), {dir / "left.png", dir / "right.png"});
    const auto r = dvt::run_process(DVANET_CLI_PATH, a, dir.path.string());
    INFO("stderr: " << r.err);
    CHECK(r.rc == 2);
    CHECK(r.err.find(c.needle) != std::string::npos);
    CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
    CHECK(!fs::exists(dir / "out"));
  }
  // an image of another size than the calibration's: refused before the model loads
  const auto r = dvt::run_process(DVANET_CLI_PATH, {"-o", dir / "out", "--rectify", dir / "calib.yml", dir / "wide.png", dir / "wide.png"},
                                  dir.path.string());
  INFO("stderr: " << r.err);
  CHECK(r.rc == 2);
  CHECK(r.err.find("--rectify " + (dir / "calib.yml") + ": the calibration is for 128x96 images") != std::string::npos);
  CHECK(!fs::exists(dir / "out"));
}
