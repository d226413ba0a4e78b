// File I/O of the CLI: PFM, 16-bit PNG, colour PNG, PLY, calib.txt, image loading and its limits,
// atomic writes.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include "io/calib.hpp"
#include "io/image.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"
#include "test_util.hpp"

using namespace dvanet;

namespace {

using dvt::error_of;
using dvt::TempDir;
using dvt::write_bytes;

float le_f32(const uint8_t* p) {
  uint32_t u = uint32_t(p[0]) | (uint32_t(p[1]) << 8) | (uint32_t(p[2]) << 16) | (uint32_t(p[3]) << 24);
  float f;
  std::memcpy(&f, &u, 4);
  return f;
}

// A PNG whose IHDR declares w x h (bit depth, colour type) with a tiny IDAT and IEND: a valid chunk
// structure whose pixel data is far too short.
std::vector<uint8_t> crafted_png(uint32_t w, uint32_t h, int depth, int color) {
  return dvt::png_file(w, h, depth, color, {0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01});
}

}  // namespace

TEST_CASE("PFM: Pf header, negative scale, rows stored bottom to top, roundtrip") {
  const int W = 3, H = 2;
  const std::vector<float> img = {0.f, 1.f, 2.f,   // top row
                                  3.f, 4.5f, -5.f};  // bottom row
  const auto b = io::encode_pfm(img, W, H);
  const std::string header = "Pf\n3 2\n-1.0\n";
  REQUIRE(b.size() == header.size() + 6 * 4);
  CHECK(std::string(b.begin(), b.begin() + long(header.size())) == header);
  const uint8_t* d = b.data() + header.size();
  // The first row stored is the image's bottom row.
  CHECK(le_f32(d + 0) == 3.f);
  CHECK(le_f32(d + 4) == 4.5f);
  CHECK(le_f32(d + 8) == -5.f);
  CHECK(le_f32(d + 12) == 0.f);
  CHECK(le_f32(d + 20) == 2.f);

  const auto p = io::decode_pfm(b, "mem");
  CHECK(p.width == W);
  CHECK(p.height == H);
  CHECK(p.channels == 1);
  CHECK(p.scale < 0);
  CHECK(p.data == img);

  // Through a file, with non-finite values kept bit-exact.
  TempDir t;
  std::vector<float> big(7 * 5);
  for (size_t i = 0; i < big.size(); ++i) big[i] = float(i) * 0.25f - 3.f;
  big[3] = std::numeric_limits<float>::infinity();
  big[11] = std::numeric_limits<float>::quiet_NaN();
  io::write_pfm(t / "a.pfm", big, 7, 5);
  CHECK(t.entries() == std::vector<std::string>{"a.pfm"});  // no temporary left
  const auto q = io::read_pfm(t / "a.pfm");
  REQUIRE(q.data.size() == big.size());
  CHECK(std::isinf(q.data[3]));
  CHECK(std::isnan(q.data[11]));
  for (size_t i = 0; i < big.size(); ++i)
    if (i != 11) CHECK(q.data[i] == big[i]);
}

TEST_CASE("PFM: big-endian (positive scale) and malformed files") {
  // 2x1, big-endian, 1.0 and -2.0
  std::string h = "Pf\n2 1\n1.0\n";
  std::vector<uint8_t> b(h.begin(), h.end());
  b.insert(b.end(), {0x3f, 0x80, 0x00, 0x00, 0xc0, 0x00, 0x00, 0x00});
  const auto p = io::decode_pfm(b, "be.pfm");
  CHECK(p.data == std::vector<float>{1.f, -2.f});
  CHECK(p.scale > 0);

  std::vector<uint8_t> shortb(b.begin(), b.end() - 1);
  CHECK(error_of([&] { io::decode_pfm(shortb, "short.pfm"); }).find("short.pfm: truncated PFM data") != std::string::npos);
  std::string bad = "P6\n2 1\n255\n";
  CHECK(error_of([&] { io::decode_pfm({bad.begin(), bad.end()}, "x.pfm"); }).find("not a PFM") != std::string::npos);
  std::string badw = "Pf\n-2 1\n-1\n";
  CHECK(error_of([&] { io::decode_pfm({badw.begin(), badw.end()}, "w.pfm"); }).find("width") != std::string::npos);
}

