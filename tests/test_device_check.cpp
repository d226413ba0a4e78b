// bench/device_check (the GPU check bundle's program), run as a separate process on the test device:
// its parity figures on the official fixture are those of the same network run in this process on
// the fixture's PNG pair (its .npy inputs round-trip to the same bytes), a limit below the measured
// error fails with exit code 1, the benchmark counts the network's known multiply-accumulates, and
// bad input exits with 2 and one line naming the option or file.

#include <cmath>
#include <cstdlib>
#include <filesystem>

#include "dvanet/dvanet.hpp"
#include "io/image.hpp"
#include "io/npy.hpp"
#include "test_util.hpp"

#ifndef DVANET_DEVICE_CHECK_EXE
#error "DVANET_DEVICE_CHECK_EXE must name the built device_check (tests/CMakeLists.txt sets it)"
#endif

namespace fs = std::filesystem;

namespace {

dvt::ProcessResult check(const std::vector<std::string>& args, const fs::path& scratch) {
  std::vector<std::string> a = args;
  a.insert(a.end(), {"--device", dvt::test_device_arg()});
  return dvt::run_process(DVANET_DEVICE_CHECK_EXE, a, scratch.string());
}

// The number after "KEY": in a one-line JSON object (the first occurrence); NaN when absent.
double jnum(const std::string& json, const std::string& key) {
  const auto p = json.find("\"" + key + "\":");
  if (p == std::string::npos) return std::nan("");
  return std::strtod(json.c_str() + p + key.size() + 3, nullptr);
}
bool jtrue(const std::string& json, const std::string& key) {
  return json.find("\"" + key + "\":true") != std::string::npos;
}
int lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

}  // namespace

TEST_CASE("device_check parity: the official fixture's .npy inputs give the PNG pair's disparity, against float64") {
  dvt::TempDir t("dvanet_test_device_check");
  const std::string dir = fs::path(dvt::data_path("e2e/official/case.txt")).parent_path().string();
  const auto r = check({"parity", "--dir", dir, "--json", (t.path / "p.json").string()}, t.path);
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  const std::string j = dvt::slurp((t.path / "p.json").string());
  CHECK(lines(j) == 1);
  CHECK(dvt::files_in(t.path).size() == 1);  // the JSON, renamed into place: no temporary left
  CHECK(jtrue(j, "pass"));
  CHECK(jnum(j, "maxdisp") == 64);
  CHECK(jnum(j, "non_finite") == 0);

  // The same network in this process on left.png / right.png, against disparity_fp64.npy.
  dvanet::ModelOptions o;
  o.device = dvt::test_device_index();
  o.weights = dir + "/weights.ckpt";
  o.maxdisp = 64;
  dvanet::Model m(o);
  const auto out = m.run(dvanet::io::load_image_rgb8(dir + "/left.png"), dvanet::io::load_image_rgb8(dir + "/right.png"));
  const auto want = dvanet::io::read_npy(dir + "/disparity_fp64.npy");
  REQUIRE(out.disparity.size() == want.data.size());
  double sum = 0, mx = 0;
  for (size_t i = 0; i < want.data.size(); ++i) {
    const double e = std::fabs(double(out.disparity[i]) - want.data[i]);
    sum += e;
    mx = std::max(mx, e);
  }
  const double mean = sum / double(want.data.size());
  MESSAGE("device_check: mean " << jnum(j, "mean_abs") << " max " << jnum(j, "max_abs") << "; in process: mean "
                                << mean << " max " << mx);
  // Same device, same bytes, deterministic kernels: the same figures up to the JSON's 9 digits
  // (|a - b| <= 1e-8 * |b|; measured identical).
  CHECK(std::fabs(jnum(j, "mean_abs") - mean) <= 1e-8 * mean);
  CHECK(std::fabs(jnum(j, "max_abs") - mx) <= 1e-8 * mx);
  // And within the issue-3 limits and test_network's bars for this case (measured 6.62e-4 / 0.0228 px).
  CHECK(mean <= 1.3e-3);
  CHECK(mx <= 0.046);

  // A limit below the measured error: exit code 1, "pass":false, still a complete JSON.
  const auto tight = check({"parity", "--dir", dir, "--max-limit", "0.001"}, t.path);
  CHECK(tight.rc == 1);
  CHECK(tight.out.find("\"pass\":false") != std::string::npos);
  CHECK(jnum(tight.out, "max_limit") == 0.001);
}

