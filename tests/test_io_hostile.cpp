// Image and calibration inputs not covered by test_io.cpp / test_cli.cpp: hand-built PNGs of every
// sample type the loader converts (gray+alpha 8/16-bit, RGBA 16-bit, palette with transparency,
// 1-bit gray), zero declared sizes, BMP / PNM / PAM headers declaring huge sizes (refused before
// decoding), formats that must never reach OpenCV (the DICOM file fuzz_image found), a calib.txt
// whose derived doffs overflows (caught by fuzz_calib's invariant), and the library's own size
// checks on ImageRGB8 (refused before any OpenCL call).
#include <sys/resource.h>

#include <chrono>
#include <cstring>
#include <functional>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "io/calib.hpp"
#include "io/image.hpp"
#include "runtime/context.hpp"
#include "test_util.hpp"

using namespace dvanet;
using Bytes = std::vector<uint8_t>;

namespace {

using dvt::put_be32;

// zlib stream of `raw` in stored (uncompressed) deflate blocks.
Bytes zlib_stored(const Bytes& raw) {
  Bytes z = {0x78, 0x01};
  size_t off = 0;
  do {
    const size_t n = std::min<size_t>(65535, raw.size() - off);
    z.push_back(off + n == raw.size() ? 1 : 0);
    z.push_back(uint8_t(n));
    z.push_back(uint8_t(n >> 8));
    z.push_back(uint8_t(~n));
    z.push_back(uint8_t(~n >> 8));
    z.insert(z.end(), raw.begin() + long(off), raw.begin() + long(off + n));
    off += n;
  } while (off < raw.size());
  uint32_t a = 1, b = 0;
  for (uint8_t c : raw) {
    a = (a + c) % 65521;
    b = (b + a) % 65521;
  }
  put_be32(z, (b << 16) | a);
  return z;
}
// A PNG of `rows` (each row's bytes without the filter byte), colour type / bit depth as given.
Bytes make_png(uint32_t w, uint32_t h, int depth, int color, const std::vector<Bytes>& rows,
               const std::vector<std::pair<std::string, Bytes>>& extra = {}) {
  Bytes raw;
  for (const auto& r : rows) {
    raw.push_back(0);  // filter: none
    raw.insert(raw.end(), r.begin(), r.end());
  }
  return dvt::png_file(w, h, depth, color, zlib_stored(raw), extra);
}

using dvt::error_of;
using dvt::peak_rss_mb;

}  // namespace

TEST_CASE("PNG sample types: gray+alpha, 16-bit RGBA and gray+alpha, palette with tRNS, 1-bit gray") {
  // gray+alpha 8-bit: the gray is kept (R = G = B), the alpha dropped
  {
    const auto png = make_png(2, 1, 8, 4, {{10, 255, 200, 0}});
    const ImageRGB8 im = io::decode_image_rgb8(png, "ga8.png");
    REQUIRE(im.width == 2);
    REQUIRE(im.height == 1);
    CHECK(im.data == std::vector<uint8_t>{10, 10, 10, 200, 200, 200});
  }
  // gray+alpha 16-bit: round(v / 257)
  {
    const auto png = make_png(2, 1, 16, 4, {{0x01, 0x01, 0xff, 0xff, 0xff, 0xff, 0x00, 0x00}});  // 257, 65535
    const ImageRGB8 im = io::decode_image_rgb8(png, "ga16.png");
    CHECK(im.data == std::vector<uint8_t>{1, 1, 1, 255, 255, 255});
  }
  // RGBA 16-bit, big-endian samples: (257*3, 257*2, 257*1, alpha) -> (3, 2, 1); 1000 -> 4
  {
    const auto png = make_png(2, 1, 16, 6,
                              {{0x03, 0x03, 0x02, 0x02, 0x01, 0x01, 0x00, 0x00, 0x03, 0xe8, 0x00, 0x00, 0xff, 0xff, 0x80, 0x00}});
    const ImageRGB8 im = io::decode_image_rgb8(png, "rgba16.png");
    CHECK(im.data == std::vector<uint8_t>{3, 2, 1, 4, 0, 255});
  }
  // palette (colour type 3) with a transparency entry: the palette colours, no compositing
  {
    const auto png = make_png(3, 1, 8, 3, {{0, 1, 2}},
                              {{"PLTE", {255, 0, 0, 0, 255, 0, 7, 8, 9}}, {"tRNS", {0, 128}}});
    const ImageRGB8 im = io::decode_image_rgb8(png, "palette.png");
    CHECK(im.data == std::vector<uint8_t>{255, 0, 0, 0, 255, 0, 7, 8, 9});
  }
  // 1-bit gray: 0 -> 0, 1 -> 255
  {
    const auto png = make_png(8, 1, 1, 0, {{0xA5}});  // 1010 0101
    const ImageRGB8 im = io::decode_image_rgb8(png, "bits.png");
    REQUIRE(im.data.size() == 24);
    const uint8_t want[8] = {255, 0, 255, 0, 0, 255, 0, 255};
    for (int i = 0; i < 8; ++i) CHECK(im.data[size_t(i) * 3] == want[i]);
  }
  // the hand-built container itself is what the header pre-check expects
  io::ImageHeader h;
  REQUIRE(io::peek_image_header(make_png(5, 4, 16, 4, std::vector<Bytes>(4, Bytes(20, 0))), "m", &h));
  CHECK(h.channels == 4);  // OpenCV decodes gray+alpha as 4 channels: the memory check counts 4
  CHECK(h.bit_depth == 16);
  CHECK(h.decoded_bytes() == 5u * 4u * 4u * 2u);
}