TEST_CASE("PNG16: round(256 d) clamped to [1, 65535], 0 only for non-finite d") {
  CHECK(io::disparity_to_u16(0.0f) == 1);
  CHECK(io::disparity_to_u16(-3.0f) == 1);
  CHECK(io::disparity_to_u16(1.0f) == 256);
  CHECK(io::disparity_to_u16(1.0f / 256) == 1);
  CHECK(io::disparity_to_u16(10.3f) == uint16_t(std::lround(10.3f * 256.0)));
  CHECK(io::disparity_to_u16(2.5f / 256) == 3);  // half away from zero
  CHECK(io::disparity_to_u16(255.99f) == 65533);
  CHECK(io::disparity_to_u16(256.0f) == 65535);
  CHECK(io::disparity_to_u16(1e9f) == 65535);
  CHECK(io::disparity_to_u16(std::numeric_limits<float>::quiet_NaN()) == 0);
  CHECK(io::disparity_to_u16(std::numeric_limits<float>::infinity()) == 0);
  CHECK(io::disparity_to_u16(-std::numeric_limits<float>::infinity()) == 0);

  const int W = 4, H = 3;
  std::vector<float> d(W * H);
  for (int i = 0; i < W * H; ++i) d[i] = float(i) * 7.37f;
  d[5] = NAN;
  const auto u = io::disparity_to_u16(d);
  TempDir t;
  io::write_file_atomic(t / "d.png", io::encode_png16(u, W, H));
  const cv::Mat m = cv::imread(t / "d.png", cv::IMREAD_UNCHANGED);
  REQUIRE(m.type() == CV_16UC1);
  REQUIRE(m.cols == W);
  REQUIRE(m.rows == H);
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x) CHECK(m.at<uint16_t>(y, x) == u[y * W + x]);
  CHECK(m.at<uint16_t>(1, 1) == 0);
  CHECK(m.at<uint16_t>(0, 1) == uint16_t(std::lround(7.37f * 256.0)));
}

TEST_CASE("colour PNG: 8-bit, 3 channels, turbo, black for invalid") {
  const int W = 16, H = 2;
  std::vector<float> d(W * H);
  for (int i = 0; i < W * H; ++i) d[i] = float(i % W);
  d[W + 3] = NAN;
  const auto png = io::encode_disparity_color_png(d, W, H);
  const cv::Mat m = cv::imdecode(png, cv::IMREAD_UNCHANGED);
  REQUIRE(m.type() == CV_8UC3);
  CHECK(m.cols == W);
  CHECK(m.rows == H);
  CHECK(m.at<cv::Vec3b>(1, 3) == cv::Vec3b(0, 0, 0));
  // turbo: the low end is dark blue-violet (B > R), the high end dark red (R > B)
  const cv::Vec3b lo = m.at<cv::Vec3b>(0, 0), hi = m.at<cv::Vec3b>(0, W - 1);
  CHECK(lo[0] > lo[2]);
  CHECK(hi[2] > hi[0]);
}

TEST_CASE("colour PNG: the turbo colour map's published values at known disparities") {
  // Disparities 0, 128, 255 (min 0, max 255: the gray level is the disparity) and 64, 191; the
  // expected colours are entries 0, 64, 128, 191 and 255 of the Turbo look-up table (Google's
  // published 256-entry table, which OpenCV's COLORMAP_TURBO uses), as RGB.
  const std::vector<float> d = {0.0f, 64.0f, 128.0f, 191.0f, 255.0f};
  const cv::Mat m = cv::imdecode(io::encode_disparity_color_png(d, 5, 1), cv::IMREAD_UNCHANGED);
  REQUIRE(m.type() == CV_8UC3);
  const int rgb[5][3] = {{48, 18, 59}, {40, 188, 235}, {164, 252, 60}, {251, 129, 34}, {122, 4, 3}};
  for (int i = 0; i < 5; ++i) {
    CAPTURE(i);
    const cv::Vec3b p = m.at<cv::Vec3b>(0, i);  // BGR
    CHECK(int(p[2]) == rgb[i][0]);
    CHECK(int(p[1]) == rgb[i][1]);
    CHECK(int(p[0]) == rgb[i][2]);
  }
  // the map is relative to the finite range: scaling and shifting the disparities changes nothing
  std::vector<float> d2;
  for (float v : d) d2.push_back(0.5f * v + 10.0f);
  CHECK(io::encode_disparity_color_png(d2, 5, 1) == io::encode_disparity_color_png(d, 5, 1));
}

