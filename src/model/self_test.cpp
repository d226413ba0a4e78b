// dvanet::self_test(): the bundled model on a small fixture through every kernel path, each against
// the float64 answer of the PyTorch reference (issue 19). The fixture file is parsed as hostile input.
#include "model/self_test.hpp"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>

#include "weights/zip_reader.hpp"
#include "model/model_access.hpp"
#include "runtime/settings.hpp"

namespace dvanet::selftest {
namespace {

constexpr char kMagic[8] = {'D', 'V', 'S', 'E', 'L', 'F', 'T', '1'};
constexpr size_t kHeader = 8 + 6 * 4;

uint32_t get_u32(const std::vector<uint8_t>& b, size_t at) {
  return uint32_t(b[at]) | uint32_t(b[at + 1]) << 8 | uint32_t(b[at + 2]) << 16 | uint32_t(b[at + 3]) << 24;
}
void put_u32(std::vector<uint8_t>& b, uint32_t v) {
  for (int i = 0; i < 4; ++i) b.push_back(uint8_t(v >> (8 * i)));
}

// Limits of each path on the bundled model's fixture (the 128x96 crop, maxdisp 128), disparity
// against the float64 answer, at about twice the error measured on 2026-12-18 (PoCL 3.1, Intel
// Xeon, 2 cores; tests/test_self_test.cpp prints the figures). The default path's limits are
// those of tests/test_bundled.cpp for the same crop (measured there 4.47e-6 / 7.81e-5).
struct PathSpec {
  const char* name;
  bool is_default;
  void (*set)(rt::OpSettings&);
  Bar bar;
  Precision precision = Precision::FP32;  // FP16: this path runs with half storage (else the default's)
};
const PathSpec kPaths[] = {
    // Limits: twice the larger of PoCL's and Intel's measured mean / max (2026-12-18, stage-4 model).
    // measured mean / max: PoCL 4.28e-6 / 8.33e-5, Intel 4.27e-6 / 7.94e-5
    {"default", true, [](rt::OpSettings&) {}, {8.6e-6, 1.7e-4}},
    // PoCL 4.34e-6 / 8.14e-5, Intel 4.32e-6 / 7.94e-5
    {"conv3d direct", false, [](rt::OpSettings& o) { o.conv3d_path = Conv3dPath::Direct; }, {8.7e-6, 1.7e-4}},
    // PoCL 4.26e-6 / 7.94e-5, Intel 4.25e-6 / 7.94e-5
    {"conv3d winograd F(2), every 3x3x3 layer", false,
     [](rt::OpSettings& o) { o.conv3d_path = Conv3dPath::Winograd; o.winograd_m = 2; }, {8.6e-6, 1.6e-4}},
    // PoCL 4.39e-6 / 7.75e-5, Intel 4.55e-6 / 7.75e-5
    {"conv3d winograd F(4)", false, [](rt::OpSettings& o) { o.conv3d_path = Conv3dPath::Auto; o.winograd_m = 4; },
     {9.1e-6, 1.6e-4}},
    // PoCL 4.34e-6 / 8.14e-5, Intel 4.32e-6 / 7.94e-5 (bit-identical to direct on PoCL)
    {"conv3d clblast", false, [](rt::OpSettings& o) { o.conv3d_path = Conv3dPath::CLBlast; }, {8.7e-6, 1.7e-4}},
    // PoCL 4.27e-6 / 7.94e-5, Intel 4.29e-6 / 7.94e-5
    {"conv2d clblast", false, [](rt::OpSettings& o) { o.conv2d_path = Conv2dPath::CLBlast; }, {8.6e-6, 1.6e-4}},
    // fp16 storage of the volumes and 3D weights (README "Precision"), its default kernels:
    // PoCL 2.47e-4 / 1.40e-3, Intel 2.55e-4 / 1.40e-3
    {"fp16 storage", false, [](rt::OpSettings&) {}, {5.1e-4, 2.8e-3}, Precision::FP16},
};

}  // namespace

Bar default_bar() { return kPaths[0].bar; }

namespace {

std::string describe(const rt::OpSettings& o) {
  return std::string("conv3d ") + rt::to_string(o.conv3d_path) + ", winograd F(" + std::to_string(o.winograd_m) +
         "), conv2d " + rt::to_string(o.conv2d_path);
}

std::vector<uint8_t> read_all(const std::string& path, const char* what) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(std::string(what) + " " + path + ": cannot be read (no such file?)");
  f.seekg(0, std::ios::end);
  const std::streamoff n = f.tellg();
  if (n < 0 || n > (std::streamoff(64) << 20)) throw InputError(std::string(what) + " " + path + ": larger than 64 MiB");
  f.seekg(0);
  std::vector<uint8_t> b(static_cast<size_t>(n));
  if (n && !f.read(reinterpret_cast<char*>(b.data()), n)) throw InputError(std::string(what) + " " + path + ": read failed");
  return b;
}

}  // namespace