TEST_CASE("device_check bench and list: the network's multiply-accumulates, memory, devices") {
  dvt::TempDir t("dvanet_test_device_check");
  const auto r = check({"bench", "--weights", dvt::data_path("../../models/dvanet_synth.safetensors"), "--size", "64x128",
                        "--maxdisp", "64", "--warmup", "0", "--reps", "2"},
                       t.path);
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  // MACs from the shapes (docs/design.md, "Cost"): 270.6 kMAC per input pixel + 521.7 kMAC per volume
  // cell, 64*128 pixels and 16*16*32 cells: 6.4906 GMAC; the library counts 6.48996 (the per-pixel and
  // per-cell constants are rounded): |a - b| <= 2e-4 * b.
  const double want = (270.6e3 * 64 * 128 + 521.7e3 * 16 * 16 * 32) * 1e-9;
  MESSAGE("gmac " << jnum(r.out, "gmac") << " (from the shapes " << want << "), median " << jnum(r.out, "median_ms")
                  << " ms, peak " << jnum(r.out, "peak_device_bytes") << " bytes");
  CHECK(std::fabs(jnum(r.out, "gmac") - want) <= 2e-4 * want);
  CHECK(jnum(r.out, "median_ms") > 0);
  CHECK(r.out.find("\"times_ms\":[") != std::string::npos);
  CHECK(jnum(r.out, "peak_device_bytes") >= jnum(r.out, "memory_needed_bytes"));
  CHECK(jnum(r.out, "memory_needed_bytes") > 0);

  const auto l = check({"list"}, t.path);
  REQUIRE(l.rc == 0);
  size_t n = 0;
  for (size_t p = 0; (p = l.out.find("\"index\":", p)) != std::string::npos; ++p) ++n;
  CHECK(n == dvanet::list_devices().size());
}

TEST_CASE("device_check self-test: every path of the self-test fixture, as dvanet::self_test") {
  dvt::TempDir t("dvanet_test_device_check");
  const auto r = check({"self-test", "--weights", dvt::data_path("../../models/dvanet_synth.safetensors")}, t.path);
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  CHECK(jtrue(r.out, "default_pass"));
  CHECK(jtrue(r.out, "all_ran_pass"));
  size_t n = 0;
  for (size_t p = 0; (p = r.out.find("\"is_default\":", p)) != std::string::npos; ++p) ++n;
  CHECK(n == 7);  // default, conv3d direct, Winograd F(2), F(4), conv3d CLBlast, conv2d CLBlast, fp16 storage
}

TEST_CASE("device_check bad input: exit code 2, one line naming the option or file") {
  dvt::TempDir t("dvanet_test_device_check");
  struct Case {
    std::vector<std::string> args;
    const char* names;
  } cases[] = {
      {{"parity", "--dir", "/nonexistent/official"}, "/nonexistent/official/input_left.npy"},
      {{"bench", "--weights", "w", "--size", "3x3"}, "--size height '3'"},
      {{"bench", "--size", "64x128"}, "--weights"},
      {{"bench", "--weights", "w", "--maxdisp", "100"}, "--maxdisp 100"},
      {{"parity", "--dir", "d", "--conv3d", "fast"}, "--conv3d 'fast'"},
      {{"frobnicate"}, "unknown command 'frobnicate'"},
      {{"list", "--json", "/nonexistent/dir/x.json"}, "--json /nonexistent/dir/x.json"},
  };
  for (const auto& c : cases) {
    const auto r = check(c.args, t.path);
    CAPTURE(c.names);
    CAPTURE(r.err);
    CHECK(r.rc == 2);
    CHECK(lines(r.err) == 1);
    CHECK(r.err.find(c.names) != std::string::npos);
  }
}
