// Shared helpers of the doctest suite: test data paths, a shared OpenCL context, .npy loading and
// tolerance checks that print the first mismatch with its index.
#pragma once
#include <doctest/doctest.h>

#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <map>
#include <memory>
#include <random>
#include <sys/resource.h>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "io/npy.hpp"
#include "runtime/context.hpp"
#include "runtime/settings.hpp"

namespace dvanet::rt {
// The test suite's own OpenCL programs (tests/cl/*.cl, embedded into the test main library only).
const std::map<std::string, std::string>& test_program_sources();
}  // namespace dvanet::rt

namespace dvt {

// Path of a file under tests/data; fails the test with a hint when it is missing.
inline std::string data_path(const std::string& rel) {
  const std::string p = std::string(DVANET_TEST_DATA_DIR) + "/" + rel;
  std::ifstream f(p);
  if (!f) {
    FAIL("test data missing: " << p
                                << " (regenerate with `/usr/bin/python3 tools/reference/export_fixtures.py`"
                                   " or check out tests/data)");
  }
  return p;
}
inline bool data_exists(const std::string& rel) {
  std::ifstream f(std::string(DVANET_TEST_DATA_DIR) + "/" + rel);
  return bool(f);
}

// The device the tests run on: $DVANET_TEST_DEVICE is a flat device index ("0") or a
// case-insensitive substring of a platform name ("pocl", "intel", "oclgrind"); default 0. A name
// that matches no platform fails the test (never a silent fallback to another device), so a stage
// that expects a vendor proves it ran there; oclgrind's runs use "oclgrind", which only its own
// platform matches.
inline int test_device_index() {
  static int idx = -1;
  if (idx >= 0) return idx;
  const char* e = std::getenv("DVANET_TEST_DEVICE");
  const std::string want = e ? e : "";
  if (want.empty()) return idx = 0;
  if (want.find_first_not_of("0123456789") == std::string::npos) return idx = std::stoi(want);
  auto lower = [](std::string s) {
    for (auto& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
    return s;
  };
  // PoCL's platform is called "Portable Computing Language": "pocl" is accepted for it.
  const std::string w = lower(want) == "pocl" ? "portable computing language" : lower(want);
  std::string seen;
  for (const auto& d : dvanet::list_devices()) {
    if (lower(d.platform).find(w) != std::string::npos) return idx = d.index;
    seen += "\n  " + std::to_string(d.index) + ": " + d.platform + " / " + d.name;
  }
  FAIL("DVANET_TEST_DEVICE=" << want << " matches no OpenCL platform; devices:" << seen);
  return -1;
}
inline std::string test_device_arg() { return std::to_string(test_device_index()); }

// Kept for the callers written before test_device_index().
inline int test_device() { return test_device_index(); }

// The settings of the test contexts: the library's defaults with the DVANET_* overrides of the
// runner's environment (DVANET_CL_CACHE_DIR, CTest's DVANET_TUNING=off, oclgrind's
// DVANET_CL_DEFER_RELEASE=1); tests change them through the returned value or ScopedOps.
inline dvanet::rt::Settings settings() {
  dvanet::ModelOptions o;
  o.device = test_device_index();
  return dvanet::rt::settings_for(o);
}

// A context on the test device with `s`, which also knows the test suite's own programs.
inline std::unique_ptr<dvanet::rt::Context> make_context(const dvanet::rt::Settings& s = settings()) {
  auto c = std::make_unique<dvanet::rt::Context>(test_device_index(), s);
  c->add_programs(dvanet::rt::test_program_sources());
  return c;
}

// One OpenCL context per test process (make_context()).
inline dvanet::rt::Context& ctx() {
  static std::unique_ptr<dvanet::rt::Context> c;
  if (!c) c = make_context();
  return *c;
}

// Changes the op settings of a context for one scope (`edit` modifies a copy of the current ones)
// and restores the previous ones at its end, also when a REQUIRE fails.
class ScopedOps {
 public:
  template <class F>
  ScopedOps(dvanet::rt::Context& c, F&& edit) : c_(c), old_(c.settings().ops) {
    dvanet::rt::OpSettings o = old_;
    edit(o);
    c_.set_op_settings(o);
  }
  template <class F>
  explicit ScopedOps(F&& edit) : ScopedOps(ctx(), std::forward<F>(edit)) {}
  ~ScopedOps() { c_.set_op_settings(old_); }
  ScopedOps(const ScopedOps&) = delete;
  ScopedOps& operator=(const ScopedOps&) = delete;

 private:
  dvanet::rt::Context& c_;
  dvanet::rt::OpSettings old_;
};

// Peak resident set size of this process so far, in MiB (work done, not time: a parser that
// decodes what it should refuse shows up here).
inline long peak_rss_mb() {
  struct rusage ru;
  getrusage(RUSAGE_SELF, &ru);
  return ru.ru_maxrss / 1024;
}

inline std::vector<float> randn(size_t n, unsigned seed, float scale = 1.0f) {
  std::mt19937 g(seed);
  std::normal_distribution<float> dist(0.0f, scale);
  std::vector<float> v(n);
  for (auto& x : v) x = dist(g);
  return v;
}

struct CloseResult {
  bool ok = true;
  size_t bad = 0;
  double max_abs = 0, mean_abs = 0;
  std::string first;
};

// Checks |a - b| <= atol + rtol * |b| elementwise. NaN in either side is a mismatch (never "close"),
// unless both are NaN and nan_equal is set. Allows up to `max_bad_fraction` mismatching elements.
template <class A, class B>
CloseResult allclose(const std::vector<A>& a, const std::vector<B>& b, double atol, double rtol,
                     double max_bad_fraction = 0.0, bool nan_equal = false) {
  CloseResult r;
  if (a.size() != b.size()) {
    r.ok = false;
    r.first = "size mismatch: " + std::to_string(a.size()) + " vs " + std::to_string(b.size());
    return r;
  }
  double sum = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    const double x = double(a[i]), y = double(b[i]);
    const bool xn = std::isnan(x), yn = std::isnan(y);
    double d = std::fabs(x - y);
    bool good;
    if (xn || yn) {
      good = nan_equal && xn && yn;
      d = good ? 0 : INFINITY;
    } else {
      good = d <= atol + rtol * std::fabs(y);
    }
    if (!good) {
      if (r.bad == 0) {
        std::ostringstream s;
        s << "first mismatch at index " << i << ": got " << x << ", expected " << y << " (|diff| " << d
          << " > " << atol << " + " << rtol << "*|expected|)";
        r.first = s.str();
      }
      ++r.bad;
    }
    if (!std::isinf(d)) sum += d;
    if (d > r.max_abs) r.max_abs = d;
  }
  r.mean_abs = a.empty() ? 0 : sum / double(a.size());
  r.ok = double(r.bad) <= max_bad_fraction * double(a.size());
  return r;
}

#define DVT_CHECK_CLOSE(a, b, atol, rtol)                                                        \
  do {                                                                                           \
    auto _r = ::dvt::allclose((a), (b), (atol), (rtol));                                         \
    INFO("max |diff| " << _r.max_abs << ", mean " << _r.mean_abs << ", " << _r.bad << " bad; " \
                       << _r.first);                                                             \
    CHECK(_r.ok);                                                                                \
  } while (0)

// Index helpers for naive CPU references.
inline size_t idx3(int c, int y, int x, int H, int W) { return (size_t(c) * H + y) * W + x; }
inline size_t idx4(int c, int d, int y, int x, int D, int H, int W) { return ((size_t(c) * D + d) * H + y) * W + x; }

// Reads a key=value file (params.txt of an op fixture).
inline std::string param(const std::string& path, const std::string& key) {
  std::ifstream f(path);
  std::string line;
  while (std::getline(f, line)) {
    auto p = line.find('=');
    if (p != std::string::npos && line.substr(0, p) == key) return line.substr(p + 1);
  }
  FAIL("key '" << key << "' missing in " << path);
  return "";
}

}  // namespace dvt