Fixture parse_fixture(const std::vector<uint8_t>& b, const std::string& name) {
  auto bad = [&](const std::string& why) -> InputError { return InputError("self-test fixture " + name + ": " + why); };
  if (b.size() < kHeader + 4) throw bad(std::to_string(b.size()) + " bytes, shorter than its header");
  if (std::memcmp(b.data(), kMagic, 8) != 0) throw bad("not a self-test fixture (no DVSELFT1 magic)");
  if (get_u32(b, 8) != 1) throw bad("version " + std::to_string(get_u32(b, 8)) + ", this library reads version 1");
  Fixture f;
  const uint32_t w = get_u32(b, 12), h = get_u32(b, 16), md = get_u32(b, 20);
  if (w < 32 || w > 512 || h < 32 || h > 512) throw bad("size " + std::to_string(w) + "x" + std::to_string(h) + " is outside 32..512");
  if (md == 0 || md % 64 || md > 1024) throw bad("maxdisp " + std::to_string(md) + " is not a multiple of 64 up to 1024");
  const size_t px = size_t(w) * h, want = kHeader + 6 * px + 8 * px + 4;
  if (b.size() != want) throw bad(std::to_string(b.size()) + " bytes, expected " + std::to_string(want) + " for " +
                                  std::to_string(w) + "x" + std::to_string(h) + " (truncated or padded)");
  const uint32_t crc = detail::crc32(b.data(), b.size() - 4);
  if (crc != get_u32(b, b.size() - 4)) throw bad("CRC-32 mismatch (damaged file)");
  f.width = int(w);
  f.height = int(h);
  f.maxdisp = int(md);
  f.model_bytes = get_u32(b, 24);
  f.model_crc32 = get_u32(b, 28);
  const uint8_t* p = b.data() + kHeader;
  f.left = {int(w), int(h), std::vector<uint8_t>(p, p + 3 * px)};
  f.right = {int(w), int(h), std::vector<uint8_t>(p + 3 * px, p + 6 * px)};
  f.disparity.resize(px);
  for (size_t i = 0; i < px; ++i) {
    uint64_t u = 0;
    for (int k = 7; k >= 0; --k) u = u << 8 | p[6 * px + 8 * i + size_t(k)];
    std::memcpy(&f.disparity[i], &u, 8);
    if (!std::isfinite(f.disparity[i])) throw bad("non-finite answer at pixel " + std::to_string(i));
  }
  return f;
}

std::vector<uint8_t> encode_fixture(const Fixture& f) {
  std::vector<uint8_t> b(kMagic, kMagic + 8);
  for (uint32_t v : {1u, uint32_t(f.width), uint32_t(f.height), uint32_t(f.maxdisp), f.model_bytes, f.model_crc32})
    put_u32(b, v);
  b.insert(b.end(), f.left.data.begin(), f.left.data.end());
  b.insert(b.end(), f.right.data.begin(), f.right.data.end());
  for (double d : f.disparity) {
    uint64_t u = 0;
    std::memcpy(&u, &d, 8);
    for (int k = 0; k < 8; ++k) b.push_back(uint8_t(u >> (8 * k)));
  }
  put_u32(b, detail::crc32(b.data(), b.size()));
  return b;
}