TEST_CASE("metric depth and point cloud; PLY binary little-endian roundtrip") {
  const std::vector<float> disp = {10.f, 0.f, -2.f, NAN, 4.f, 30.f};
  const auto z = io::metric_depth(disp, 100.0, 0.5, 2.0);
  CHECK(z[0] == doctest::Approx(100.0 * 0.5 / 12.0));
  CHECK(z[1] == doctest::Approx(25.0));
  CHECK(std::isinf(z[2]));  // d + doffs = 0
  CHECK(std::isinf(z[3]));
  CHECK(z[4] == doctest::Approx(50.0 / 6.0));

  ImageRGB8 im;
  im.width = 3;
  im.height = 2;
  for (int i = 0; i < 6; ++i) im.data.insert(im.data.end(), {uint8_t(i), uint8_t(10 + i), uint8_t(200 + i)});
  const double cx = 1.0, cy = 0.5, f = 100.0;
  const auto pts = io::point_cloud(z, im, f, cx, cy);
  REQUIRE(pts.size() == 4);  // two invalid depths skipped
  CHECK(pts[0].z == doctest::Approx(z[0]));
  CHECK(pts[0].x == doctest::Approx((0 - cx) * z[0] / f));
  CHECK(pts[0].y == doctest::Approx((0 - cy) * z[0] / f));
  CHECK(pts[2].x == doctest::Approx((1 - cx) * z[4] / f));  // pixel (1, 1)
  CHECK(pts[2].y == doctest::Approx((1 - cy) * z[4] / f));
  CHECK(pts[2].r == 4);
  CHECK(pts[2].g == 14);
  CHECK(pts[2].b == 204);

  const auto bytes = io::encode_ply(pts);
  const std::string text(bytes.begin(), bytes.end());
  const size_t he = text.find("end_header\n");
  REQUIRE(he != std::string::npos);
  const std::string header = text.substr(0, he + 11);
  CHECK(header.rfind("ply\nformat binary_little_endian 1.0\n", 0) == 0);
  CHECK(header.find("element vertex 4\n") != std::string::npos);
  CHECK(header.find("property float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\n") !=
        std::string::npos);
  REQUIRE(bytes.size() == header.size() + 4 * 15);
  const uint8_t* v = bytes.data() + header.size();
  CHECK(le_f32(v + 0) == pts[0].x);
  CHECK(le_f32(v + 8) == pts[0].z);
  CHECK(v[12] == 0);
  CHECK(v[13] == 10);
  CHECK(v[14] == 200);

  const auto c = io::decode_ply(bytes, "mem.ply");
  CHECK(c.format == "binary_little_endian");
  REQUIRE(c.points.size() == pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    CHECK(c.points[i].x == pts[i].x);
    CHECK(c.points[i].y == pts[i].y);
    CHECK(c.points[i].z == pts[i].z);
    CHECK(c.points[i].b == pts[i].b);
  }
  std::vector<uint8_t> cut(bytes.begin(), bytes.end() - 3);
  CHECK(error_of([&] { io::decode_ply(cut, "cut.ply"); }).find("truncated PLY") != std::string::npos);
}

