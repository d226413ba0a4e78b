// Device faults through the public API and the CLI:
//   - device memory: a plan above CL_DEVICE_GLOBAL_MEM_SIZE or a buffer above
//     CL_DEVICE_MAX_MEM_ALLOC_SIZE is refused before any OpenCL call (so before the first kernel),
//     with the numbers; the real PoCL limits and capped ones (Settings::mem_limit_*, see
//     runtime/settings.hpp) are both tested;
//   - a kernel build failure is a BuildError carrying the compiler's log;
//   - a failing OpenCL call anywhere in Model::run (fault injection at the n-th check() call:
//     enqueues, kernel arguments, transfers, clFinish, program loads) is a ClError whose message
//     names the layer or stage; the Model stays usable and then gives bit-identical results;
//   - the CLI with DVANET_FAULT_INJECT exits 3 with the layer in its message and writes no file.
// The skipped case "fault sweep" (run it with --no-skip) injects a fault at every check() call of a run and prints each
// distinct (call, where) pair (used to review the `where` strings the ops pass).
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "dvanet/dvanet.hpp"
#include "model/model_access.hpp"
#include "runtime/context.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace dvanet;

namespace {

constexpr int kMaxdisp = 64;
constexpr int kSize = 64;

using dvt::textured;  // a pair: textured(w, h, 0) and its right view at disparity 5, textured(w, h, 5)

int test_device() { return dvt::test_device_index(); }
ModelOptions options(int maxdisp = kMaxdisp) { return {test_device(), dvt::data_path("e2e/official/weights.ckpt"), maxdisp, false}; }

// The test settings with the device's memory capped (Settings::mem_limit_*).
rt::Settings capped(uint64_t global, uint64_t max_alloc = 0) {
  rt::Settings s = dvt::settings();
  s.mem_limit_global = global;
  s.mem_limit_alloc = max_alloc;
  return s;
}

bool has(const std::string& s, const std::string& needle) { return s.find(needle) != std::string::npos; }

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

// What a ClError's `where` must contain for each kind of call: the layer (weights name), the op of a
// weightless layer, the stage, or the tensor transferred.
const char* const kLayerTokens[] = {
    "feature_extraction.", "volume_agg.", "dres_att_dis.", "classif_att_dis.", "dres0.", "dres1.", "classif0.",
    "diff_volume", "channel_attention", "depth_regression", "C_tda", "regression",
};
bool names_a_layer(const std::string& where) {
  for (const char* t : kLayerTokens)
    if (has(where, t)) return true;
  return false;
}
const char* const kStageTokens[] = {"feature extraction", "volume", "aggregation", "regression", "outputs"};
bool names_a_stage(const std::string& where) {
  for (const char* t : kStageTokens)
    if (where.rfind(t, 0) == 0) return true;
  return false;
}

// The shared model, its reference outputs and the number of check() calls of a steady-state run.
struct Shared {
  std::unique_ptr<Model> model;
  ImageRGB8 left, right;
  Outputs ref;
  long run_checks = 0;
  Shared() {
    left = textured(kSize, kSize, 0);
    right = textured(kSize, kSize, 5);
    model = std::make_unique<Model>(options());
    ref = model->run(left, right);  // builds or loads every program
    const long c0 = rt::checked_calls();
    const Outputs again = model->run(left, right);
    run_checks = rt::checked_calls() - c0;
    REQUIRE(same_bits(again.disparity, ref.disparity));
  }
};
Shared& shared() {
  static Shared s;
  return s;
}

// Runs the shared model with a fault at the n-th check() call; returns the ClError.
bool fault_run(long n, std::string* call, std::string* where, std::string* what) {
  auto& s = shared();
  rt::set_fault_injection(n, CL_OUT_OF_RESOURCES);
  try {
    s.model->run(s.left, s.right);
  } catch (const ClError& e) {
    rt::set_fault_injection(0, CL_SUCCESS);
    *call = e.call();
    *where = e.where();
    *what = e.what();
    return e.status() == CL_OUT_OF_RESOURCES;
  }
  rt::set_fault_injection(0, CL_SUCCESS);
  return false;
}

using dvt::shell_quote;
using dvt::slurp;

// m.run(a, a) throws DeviceLimitError before any OpenCL call, its message holding every needle.
void check_refused(Model& m, const ImageRGB8& a, std::initializer_list<std::string> needles) {
  const long c0 = rt::checked_calls();
  try {
    m.run(a, a);
    FAIL("no exception");
  } catch (const DeviceLimitError& e) {
    const std::string msg = e.what();
    INFO(msg);
    CHECK(rt::checked_calls() == c0);  // not one OpenCL call, so no kernel
    for (const std::string& n : needles) CHECK_MESSAGE(has(msg, n), n);
  }
}

}  // namespace

