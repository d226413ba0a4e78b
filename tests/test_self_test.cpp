// The device self-test (issue 19): dvanet::self_test() on the test device, its fixture file against
// the bundled fixture of tests/data/bundled/ (same crop, same float64 answer), the fixture parsed as
// hostile input, the failure path through the test-only perturbation hook, and dvanet_cl --self-test's
// lines and exit codes (a fixture whose answer is shifted by 1e-3 px must fail it).
#include <filesystem>

#include "io/image.hpp"
#include "io/npy.hpp"
#include "io/outputs.hpp"
#include "model/self_test.hpp"
#include "test_util.hpp"

#ifndef DVANET_CLI_PATH
#error "DVANET_CLI_PATH must name the built dvanet_cl (tests/CMakeLists.txt sets it)"
#endif

namespace fs = std::filesystem;

namespace {

const std::string kModel = std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.safetensors";
const std::string kFixture = std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.selftest.bin";

dvanet::selftest::Fixture load_fixture() {
  return dvanet::selftest::parse_fixture(dvanet::io::read_file_bytes(kFixture), kFixture);
}

dvanet::SelfTestOptions options() {
  dvanet::SelfTestOptions o;
  o.device = dvt::test_device_index();
  o.weights = kModel;
  return o;
}

}  // namespace

TEST_CASE("the self-test fixture holds the bundled crop_128x96 pair and its float64 answer, for the bundled model") {
  const auto f = load_fixture();
  CHECK(f.width == 128);
  CHECK(f.height == 96);
  const auto left = dvanet::io::load_image_rgb8(dvt::data_path("bundled/crop_128x96/left.png"));
  const auto right = dvanet::io::load_image_rgb8(dvt::data_path("bundled/crop_128x96/right.png"));
  CHECK(f.left.data == left.data);
  CHECK(f.right.data == right.data);
  const auto d64 = dvanet::io::read_npy(dvt::data_path("bundled/crop_128x96/disparity_fp64.npy"));
  CHECK(f.disparity == d64.data);  // bit for bit: the same export
  CHECK(dvanet::selftest::fixture_path_for(kModel) == kFixture);
  CHECK(dvanet::selftest::encode_fixture(f) == dvanet::io::read_file_bytes(kFixture));
}

TEST_CASE("self-test fixture parsed as hostile input: every defect is an InputError naming the file") {
  const auto good = dvanet::io::read_file_bytes(kFixture);
  auto err = [](std::vector<uint8_t> b) {
    return dvt::error_of([&] { dvanet::selftest::parse_fixture(b, "FX.bin"); });
  };
  auto with = [&](size_t at, uint8_t v) {
    auto b = good;
    b[at] = v;
    return b;
  };
  CHECK(err({}).find("FX.bin: 0 bytes") != std::string::npos);
  CHECK(err(with(0, 'X')).find("no DVSELFT1 magic") != std::string::npos);
  CHECK(err(with(8, 2)).find("version 2") != std::string::npos);
  CHECK(err(with(14, 0x10)).find("outside 32..512") != std::string::npos);  // width 128 + 1 MiB
  CHECK(err(with(20, 65)).find("maxdisp 65") != std::string::npos);
  auto truncated = good;
  truncated.resize(good.size() - 100);
  CHECK(err(truncated).find("truncated") != std::string::npos);
  CHECK(err(with(good.size() / 2, uint8_t(good[good.size() / 2] ^ 1))).find("CRC-32 mismatch") != std::string::npos);
  // A fixture made for other weights: refused before anything runs.
  auto f = load_fixture();
  f.model_crc32 ^= 1;
  dvt::TempDir d("dvanet_selftest_fx");
  dvt::write_bytes(d / "other.bin", dvanet::selftest::encode_fixture(f));
  auto o = options();
  o.fixture = d / "other.bin";
  CHECK(dvt::error_of([&] { dvanet::self_test(o); }).find("was made for another weights file") != std::string::npos);
  o.fixture = d / "missing.bin";
  CHECK(dvt::error_of([&] { dvanet::self_test(o); }).find("missing.bin: cannot be read") != std::string::npos);
}