std::string fixture_path_for(const std::string& weights) {
  const size_t slash = weights.rfind('/'), dot = weights.rfind('.');
  const bool ext = dot != std::string::npos && (slash == std::string::npos || dot > slash);
  return (ext ? weights.substr(0, dot) : weights) + ".selftest.bin";
}

SelfTestReport run(const SelfTestOptions& opt, const Perturb& perturb) {
  SelfTestReport rep;
  rep.weights = opt.weights;
  if (rep.weights.empty())
    throw InputError("self-test: no weights file given (SelfTestOptions::weights: the bundled model's path; dvanet_cl "
                     "--self-test finds it itself)");
  rep.fixture = opt.fixture.empty() ? fixture_path_for(rep.weights) : opt.fixture;
  const Fixture fx = parse_fixture(read_all(rep.fixture, "self-test fixture"), rep.fixture);
  const std::vector<uint8_t> model_file = read_all(rep.weights, "weights file");
  if (model_file.size() != fx.model_bytes || detail::crc32(model_file.data(), model_file.size()) != fx.model_crc32)
    throw InputError("self-test fixture " + rep.fixture + " was made for another weights file than " + rep.weights +
                     " (size or CRC-32 differ; rerun tools/reference/export_bundled_fixture.py)");
  rep.width = fx.width;
  rep.height = fx.height;
  rep.maxdisp = fx.maxdisp;

  ModelOptions mo;
  mo.device = opt.device;
  mo.weights = rep.weights;
  mo.maxdisp = fx.maxdisp;
  const rt::Settings base = rt::settings_for(mo);  // the default path: the options and the DVANET_* overrides
  const auto devs = list_devices();
  if (opt.device < 0 || size_t(opt.device) >= devs.size())
    throw InputError("device index " + std::to_string(opt.device) + " is out of range (" + std::to_string(devs.size()) +
                     " devices; see --list-devices)");
  rep.device = devs[size_t(opt.device)];
  for (const auto& spec : kPaths) {
    SelfTestPath r;
    rt::Settings s = base;
    spec.set(s.ops);
    if (spec.precision == Precision::FP16) s.precision = Precision::FP16;
    r.name = spec.is_default ? std::string("default (") + describe(s.ops) + ")" : spec.name;
    r.is_default = spec.is_default;
    r.mean_bar = spec.bar.mean;
    r.max_bar = spec.bar.max;
    const auto t0 = std::chrono::steady_clock::now();
    try {
      Model m = ModelAccess::make(mo, s);
      Outputs out = m.run(fx.left, fx.right);
      r.ran = true;
      if (perturb) perturb(spec.name, out.disparity);
      bool finite = out.disparity.size() == fx.disparity.size();
      double sum = 0;
      for (size_t i = 0; finite && i < out.disparity.size(); ++i) {
        const double e = std::fabs(double(out.disparity[i]) - fx.disparity[i]);
        if (!std::isfinite(e)) finite = false;
        sum += e;
        r.max_abs = std::max(r.max_abs, e);
      }
      r.mean_abs = finite ? sum / double(out.disparity.size()) : NAN;
      if (!finite) r.note = "non-finite or missing values";
      r.pass = finite && r.mean_abs <= r.mean_bar && r.max_abs <= r.max_bar;
    } catch (const DeviceLimitError& e) {
      r.note = std::string("not supported on this device: ") + e.what();
    } catch (const std::bad_alloc&) {
      r.note = "out of host memory";
      r.ran = true;
    } catch (const Error& e) {
      r.note = e.what();
      r.ran = true;
    }
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (r.is_default) rep.default_pass = r.pass;
    rep.paths.push_back(std::move(r));
  }
  return rep;
}

}  // namespace dvanet::selftest

namespace dvanet {
SelfTestReport self_test(const SelfTestOptions& options) { return selftest::run(options, nullptr); }
}  // namespace dvanet