TEST_CASE("zero declared sizes and mismatched data are refused naming the file") {
  for (auto wh : {std::pair<uint32_t, uint32_t>{0, 4}, {4, 0}, {0, 0}}) {
    const auto png = make_png(wh.first, wh.second, 8, 0, {});
    const std::string e = error_of([&] { io::decode_image_rgb8(png, "zero.png"); });
    INFO(e);
    CHECK(e.find("zero.png: corrupt PNG header: declared size " + std::to_string(wh.first) + "x" +
                 std::to_string(wh.second)) != std::string::npos);
  }
  // IHDR says 4 rows, the data holds 2: the pixels are missing, whatever the chunk structure says
  {
    const auto png = make_png(4, 4, 8, 0, {{1, 2, 3, 4}, {5, 6, 7, 8}});
    const std::string e = error_of([&] { io::decode_image_rgb8(png, "short.png"); });
    INFO(e);
    CHECK(e.rfind("short.png: ", 0) == 0);
  }
  // a JPEG SOF declaring height 0 (legal only with a DNL marker, which the loader does not support)
  {
    const Bytes j = {0xFF, 0xD8, 0xFF, 0xC0, 0x00, 0x11, 0x08, 0x00, 0x00, 0x00, 0x10, 0x03, 1, 0x22, 0,
                     2,    0x11, 1,    3,    0x11, 1,    0xFF, 0xDA, 0x00, 0x02, 0xFF, 0xD9};
    const std::string e = error_of([&] { io::decode_image_rgb8(j, "zero.jpg"); });
    INFO(e);
    CHECK(e.rfind("zero.jpg: ", 0) == 0);
  }
  // unsupported bit depth / colour type combinations
  CHECK(error_of([&] { io::decode_image_rgb8(make_png(1, 1, 3, 0, {{0}}), "d3.png"); }).find("bit depth 3") != std::string::npos);
  CHECK(error_of([&] { io::decode_image_rgb8(make_png(1, 1, 8, 5, {{0}}), "c5.png"); }).rfind("c5.png: ", 0) == 0);
}