TEST_CASE("calib.txt: Middlebury format") {
  const std::string text =
      "cam0=[3979.911 0 1244.772; 0 3979.911 1019.507; 0 0 1]\n"
      "cam1=[3979.911 0 1369.115; 0 3979.911 1019.507; 0 0 1]\n"
      "doffs=124.343\n"
      "baseline=193.001\n"
      "width=2964\n"
      "height=1988\n"
      "ndisp=270\n"
      "isint=0\n"
      "vmin=23\n"
      "vmax=245\n"
      "dyavg=0\n"
      "dymax=0\n";
  const auto c = io::parse_calib(text, "calib.txt");
  CHECK(c.focal == doctest::Approx(3979.911));
  CHECK(c.cx == doctest::Approx(1244.772));
  CHECK(c.cy == doctest::Approx(1019.507));
  CHECK(c.doffs == doctest::Approx(124.343));
  CHECK(c.baseline == doctest::Approx(193.001));
  CHECK(c.width == 2964);
  CHECK(c.height == 1988);
  CHECK(c.ndisp == 270);
  CHECK(c.has_principal_point);

  // CRLF line ends, spaces, and doffs from cam1 - cam0 when absent
  const auto c2 = io::parse_calib("cam0 = [100 0 10; 0 100 20; 0 0 1]\r\ncam1=[100 0 13.5; 0 100 20; 0 0 1]\r\nbaseline = 0.25\r\n", "c2");
  CHECK(c2.doffs == doctest::Approx(3.5));
  CHECK(c2.baseline == doctest::Approx(0.25));

  // through a file
  TempDir t;
  write_bytes(t / "calib.txt", {text.begin(), text.end()});
  CHECK(io::read_calib(t / "calib.txt").ndisp == 270);
}

TEST_CASE("calib.txt: malformed files give a named error") {
  auto err = [](const std::string& text) { return error_of([&] { io::parse_calib(text, "bad_calib.txt"); }); };
  const std::string e1 = err("cam0=[3979.911 0 1244.772; 0 3979.911 1019.507]\nbaseline=193\n");
  CHECK(e1.find("bad_calib.txt:1: cam0") != std::string::npos);
  CHECK(e1.find("3x3") != std::string::npos);
  const std::string e2 = err("cam0=[1 0 2; 0 1 3; 0 0 1]\nbaseline=abc\n");
  CHECK(e2.find("bad_calib.txt:2: baseline") != std::string::npos);
  CHECK(e2.find("'abc' is not a number") != std::string::npos);
  CHECK(err("cam0=[1 0 2; 0 1 3; 0 0 1]\n").find("no baseline") != std::string::npos);
  CHECK(err("baseline=3\n").find("no cam0") != std::string::npos);
  CHECK(err("cam0=[1 0 2; 0 1 3; 0 0 1]\nbaseline=-1\n").find("baseline: must be positive") != std::string::npos);
  CHECK(err("cam0=[1 0 2; 0 1 3; 0 0 1]\nbaseline 3\n").find("bad_calib.txt:2") != std::string::npos);
  CHECK(err("cam0=1 0 2; 0 1 3; 0 0 1\nbaseline=3\n").find("cam0: must be a 3x3 matrix") != std::string::npos);
  CHECK(err("cam0=[1 0 2; 0 1 3; 0 0 1]\nbaseline=3\nwidth=12.5\n").find("width") != std::string::npos);
  CHECK(error_of([] { io::read_calib("/nonexistent/calib.txt"); }).find("/nonexistent/calib.txt") != std::string::npos);
}

