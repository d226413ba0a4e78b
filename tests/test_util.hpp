// Shared helpers of the doctest suite: test data paths, a shared OpenCL context, .npy loading,
// tolerance checks that print the first mismatch with its index, temporary directories and file
// helpers, test images and hand-built PNG files. The CPU references of the ops are in
// reference_ops.hpp.
#pragma once
#include <doctest/doctest.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <random>
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>
#include <sstream>
#include <string>
#include <system_error>
#include <utility>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "io/image.hpp"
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
// A file of an op fixture: tests/data/ops/<name>/<file>.
inline std::string op_fixture(const std::string& name, const std::string& file) {
  return data_path("ops/" + name + "/" + file);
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

// Runs f when the doctest run ends, before main() returns (tests/doctest_main.cpp: no test process
// leaves an OpenCL context to the static destructors, which crash under oclgrind); the last
// registered runs first.
void at_run_end(std::function<void()> f);

// One OpenCL context per test process (make_context()), released at the end of the run.
inline dvanet::rt::Context& ctx() {
  static std::unique_ptr<dvanet::rt::Context> c;
  if (!c) {
    c = make_context();
    at_run_end([] { c.reset(); });
  }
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

// `v` rounded to IEEE half and back (what a tensor of the fp16 precision stores; rt::float_to_half).
inline std::vector<float> round_half(const std::vector<float>& v) {
  std::vector<float> r(v.size());
  for (size_t i = 0; i < v.size(); ++i) r[i] = dvanet::rt::half_to_float(dvanet::rt::float_to_half(v[i]));
  return r;
}

struct CloseResult {
  bool ok = true;
  size_t bad = 0;
  double max_abs = 0, mean_abs = 0;
  double max_used = 0;  // max over the elements of |a - b| / (atol + rtol * |b|): the tolerance used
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
      const double tol = atol + rtol * std::fabs(y);
      good = d <= tol;
      if (tol > 0 && d / tol > r.max_used) r.max_used = d / tol;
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
    if (std::getenv("DVANET_TEST_TOL_REPORT"))                                                   \
      MESSAGE("tolerance used: " << _r.max_used << " (max |diff| " << _r.max_abs << ")");        \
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

// ---------------------------------------------------------------- files

// A fresh directory under the system's temporary directory ($TMPDIR, else /tmp), named
// PREFIX_XXXXXX by mkdtemp (unique across processes, so parallel test runs never share one), removed
// with everything in it at the end of its scope.
struct TempDir {
  std::filesystem::path path;
  explicit TempDir(const std::string& prefix = "dvanet_test") {
    std::string tmpl = (std::filesystem::temp_directory_path() / (prefix + "_XXXXXX")).string();
    REQUIRE_MESSAGE(::mkdtemp(tmpl.data()) != nullptr, "cannot create a temporary directory " << tmpl);
    path = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  // The path of `name` in the directory.
  std::string operator/(const std::string& name) const { return (path / name).string(); }
  // The names in the directory, sorted.
  std::vector<std::string> entries() const {
    std::vector<std::string> v;
    for (const auto& e : std::filesystem::directory_iterator(path)) v.push_back(e.path().filename().string());
    std::sort(v.begin(), v.end());
    return v;
  }
};

// The bytes of a file; "" when it cannot be read.
// The names of the entries of `dir`, sorted (empty when it does not exist).
inline std::vector<std::string> files_in(const std::filesystem::path& dir) {
  std::vector<std::string> v;
  std::error_code ec;
  if (!std::filesystem::exists(dir, ec)) return v;
  for (const auto& e : std::filesystem::directory_iterator(dir)) v.push_back(e.path().filename().string());
  std::sort(v.begin(), v.end());
  return v;
}

inline std::string slurp(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  std::ostringstream s;
  s << f.rdbuf();
  return s.str();
}

// Writes a file (binary, replacing it); fails the test when it cannot be written.
inline void write_file(const std::string& path, const std::string& bytes) {
  std::ofstream f(path, std::ios::binary);
  f.write(bytes.data(), std::streamsize(bytes.size()));
  REQUIRE_MESSAGE(f.good(), "cannot write " << path);
}
inline void write_bytes(const std::string& path, const std::vector<uint8_t>& bytes) {
  write_file(path, std::string(bytes.begin(), bytes.end()));
}

// `s` quoted for a POSIX shell command line: '...', each ' in it written as '\''.
inline std::string shell_quote(const std::string& s) {
  std::string q = "'";
  for (char c : s) q += c == '\'' ? std::string("'\\''") : std::string(1, c);
  return q + "'";
}

// A built tool run as a separate process: its exit code (128 + signal when killed) and its stdout
// and stderr, captured through files in `scratch` (an existing directory).
struct ProcessResult {
  int rc = -1;
  std::string out, err;
};
inline ProcessResult run_process(const std::string& exe, const std::vector<std::string>& args, const std::string& scratch,
                                 const std::string& env = "") {
  static int n = 0;
  const std::string o = scratch + "/stdout_" + std::to_string(n), e = scratch + "/stderr_" + std::to_string(n);
  ++n;
  std::string cmd = env.empty() ? "" : env + " ";
  cmd += shell_quote(exe);
  for (const auto& a : args) cmd += " " + shell_quote(a);
  cmd += " >" + shell_quote(o) + " 2>" + shell_quote(e) + " </dev/null";
  const int st = std::system(cmd.c_str());
  ProcessResult r;
  r.rc = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + (WIFSIGNALED(st) ? WTERMSIG(st) : 0);
  r.out = slurp(o);
  r.err = slurp(e);
  std::remove(o.c_str());
  std::remove(e.c_str());
  return r;
}

// The message of the dvanet::InputError that f() throws; "(no InputError)" when it throws none.
inline std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const dvanet::InputError& e) {
    return e.what();
  }
  return "(no InputError)";
}

// ---------------------------------------------------------------- child processes

// Starts `argv[0]` with `argv` (no shell), stdout and stderr to `log` (appended), stdin /dev/null,
// and `env` ("NAME=VALUE") added to the environment. Returns the pid (fails the test on error).
inline pid_t spawn(const std::vector<std::string>& argv, const std::string& log,
                   const std::vector<std::string>& env = {}) {
  REQUIRE(!argv.empty());
  const pid_t pid = ::fork();
  REQUIRE_MESSAGE(pid >= 0, "fork failed");
  if (pid == 0) {
    const int fd = ::open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644), in = ::open("/dev/null", O_RDONLY);
    if (fd < 0 || in < 0) ::_exit(126);
    ::dup2(in, 0);
    ::dup2(fd, 1);
    ::dup2(fd, 2);
    for (const auto& e : env) ::putenv(const_cast<char*>(e.c_str()));
    std::vector<char*> a;
    for (const auto& s : argv) a.push_back(const_cast<char*>(s.c_str()));
    a.push_back(nullptr);
    ::execv(a[0], a.data());
    ::_exit(127);
  }
  return pid;
}

// Waits for a child of spawn(); its exit code, or 128 + the signal that ended it.
inline int wait_exit(pid_t pid) {
  int st = 0;
  while (::waitpid(pid, &st, 0) < 0)
    if (errno != EINTR) return -1;
  return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + (WIFSIGNALED(st) ? WTERMSIG(st) : 0);
}

// ---------------------------------------------------------------- images

// A textured image w x h: a checkerboard of 3x5-pixel cells plus hashed noise, where pixel x shows
// the pattern at x + shift, so textured(w, h, d) is the right view of textured(w, h, 0) at disparity
// d; `salt` varies the noise between pairs.
inline dvanet::ImageRGB8 textured(int w, int h, int shift, unsigned salt = 0) {
  dvanet::ImageRGB8 im;
  im.width = w;
  im.height = h;
  im.data.resize(size_t(w) * h * 3);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {
        const int u = x + shift;
        const unsigned v = (unsigned(u * 37 + y * 91 + c * 53) + salt) * 2654435761u;
        im.data[(size_t(y) * w + x) * 3 + c] = uint8_t(((u / 3 + y / 5) % 2 ? 60 : 180) + int(v >> 28));
      }
  return im;
}

// A two-layer synthetic stereo scene with exact ground truth: a fronto-parallel background plane at
// disparity `bg` and, in front of it, a fronto-parallel rectangle [x0, x1) x [y0, y1) (left-view
// coordinates) at disparity `fg` > bg (fg = bg: a single plane). Both layers carry a multi-scale
// value-noise texture painted in left-view coordinates (cells of 16, 8, 4 and 2 px, colour), so the
// left view's disparity is exactly fg inside the rectangle and bg elsewhere. `occluded` marks the
// left pixels whose surface is hidden in the right view: the background strip [x0 - (fg - bg), x0)
// beside the rectangle, and the pixels whose match x - d leaves the right image (x < d). A flat
// (texture-less) layer: `flat_bg` paints the background one constant grey.
struct LayeredScene {
  dvanet::ImageRGB8 left, right;
  std::vector<float> disp;         // h x w, left view, pixels
  std::vector<uint8_t> occluded;   // h x w, 1 = not visible in the right view
};

inline float value_noise(double u, double v, int cell, unsigned seed) {
  auto hash = [&](long i, long j) {
    uint32_t x = uint32_t(i * 73856093L) ^ uint32_t(j * 19349663L) ^ (seed * 83492791u);
    x ^= x >> 13;
    x *= 0x5bd1e995u;
    x ^= x >> 15;
    return float(x & 0xffff) / 65535.0f;
  };
  const double fu = u / cell, fv = v / cell;
  const long i = long(std::floor(fu)), j = long(std::floor(fv));
  const float a = float(fu - double(i)), b = float(fv - double(j));
  const float sa = a * a * (3 - 2 * a), sb = b * b * (3 - 2 * b);
  return (1 - sb) * ((1 - sa) * hash(i, j) + sa * hash(i + 1, j)) + sb * ((1 - sa) * hash(i, j + 1) + sa * hash(i + 1, j + 1));
}

// Texture value (0..255) of layer `layer` at left-view position (u, v), channel c.
inline uint8_t scene_texture(double u, int v, int c, int layer, unsigned salt) {
  const unsigned seed = salt * 7919u + unsigned(layer) * 104729u + unsigned(c) * 15485863u;
  const float t = 0.40f * value_noise(u, v, 16, seed) + 0.30f * value_noise(u, v, 8, seed + 1) +
                  0.20f * value_noise(u, v, 4, seed + 2) + 0.10f * value_noise(u, v, 2, seed + 3);
  return uint8_t(std::lround(std::min(255.0f, std::max(0.0f, 20.0f + 215.0f * t))));
}

inline LayeredScene layered_scene(int w, int h, int bg, int fg, int x0, int x1, int y0, int y1, unsigned salt = 0,
                                  bool flat_bg = false) {
  LayeredScene s;
  s.left = {w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
  s.right = s.left;
  s.disp.assign(size_t(w) * h, float(bg));
  s.occluded.assign(size_t(w) * h, 0);
  auto in_fg = [&](int x, int y) { return fg != bg && x >= x0 && x < x1 && y >= y0 && y < y1; };
  auto colour = [&](int u, int y, int c, bool front) -> uint8_t {
    if (!front && flat_bg) return 128;
    return scene_texture(u, y, c, front ? 1 : 0, salt);
  };
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) {
      const bool f = in_fg(x, y);
      const size_t i = size_t(y) * w + x;
      if (f) s.disp[i] = float(fg);
      const int d = f ? fg : bg;
      // Hidden in the right view: the match leaves the image, or the front layer covers it there.
      s.occluded[i] = uint8_t(x - d < 0 || (!f && in_fg(x - bg + fg, y)));
      for (int c = 0; c < 3; ++c) {
        s.left.data[i * 3 + c] = colour(x, y, c, f);
        // Right pixel x shows the front layer when x + fg falls inside the rectangle, else the background.
        const bool rf = in_fg(x + fg, y);
        s.right.data[i * 3 + c] = colour(x + (rf ? fg : bg), y, c, rf);
      }
    }
  return s;
}

// Hand-built PNG files: big-endian integers, chunks with their CRC, and a whole file of signature,
// IHDR (w, h, bit depth, colour type), the `extra` chunks, one IDAT holding `idat` and IEND.
inline void put_be32(std::vector<uint8_t>& v, uint32_t x) {
  for (int i = 3; i >= 0; --i) v.push_back(uint8_t(x >> (8 * i)));
}
inline void put_png_chunk(std::vector<uint8_t>& png, const std::string& type, const std::vector<uint8_t>& data) {
  put_be32(png, uint32_t(data.size()));
  const size_t start = png.size();
  png.insert(png.end(), type.begin(), type.end());
  png.insert(png.end(), data.begin(), data.end());
  put_be32(png, dvanet::io::png_crc32(&png[start], png.size() - start));
}
inline std::vector<uint8_t> png_file(uint32_t w, uint32_t h, int depth, int color, const std::vector<uint8_t>& idat,
                                     const std::vector<std::pair<std::string, std::vector<uint8_t>>>& extra = {}) {
  std::vector<uint8_t> png = {0x89, 'P', 'N', 'G', 0x0D, 0x0A, 0x1A, 0x0A};
  std::vector<uint8_t> ihdr;
  put_be32(ihdr, w);
  put_be32(ihdr, h);
  ihdr.insert(ihdr.end(), {uint8_t(depth), uint8_t(color), 0, 0, 0});
  put_png_chunk(png, "IHDR", ihdr);
  for (const auto& e : extra) put_png_chunk(png, e.first, e.second);
  put_png_chunk(png, "IDAT", idat);
  put_png_chunk(png, "IEND", {});
  return png;
}

}  // namespace dvt