TEST_CASE("BMP and PNM headers: huge declared sizes refused before decoding, naming the memory") {
  // PGM / PPM / PAM / BMP headers declaring 30000 x 30000 followed by 100 bytes: OpenCV's decoders
  // would allocate the whole image (0.9 to 5.4 GB) before finding the data missing.
  auto le = [](Bytes& v, uint32_t x, int n) {
    for (int i = 0; i < n; ++i) v.push_back(uint8_t(x >> (8 * i)));
  };
  auto bmp = [&](int32_t w, int32_t h, int bpp) {
    Bytes b = {'B', 'M'};
    le(b, 0, 4), le(b, 0, 4), le(b, 54, 4), le(b, 40, 4), le(b, uint32_t(w), 4), le(b, uint32_t(h), 4), le(b, 1, 2);
    le(b, uint32_t(bpp), 2);
    for (int i = 0; i < 6; ++i) le(b, 0, 4);
    return b;
  };
  auto text = [](const std::string& t) { return Bytes(t.begin(), t.end()); };
  struct Case {
    std::string name;
    Bytes file;
    std::string needle;
  };
  const std::vector<Case> cases = {
      {"huge.pgm", text("P5\n# a comment\n30000 30000\n255\n"), "declared size 30000x30000 (1 channel, 8-bit)"},
      {"huge.ppm", text("P6 30000 30000 65535\n"), "declared size 30000x30000 (3 channels, 16-bit)"},
      {"huge.pam", text("P7\nWIDTH 30000\nHEIGHT 30000\nDEPTH 4\nMAXVAL 255\nTUPLTYPE RGB_ALPHA\nENDHDR\n"),
       "declared size 30000x30000 (4 channels, 8-bit)"},
      {"huge.bmp", bmp(30000, -30000, 24), "declared size 30000x30000 (3 channels, 8-bit)"},
      {"huge.pbm", text("P4 100000 10\n"), "exceeds the limit of 16384 pixels a side"},
      {"zero.bmp", bmp(0, 10, 24), "corrupt BMP header: declared size 0x10"},
      {"neg.bmp", bmp(-4, 10, 24), "corrupt BMP header: declared size -4x10"},
      {"zero.pgm", text("P5 0 7 255\n"), "corrupt PNM header: declared size 0x7"},
      {"bad.pgm", text("P5 12 abc 255\n"), "corrupt PNM header: height 'abc' is not a number"},
      {"big.pgm", text("P2 99999999999 4 255\n"), "corrupt PNM header: width '99999999999' is not a number"},
      {"bad.pam", text("P7\nWIDTH 4\nHEIGHT 4\nDEPTH 9\nMAXVAL 255\nENDHDR\n"), "corrupt PAM header: depth 9"},
  };
  const long rss0 = peak_rss_mb();
  for (auto c : cases) {
    c.file.resize(c.file.size() + 100, 7);
    const std::string e = error_of([&] { io::decode_image_rgb8(c.file, c.name); });
    INFO(e);
    CHECK(e.rfind(c.name + ": ", 0) == 0);
    CHECK(e.find(c.needle) != std::string::npos);
  }
  CHECK(peak_rss_mb() - rss0 < 64);  // nothing was decoded at the declared sizes
  // small well-formed files of each still load
  const ImageRGB8 g = io::decode_image_rgb8(text("P2 2 1 255 10 250\n"), "ok.pgm");
  CHECK(g.data == std::vector<uint8_t>{10, 10, 10, 250, 250, 250});
  const ImageRGB8 p = io::decode_image_rgb8(text("P3\n1 1\n65535\n65535 0 257\n"), "ok.ppm");
  CHECK(p.data == std::vector<uint8_t>{255, 0, 1});
  Bytes okb = bmp(1, 1, 24);
  okb.insert(okb.end(), {30, 20, 10, 0});  // one BGR pixel, row padded to 4 bytes
  const ImageRGB8 b = io::decode_image_rgb8(okb, "ok.bmp");
  CHECK(b.data == std::vector<uint8_t>{10, 20, 30});
}