TEST_CASE("images: gray, RGBA, 16-bit and BGR are converted to 8-bit RGB") {
  TempDir t;
  // BGR as OpenCV writes it -> RGB
  cv::Mat bgr(2, 3, CV_8UC3, cv::Scalar(10, 20, 30));
  bgr.at<cv::Vec3b>(1, 2) = cv::Vec3b(1, 2, 3);
  REQUIRE(cv::imwrite(t / "bgr.png", bgr));
  auto im = io::load_image_rgb8(t / "bgr.png");
  REQUIRE(im.width == 3);
  REQUIRE(im.height == 2);
  REQUIRE(im.data.size() == 18);
  CHECK(im.data[0] == 30);
  CHECK(im.data[1] == 20);
  CHECK(im.data[2] == 10);
  CHECK(im.data[15] == 3);
  CHECK(im.data[16] == 2);
  CHECK(im.data[17] == 1);

  // gray -> R = G = B
  cv::Mat g(3, 2, CV_8UC1);
  for (int i = 0; i < 6; ++i) g.data[i] = uint8_t(40 * i);
  REQUIRE(cv::imwrite(t / "gray.png", g));
  im = io::load_image_rgb8(t / "gray.png");
  REQUIRE(im.width == 2);
  REQUIRE(im.height == 3);
  for (int i = 0; i < 6; ++i)
    for (int c = 0; c < 3; ++c) CHECK(im.data[i * 3 + c] == 40 * i);

  // BGRA -> RGB, alpha dropped
  cv::Mat bgra(2, 2, CV_8UC4, cv::Scalar(5, 6, 7, 0));
  REQUIRE(cv::imwrite(t / "rgba.png", bgra));
  im = io::load_image_rgb8(t / "rgba.png");
  REQUIRE(im.data.size() == 12);
  CHECK(im.data[0] == 7);
  CHECK(im.data[1] == 6);
  CHECK(im.data[2] == 5);

  // 16-bit -> round(v / 257)
  cv::Mat g16(1, 5, CV_16UC1);
  const uint16_t vals[5] = {0, 257, 65535, 1000, 128};
  for (int i = 0; i < 5; ++i) g16.at<uint16_t>(0, i) = vals[i];
  REQUIRE(cv::imwrite(t / "g16.png", g16));
  im = io::load_image_rgb8(t / "g16.png");
  REQUIRE(im.width == 5);
  CHECK(im.data[0] == 0);
  CHECK(im.data[3] == 1);
  CHECK(im.data[6] == 255);
  CHECK(im.data[9] == 4);   // 1000 / 257 = 3.89
  CHECK(im.data[12] == 0);  // 128 / 257 = 0.498

  // 16-bit colour
  cv::Mat c16(1, 1, CV_16UC3, cv::Scalar(257 * 3, 257 * 2, 257 * 1));
  REQUIRE(cv::imwrite(t / "c16.png", c16));
  im = io::load_image_rgb8(t / "c16.png");
  CHECK(im.data == std::vector<uint8_t>{1, 2, 3});

  // a format without a header pre-check (BMP), and a gray JPEG
  REQUIRE(cv::imwrite(t / "x.bmp", bgr));
  im = io::load_image_rgb8(t / "x.bmp");
  CHECK(im.data[0] == 30);
  cv::Mat gj(16, 16, CV_8UC1, cv::Scalar(128));
  REQUIRE(cv::imwrite(t / "g.jpg", gj, {cv::IMWRITE_JPEG_QUALITY, 100}));
  im = io::load_image_rgb8(t / "g.jpg");
  REQUIRE(im.width == 16);
  CHECK(std::abs(int(im.data[0]) - 128) <= 1);
  CHECK(im.data[0] == im.data[2]);

  // a 1-pixel image loads (the library's 32x32 minimum is checked later)
  cv::Mat one(1, 1, CV_8UC3, cv::Scalar(1, 2, 3));
  REQUIRE(cv::imwrite(t / "one.png", one));
  im = io::load_image_rgb8(t / "one.png");
  CHECK(im.width == 1);
  CHECK(im.height == 1);
  CHECK(im.data == std::vector<uint8_t>{3, 2, 1});
}