// ================================================================ device memory

TEST_CASE("device memory: a plan above the device's global memory is refused before any OpenCL call") {
  // The real limits first: the smallest square pair (up to 8192) whose plan at maxdisp 1024 exceeds
  // the device; PoCL reports 21.5 GiB here and 4096 x 4096 needs about 40 GiB.
  {
    Model m(options(1024));
    const uint64_t global = m.device().global_mem;
    int side = 0;
    for (int s : {1024, 2048, 3072, 4096, 6144, 8192, 16384})
      if (m.memory_needed(s, s) > global) {
        side = s;
        break;
      }
    // 16384 x 16384 at maxdisp 1024 needs over 600 GiB: every device has a side that exceeds it.
    INFO("device global memory " << global << " bytes");
    REQUIRE(side != 0);
    check_refused(m, textured(side, side, 0),
                  {"a " + std::to_string(side) + "x" + std::to_string(side) + " pair at maxdisp 1024 needs ",
                   " MiB of device memory but ", "use a smaller --maxdisp or a smaller image"});
  }
  // A capped device: 96 MiB of global memory.
  Model m = ModelAccess::make(options(192), capped(uint64_t(96) << 20));
  CHECK(m.device().global_mem == uint64_t(96) << 20);
  REQUIRE(m.memory_needed(256, 256) > (uint64_t(96) << 20));
  check_refused(m, textured(256, 256, 0), {"a 256x256 pair at maxdisp 192 needs ", "has 96 MiB"});
  // The refusal leaves the model usable for a size that fits.
  REQUIRE(m.memory_needed(kSize, kSize) < (uint64_t(80) << 20));
  {
    const Outputs o = m.run(textured(kSize, kSize, 0), textured(kSize, kSize, 5));
    CHECK(o.disparity.size() == size_t(kSize) * kSize);
  }
}

TEST_CASE("device memory: a buffer above CL_DEVICE_MAX_MEM_ALLOC_SIZE is refused before any OpenCL call") {
  const rt::Settings cap = capped(uint64_t(16) << 30, uint64_t(4) << 20);
  Model m = ModelAccess::make(options(), cap);
  CHECK(m.device().max_alloc == uint64_t(4) << 20);
  // {32,256,256} feature maps: 8 MiB each
  check_refused(m, textured(256, 256, 0),
                {"a 256x256 pair at maxdisp 64 needs a ", "CL_DEVICE_MAX_MEM_ALLOC_SIZE is 4 MiB", "buffer ('"});
  // Context::alloc itself names the buffer and both numbers.
  rt::Context ctx(test_device(), cap);
  try {
    ctx.alloc(size_t(5) << 20, "volume probe");
    FAIL("no exception");
  } catch (const DeviceLimitError& e) {
    CHECK(has(e.what(), "buffer 'volume probe' needs 5242880 bytes"));
    CHECK(has(e.what(), "CL_DEVICE_MAX_MEM_ALLOC_SIZE of 4194304 bytes"));
  }
}

// (The DVANET_DEVICE_MEM_LIMIT spellings, and garbage refused naming the variable, are checked with
// the other environment overrides in tests/test_runtime.cpp.)
TEST_CASE("device memory caps (Settings::mem_limit_*): global and max-alloc caps, limits only lowered") {
  const auto real = rt::Context(test_device(), dvt::settings()).limits();
  {
    rt::Context c(test_device(), capped(uint64_t(2) << 30, 65536));
    CHECK(c.limits().global_mem == std::min<uint64_t>(real.global_mem, uint64_t(2) << 30));
    CHECK(c.limits().max_alloc == 65536);
    CHECK(c.info().max_alloc == 65536);
  }
  {
    rt::Context c(test_device(), capped(999999999999999ull));  // above the device: unchanged
    CHECK(c.limits().global_mem == real.global_mem);
    CHECK(c.limits().max_alloc == real.max_alloc);
  }
  {
    rt::Context c(test_device(), capped(uint64_t(96) << 20));  // no max-alloc cap: the global one
    CHECK(c.limits().global_mem == std::min<uint64_t>(real.global_mem, uint64_t(96) << 20));
    CHECK(c.limits().max_alloc == std::min<uint64_t>(real.max_alloc, c.limits().global_mem));
  }
}

// ================================================================ build failures