TEST_CASE("formats outside PNG, JPEG, BMP, PNM, TIFF and WebP never reach OpenCV") {
  // fuzz_image's finding: 134 bytes with "DICM" at offset 128 made OpenCV's DICOM decoder (GDCM)
  // fail an assertion and abort the process.
  Bytes dicm(17, 0xa9);
  dicm.resize(56, 0);
  dicm.resize(128, 0xa9);
  dicm.insert(dicm.end(), {'D', 'I', 'C', 'M', 0xd8, 0xda});
  REQUIRE(dicm.size() == 134);
  std::string e = error_of([&] { io::decode_image_rgb8(dicm, "scan.png"); });
  INFO(e);
  CHECK(e.find("scan.png: cannot decode: not a PNG, JPEG, BMP, PNM, TIFF or WebP file (first bytes a9 a9 a9") !=
        std::string::npos);
  // OpenEXR, Radiance HDR, OpenCV's float PFM, JPEG 2000, Sun raster: refused the same way
  for (const auto& magic : std::vector<Bytes>{{0x76, 0x2f, 0x31, 0x01, 2, 0, 0, 0},
                                               {'#', '?', 'R', 'A', 'D', 'I', 'A', 'N', 'C', 'E', '\n'},
                                               {'P', 'f', '\n', '1', ' ', '1', '\n', '-', '1', '\n', 0, 0, 0, 0},
                                               {0, 0, 0, 0x0c, 'j', 'P', ' ', ' ', 0x0d, 0x0a, 0x87, 0x0a},
                                               {0x59, 0xa6, 0x6a, 0x95, 0, 0, 0, 1, 0, 0, 0, 1}}) {
    Bytes f = magic;
    f.resize(256, 0);
    e = error_of([&] { io::decode_image_rgb8(f, "x.img"); });
    INFO(e);
    CHECK(e.find("x.img: cannot decode: not a PNG, JPEG, BMP, PNM, TIFF or WebP file") != std::string::npos);
  }
}

TEST_CASE("Model::run refuses bad ImageRGB8 sizes before any OpenCL call") {
  Model m({dvt::test_device_index(), dvt::data_path("e2e/official/weights.ckpt"), 64, false});
  auto img = [](int w, int h) {
    ImageRGB8 im;
    im.width = w;
    im.height = h;
    im.data.assign(size_t(std::max(w, 0)) * size_t(std::max(h, 0)) * 3, 100);
    return im;
  };
  const ImageRGB8 ok = img(64, 64);
  ImageRGB8 short_data = img(64, 64);
  short_data.data.resize(100);
  struct Case {
    ImageRGB8 l, r;
    std::string needle;
  };
  const std::vector<Case> cases = {
      {img(0, 0), img(0, 0), "left image is 0x0: images must be at least 32x32"},
      {img(1, 1), img(1, 1), "left image is 1x1: images must be at least 32x32"},
      {img(31, 64), img(31, 64), "at least 32x32"},
      {ok, img(64, 31), "right image is 64x31: images must be at least 32x32"},
      {img(-5, 64), img(-5, 64), "at least 32x32"},
      {img(16385, 32), img(16385, 32), "at most 16384 pixels a side"},
      {short_data, ok, "left image: 100 bytes for 64x64 RGB"},
      {ok, img(96, 64), "left image is 64x64 but right image is 96x64: the views must have the same size"},
  };
  for (const auto& c : cases) {
    const long c0 = rt::checked_calls();
    const std::string e = error_of([&] { m.run(c.l, c.r); });
    INFO(e);
    CHECK(e.find(c.needle) != std::string::npos);
    CHECK(rt::checked_calls() == c0);
  }
  CHECK(m.run(ok, ok).disparity.size() == 64u * 64u);  // still usable
}

TEST_CASE("calib.txt: a doffs derived from cam1 - cam0 that overflows is refused") {
  // found by review and confirmed by fuzz_calib's invariant (every accepted calibration is finite):
  // fuzz/regressions/calib/doffs_overflow.txt
  const std::string t = "cam0=[1 0 -1e308; 0 1 0; 0 0 1]\ncam1=[1 0 1e308; 0 1 0; 0 0 1]\nbaseline=1\n";
  const std::string e = error_of([&] { io::parse_calib(t, "calib.txt"); });
  CHECK(e.find("calib.txt: doffs = cam1 cx - cam0 cx is not finite") != std::string::npos);
  // an explicit doffs line is used as given, and a sane cam1 still gives cx1 - cx0
  CHECK(io::parse_calib(t + "doffs=3\n", "c").doffs == 3.0);
  CHECK(io::parse_calib("cam0=[5 0 10; 0 5 0; 0 0 1]\ncam1=[5 0 12.5; 0 5 0; 0 0 1]\nbaseline=1\n", "c").doffs == 2.5);
}