TEST_CASE("images: missing, empty, truncated and undecodable files are refused naming the file") {
  TempDir t;
  CHECK(error_of([&] { io::load_image_rgb8(t / "nope.png"); }).find("nope.png: cannot open") != std::string::npos);
  CHECK(error_of([&] { io::load_image_rgb8(t.path.string()); }).find("is a directory") != std::string::npos);
  write_bytes(t / "empty.png", {});
  CHECK(error_of([&] { io::load_image_rgb8(t / "empty.png"); }).find("empty.png: empty file") != std::string::npos);

  cv::Mat noise(64, 64, CV_8UC3);
  cv::randu(noise, 0, 255);
  std::vector<uint8_t> png, jpg;
  REQUIRE(cv::imencode(".png", noise, png));
  REQUIRE(cv::imencode(".jpg", noise, jpg));
  for (size_t cut : {png.size() / 2, png.size() - 5, size_t(20), size_t(40)}) {
    write_bytes(t / "cut.png", {png.begin(), png.begin() + long(cut)});
    const std::string e = error_of([&] { io::load_image_rgb8(t / "cut.png"); });
    INFO(e);
    CHECK(e.find("cut.png: truncated PNG") != std::string::npos);
  }
  for (size_t cut : {jpg.size() / 2, jpg.size() - 2, size_t(10), size_t(3)}) {
    write_bytes(t / "cut.jpg", {jpg.begin(), jpg.begin() + long(cut)});
    const std::string e = error_of([&] { io::load_image_rgb8(t / "cut.jpg"); });
    INFO(e);
    CHECK(e.find("cut.jpg: truncated JPEG") != std::string::npos);
  }
  // intact copies load
  write_bytes(t / "ok.png", png);
  CHECK(io::load_image_rgb8(t / "ok.png").width == 64);
  write_bytes(t / "ok.jpg", jpg);
  CHECK(io::load_image_rgb8(t / "ok.jpg").width == 64);

  // corrupt pixel data in an intact chunk structure / garbage
  std::vector<uint8_t> bad = png;
  for (size_t i = 60; i < 200 && i < bad.size() - 20; ++i) bad[i] ^= 0x5a;
  write_bytes(t / "bad.png", bad);
  CHECK(error_of([&] { io::load_image_rgb8(t / "bad.png"); }).find("bad.png: corrupt PNG file: CRC mismatch in chunk IDAT") !=
        std::string::npos);
  write_bytes(t / "text.png", {'h', 'e', 'l', 'l', 'o'});
  CHECK(error_of([&] { io::load_image_rgb8(t / "text.png"); }).find("text.png: cannot decode") != std::string::npos);
}

TEST_CASE("images: huge declared dimensions are refused before decoding, naming the memory") {
  TempDir t;
  const long rss0 = dvt::peak_rss_mb();
  write_bytes(t / "huge.png", crafted_png(100000, 100000, 16, 6));
  std::string e = error_of([&] { io::load_image_rgb8(t / "huge.png"); });
  CHECK(e.find("huge.png: declared size 100000x100000") != std::string::npos);
  CHECK(e.find("16384") != std::string::npos);
  CHECK(e.find("74.5 GiB") != std::string::npos);  // 1e10 pixels x 4 channels x 2 bytes

  // under the per-side limit but over 1 GiB decoded: 16000 x 16000 RGBA 16-bit = 1.9 GiB
  write_bytes(t / "big.png", crafted_png(16000, 16000, 16, 6));
  e = error_of([&] { io::load_image_rgb8(t / "big.png"); });
  CHECK(e.find("would need 1.9 GiB to decode, above the limit of 1.0 GiB") != std::string::npos);

  // a JPEG SOF declaring 60000 x 60000
  std::vector<uint8_t> j = {0xFF, 0xD8, 0xFF, 0xC0, 0x00, 0x11, 0x08, 0xEA, 0x60, 0xEA, 0x60, 0x03,
                            1,    0x22, 0,    2,    0x11, 1,    3,    0x11, 1,    0xFF, 0xDA, 0x00, 0x02, 0xFF, 0xD9};
  write_bytes(t / "huge.jpg", j);
  e = error_of([&] { io::load_image_rgb8(t / "huge.jpg"); });
  CHECK(e.find("huge.jpg: declared size 60000x60000") != std::string::npos);
  // refused before decoding: no buffer of the declared sizes was ever allocated (the crafted
  // files themselves are a few hundred bytes)
  CHECK(dvt::peak_rss_mb() - rss0 < 64);

  // the header parser itself, and the CRC it checks
  const std::string nine = "123456789";
  CHECK(io::png_crc32(reinterpret_cast<const uint8_t*>(nine.data()), 9) == 0xCBF43926u);
  const auto tiny = crafted_png(1, 1, 8, 0);
  CHECK(io::png_crc32(&tiny[tiny.size() - 8], 4) == 0xAE426082u);  // IEND's CRC
  io::ImageHeader h;
  REQUIRE(io::peek_image_header(crafted_png(640, 480, 8, 2), "m", &h));
  CHECK(h.format == "PNG");
  CHECK(h.width == 640);
  CHECK(h.height == 480);
  CHECK(h.channels == 3);
  CHECK(h.decoded_bytes() == 640u * 480u * 3u);
  io::ImageLimits small;
  small.max_bytes = 100;
  CHECK(error_of([&] { io::check_image_limits(h, "m", small); }).find("900.0 KiB") != std::string::npos);
  CHECK_FALSE(io::peek_image_header({'B', 'M', 0, 0}, "m", &h));
}