TEST_CASE("self_test(): every path the device supports passes; a path made wrong by the test hook fails") {
  const auto rep = dvanet::self_test(options());
  REQUIRE(rep.paths.size() == 7);
  CHECK(rep.paths[6].name == "fp16 storage");
  CHECK(rep.paths[0].is_default);
  CHECK(rep.default_pass);
  CHECK(rep.device.index == dvt::test_device_index());
  for (const auto& p : rep.paths) {
    MESSAGE(p.name << ": mean " << p.mean_abs << " (bar " << p.mean_bar << "), max " << p.max_abs << " (bar " << p.max_bar
                   << "), " << (p.ran ? (p.pass ? "PASS" : "FAIL") : "not supported") << " " << p.note);
    // Every path runs on PoCL and Intel's CPU runtime (the two CI devices); a device without one
    // reports it as not supported, never as a failure.
    CHECK((p.pass || (!p.ran && p.note.find("not supported") == 0)));
  }
  // The failure path: the hook shifts the default path's disparity by 1e-3 px (mean bar 9e-6), and
  // one pixel of the direct path by 2e-4 px (max bar 1.6e-4, mean stays within its bar).
  const auto bad = dvanet::selftest::run(options(), [](const std::string& path, std::vector<float>& d) {
    if (path == "default")
      for (float& v : d) v += 1e-3f;
    if (path == "conv3d direct") d[100] += 2e-4f;
  });
  CHECK_FALSE(bad.default_pass);
  CHECK_FALSE(bad.paths[0].pass);
  CHECK(bad.paths[0].mean_abs > 9e-4);
  CHECK_FALSE(bad.paths[1].pass);
  CHECK(bad.paths[1].mean_abs <= bad.paths[1].mean_bar);
  for (size_t i = 2; i < bad.paths.size(); ++i) CHECK(bad.paths[i].pass == rep.paths[i].pass);
}

TEST_CASE("dvanet_cl --self-test: one line per path, device and driver, exit 0; a wrong answer exits 3, no fixture 2") {
  dvt::TempDir d("dvanet_selftest_cli");
  const std::vector<std::string> base = {DVANET_CLI_PATH, "--self-test", "-d", dvt::test_device_arg()};
  REQUIRE(dvt::wait_exit(dvt::spawn(base, d / "ok.log")) == 0);
  const std::string ok = dvt::slurp(d / "ok.log");
  INFO(ok);
  CHECK(ok.find("default (conv3d auto, winograd F(2), conv2d auto)") != std::string::npos);
  for (const char* p : {"conv3d direct", "conv3d winograd F(4)", "conv3d clblast", "conv2d clblast", "fp16 storage"})
    CHECK(ok.find(p) != std::string::npos);
  CHECK(ok.find("driver ") != std::string::npos);
  CHECK(ok.find("self-test PASSED") != std::string::npos);

  // A copy of the model with a fixture next to it whose answer is 1e-3 px off: the default path fails.
  fs::copy_file(kModel, d / "m.safetensors");
  auto f = load_fixture();
  for (double& v : f.disparity) v += 1e-3;
  dvt::write_bytes(d / "m.selftest.bin", dvanet::selftest::encode_fixture(f));
  auto args = base;
  args.insert(args.end(), {"-w", d / "m.safetensors"});
  CHECK(dvt::wait_exit(dvt::spawn(args, d / "bad.log")) == 3);
  const std::string bad = dvt::slurp(d / "bad.log");
  CHECK(bad.find("FAIL") != std::string::npos);
  CHECK(bad.find("self-test FAILED") != std::string::npos);
  fs::remove(d / "m.selftest.bin");
  CHECK(dvt::wait_exit(dvt::spawn(args, d / "none.log")) == 2);
  CHECK(dvt::slurp(d / "none.log").find("m.selftest.bin: cannot be read") != std::string::npos);
}