TEST_CASE("a kernel build failure is a BuildError carrying the compiler's log; the context stays usable") {
  auto owned = dvt::make_context();
  rt::Context& ctx = *owned;
  try {
    ctx.kernel("runtime_test", "add_scaled", "-DBREAK_BUILD=1");
    FAIL("no exception");
  } catch (const BuildError& e) {
    const std::string msg = e.what();
    CHECK(has(e.log(), "BREAK_BUILD is set: this build fails on purpose"));  // the #error text, from the compiler
    CHECK(has(msg, "program 'runtime_test' with options '-DBREAK_BUILD=1'"));
    CHECK(has(msg, e.log()));
  }
  cl_kernel k = ctx.kernel("runtime_test", "add_scaled", "-DSCALE=2.0f");
  auto a = ctx.from_host({1, 2}, {2}, "a");
  auto b = ctx.from_host({3, 4}, {2}, "b");
  auto o = ctx.tensor({2}, "o");
  rt::set_args(k, "t", a, b, o, 2);
  ctx.launch(k, {2}, {}, "t");
  CHECK(ctx.to_host(o) == std::vector<float>{7, 10});
}

// ================================================================ faults in the middle of the network

TEST_CASE("a fault at any OpenCL call of a run is a ClError naming the layer; the model recovers bit-identically") {
  auto& s = shared();
  REQUIRE(s.run_checks > 100);
  // ~60 positions spread over the run, plus the first and the last calls.
  std::vector<long> at = {1, 2, s.run_checks - 1, s.run_checks};
  for (int i = 1; i < 60; ++i) at.push_back(1 + long(double(i) / 60.0 * double(s.run_checks - 1)));
  std::map<std::string, int> calls;
  for (long n : at) {
    std::string call, where, what;
    INFO("fault at check() call " << n << " of " << s.run_checks);
    REQUIRE(fault_run(n, &call, &where, &what));
    INFO(what);
    ++calls[call];
    CHECK(has(what, call + " failed with CL_OUT_OF_RESOURCES (-5) in "));
    CHECK(!where.empty());
    if (call == "clEnqueueNDRangeKernel" || call == "clSetKernelArg") {
      CHECK(names_a_layer(where));
    } else if (call == "clFinish") {
      CHECK(names_a_stage(where));
    } else if (call == "clEnqueueWriteBuffer" || call == "clEnqueueReadBuffer") {
      CHECK((has(where, "image") || has(where, "disparity") || has(where, "depth_norm") || names_a_layer(where)));
    } else {
      CHECK(names_a_layer(where));
    }
  }
  std::string summary;
  for (const auto& kv : calls) summary += kv.first + " x" + std::to_string(kv.second) + "  ";
  MESSAGE("faults injected at: " << summary);
  CHECK(calls.count("clEnqueueNDRangeKernel"));
  CHECK(calls.count("clSetKernelArg"));
  // After all those failures the same model gives the same bits.
  const Outputs o = s.model->run(s.left, s.right);
  CHECK(same_bits(o.disparity, s.ref.disparity));
  CHECK(same_bits(o.depth_norm, s.ref.depth_norm));
}

TEST_CASE("an error surfacing at clFinish mid-network names the stage and the kernels enqueued since the last sync") {
  auto& s = shared();
  // Find the check() calls that are clFinish of the aggregation stage (forward() syncs per stage).
  bool found = false;
  for (long n = s.run_checks; n > 0 && !found; n -= 1) {
    std::string call, where, what;
    REQUIRE(fault_run(n, &call, &where, &what));
    if (call != "clFinish" || where.rfind("aggregation", 0) != 0) continue;
    found = true;
    INFO(what);
    CHECK(has(what, "clFinish failed with CL_OUT_OF_RESOURCES (-5) in aggregation (after "));
    CHECK(has(what, " kernels since the last sync: from '"));
    CHECK(has(what, "volume_agg.0"));  // the first layer of the stage
    CHECK(has(what, "classif0."));     // and its last
  }
  CHECK(found);
  const Outputs o = s.model->run(s.left, s.right);
  CHECK(same_bits(o.disparity, s.ref.disparity));
}