TEST_CASE("side-by-side split") {
  ImageRGB8 p;
  p.width = 4;
  p.height = 1;
  p.data = {1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4};
  ImageRGB8 l, r;
  io::split_side_by_side(p, "pair.png", &l, &r);
  CHECK(l.width == 2);
  CHECK(r.width == 2);
  CHECK(l.data == std::vector<uint8_t>{1, 1, 1, 2, 2, 2});
  CHECK(r.data == std::vector<uint8_t>{3, 3, 3, 4, 4, 4});
  p.width = 3;
  p.data.resize(9);
  CHECK(error_of([&] { io::split_side_by_side(p, "pair.png", &l, &r); }).find("pair.png: side-by-side image has odd width 3") !=
        std::string::npos);
}

TEST_CASE("atomic writes: temporaries are removed, staged sets appear together or not at all") {
  TempDir t;
  io::write_file_atomic(t / "a.bin", {1, 2, 3});
  io::write_file_atomic(t / "a.bin", {4, 5});  // replaces
  CHECK(io::read_file_bytes(t / "a.bin") == std::vector<uint8_t>{4, 5});
  CHECK(t.entries() == std::vector<std::string>{"a.bin"});
  {
    io::StagedFiles s;
    s.add(t / "x.pfm", {1});
    s.add(t / "y.png", {2});
    CHECK(t.entries().size() == 3);  // two temporaries
    // not committed: the destructor removes them
  }
  CHECK(t.entries() == std::vector<std::string>{"a.bin"});
  {
    io::StagedFiles s;
    s.add(t / "x.pfm", {1});
    s.add(t / "y.png", {2});
    s.commit();
  }
  CHECK(t.entries() == std::vector<std::string>{"a.bin", "x.pfm", "y.png"});
  bool threw = false;
  try {
    io::write_file_atomic(t / "no_such_dir/z.bin", {1});
  } catch (const io::OutputError& e) {
    threw = true;
    CHECK(std::string(e.what()).find("no_such_dir/z.bin") != std::string::npos);
  }
  CHECK(threw);
}

TEST_CASE("bundled weights are looked for next to the executable, in the source tree and the prefix") {
  const auto c = io::bundled_weights_candidates("/opt/x/bin/dvanet_cl");
  REQUIRE(c.size() >= 3);
  CHECK(c[0] == "/opt/x/models/dvanet_synth.safetensors");
  CHECK(c[1] == "/opt/x/share/dvanet-cl/models/dvanet_synth.safetensors");
  CHECK(c.back().find("share/dvanet-cl/models/dvanet_synth.safetensors") != std::string::npos);
}

TEST_CASE("a moved install prefix finds its own bundled model before the source tree's") {
  // An install tree made here: PREFIX/bin/dvanet_cl and PREFIX/share/dvanet-cl/models/<model>; the
  // source tree's models/ also holds the model (the build machine), but the prefix's comes first.
  dvt::TempDir t("dvanet_prefix");
  const std::filesystem::path prefix = t.path / "moved" / "prefix";
  std::filesystem::create_directories(prefix / "bin");
  std::filesystem::create_directories(prefix / "share" / "dvanet-cl" / "models");
  const std::filesystem::path model = prefix / "share" / "dvanet-cl" / "models" / io::kBundledWeightsName;
  { std::ofstream(model.string()) << "x"; }
  const std::string exe = (prefix / "bin" / "dvanet_cl").string();
  CHECK(io::find_bundled_weights(exe) == model.lexically_normal().string());
  // Without it, the next candidate that exists (the source tree's models/, where this test runs).
  std::filesystem::remove(model);
  const std::string fallback = io::find_bundled_weights(exe);
  const std::filesystem::path source_tree = std::filesystem::path(DVANET_TEST_DATA_DIR).parent_path().parent_path();
  CHECK(fallback == (source_tree / "models" / io::kBundledWeightsName).string());
}