TEST_CASE("faults during a Model's first run (program builds and loads) name the program or the layer") {
  // A fresh model builds every program (or loads it from the on-disk cache) during its first run.
  const ImageRGB8 l = textured(kSize, kSize, 0), r = textured(kSize, kSize, 5);
  long first_checks = 0;
  {
    Model m(options());
    const long c0 = rt::checked_calls();
    m.run(l, r);
    first_checks = rt::checked_calls() - c0;
  }
  REQUIRE(first_checks > shared().run_checks);
  for (int i = 1; i <= 6; ++i) {
    const long n = long(double(i) / 7.0 * double(first_checks));
    Model m(options());
    rt::set_fault_injection(n, CL_OUT_OF_RESOURCES);
    try {
      m.run(l, r);
      FAIL("no exception at " << n);
    } catch (const ClError& e) {
      const std::string where = e.where();
      INFO(e.what());
      CHECK(e.status() == CL_OUT_OF_RESOURCES);
      CHECK((names_a_layer(where) || has(where, "program '") || has(where, "kernel '") || names_a_stage(where) ||
             has(where, "image") || has(where, "workspace") || has(where, "scratch")));
    }
    rt::set_fault_injection(0, CL_SUCCESS);
    const Outputs o = m.run(l, r);  // the same Model, after the fault
    CHECK(same_bits(o.disparity, shared().ref.disparity));
  }
}

// A diagnostic, not a check: skipped (and reported as skipped) unless run with --no-skip.
TEST_CASE("fault sweep: every check() call of a run, the distinct (call, where) pairs" * doctest::skip()) {
  auto& s = shared();
  std::map<std::pair<std::string, std::string>, int> seen;
  for (long n = 1; n <= s.run_checks; ++n) {
    std::string call, where, what;
    REQUIRE(fault_run(n, &call, &where, &what));
    ++seen[{call, where}];
  }
  std::ostringstream out;
  for (const auto& kv : seen) out << kv.second << "\t" << kv.first.first << "\t" << kv.first.second << "\n";
  MESSAGE("distinct (call, where) over " << s.run_checks << " calls:\n" << out.str());
}

// ================================================================ the CLI

#ifdef DVANET_CLI_PATH
TEST_CASE("dvanet_cl with DVANET_FAULT_INJECT: exit 3, the layer in the message, no output file") {
  auto& s = shared();
  const fs::path root = fs::temp_directory_path() / ("dvanet_test_faults_" + std::to_string(::getpid()));
  fs::remove_all(root);
  fs::create_directories(root);
  cv::Mat lm(kSize, kSize, CV_8UC3, const_cast<uint8_t*>(s.left.data.data())), rm(kSize, kSize, CV_8UC3,
                                                                                   const_cast<uint8_t*>(s.right.data.data()));
  cv::Mat lb, rb;
  cv::cvtColor(lm, lb, cv::COLOR_RGB2BGR);
  cv::cvtColor(rm, rb, cv::COLOR_RGB2BGR);
  REQUIRE(cv::imwrite((root / "l.png").string(), lb));
  REQUIRE(cv::imwrite((root / "r.png").string(), rb));
  // check() calls of a CLI process: the model's construction, then its first run with the
  // programs in the on-disk cache (as a second Model in this process sees them).
  long model_checks = 0, run_checks = 0;
  {
    const long c0 = rt::checked_calls();
    Model m(options());
    const long c1 = rt::checked_calls();
    m.run(s.left, s.right);
    model_checks = c1 - c0;
    run_checks = rt::checked_calls() - c1;
  }
  // weights upload, early / middle / late in the run
  for (long n : {model_checks / 2, model_checks + run_checks / 5, model_checks + run_checks / 2,
                 model_checks + run_checks * 9 / 10}) {
    const fs::path o = root / ("out_" + std::to_string(n));
    const std::string cmd =
        "DVANET_FAULT_INJECT=" + std::to_string(n) + ":CL_OUT_OF_RESOURCES " + shell_quote(DVANET_CLI_PATH) +
        " --weights " + shell_quote(dvt::data_path("e2e/official/weights.ckpt")) + " --maxdisp " +
        std::to_string(kMaxdisp) + " -o " + shell_quote(o.string()) + " --ply --focal 80 --baseline 0.3 " +
        shell_quote((root / "l.png").string()) + " " + shell_quote((root / "r.png").string()) + " >" +
        shell_quote((root / "stdout").string()) + " 2>" + shell_quote((root / "stderr").string()) + " </dev/null";
    const int st = std::system(cmd.c_str());
    const int rc = WIFEXITED(st) ? WEXITSTATUS(st) : 128;
    const std::string err = slurp(root / "stderr");
    INFO("fault at " << n << " (model " << model_checks << ", run " << run_checks << "): " << err);
    CHECK(rc == 3);
    CHECK(has(err, "failed with CL_OUT_OF_RESOURCES (-5) in "));
    std::vector<std::string> files;
    std::error_code ec;
    if (fs::exists(o, ec))
      for (const auto& e : fs::directory_iterator(o)) files.push_back(e.path().filename().string());
    CHECK(files.empty());
  }
  fs::remove_all(root);
}
#endif
