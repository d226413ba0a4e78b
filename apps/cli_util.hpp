// Helpers shared by the command-line tools of apps/ and bench/: one behaviour for error lines,
// number parsing, the settings of a tool's context, medians, test data and CPU time for the
// measuring tools (dvanet_tune, bench/), and the bundled model's lookup.
// Header-only (each tool is one .cpp).
#pragma once
#include <sys/resource.h>

#include <algorithm>
#include <cerrno>
#include <climits>
#include <cstdio>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <random>
#include <sstream>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"
#include "dvanet/weights.hpp"
#include "io/outputs.hpp"
#include "runtime/settings.hpp"
#include "runtime/memory_size.hpp"

namespace dvanet::cli {

// A bad command line: the tools exit with code 2 (dvanet_cl adds a pointer to --help).
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// A tool's last line: "TOOL: MESSAGE" on stderr; returns `code`, the tool's exit code.
inline int error_exit(const char* tool, const std::string& message, int code) {
  std::fprintf(stderr, "%s: %s\n", tool, message.c_str());
  return code;
}

// The settings of a tool's own rt::Context on `device`: the library's defaults with the DVANET_*
// overrides of the environment, as a Model on that device gets them. Only for tools linked against
// dvanet_internal (dvanet_tune, bench/): rt::settings_for is not exported by libdvanet.so.
inline rt::Settings device_settings(int device) {
  ModelOptions mo;
  mo.device = device;
  return rt::settings_for(mo);
}

// Several lines of a library message joined into one ("valid devices: 0: a; 1: b"): each line
// trimmed, empty lines dropped, joined by "; " (by " " after a line ending in ':'). Some library
// messages list every item (513 missing weight keys): beyond 1,000 characters the line is cut at a
// space and says how much was left out.
inline std::string one_line(const std::string& s) {
  std::istringstream in(s);
  std::string line, out;
  while (std::getline(in, line)) {
    const size_t a = line.find_first_not_of(" \t\r");
    if (a == std::string::npos) continue;
    const size_t b = line.find_last_not_of(" \t\r");
    line = line.substr(a, b - a + 1);
    if (!out.empty()) out += (out.back() == ':') ? " " : "; ";
    out += line;
  }
  const size_t kMax = 1000;
  if (out.size() > kMax) {
    size_t cut = out.rfind(' ', kMax);
    if (cut == std::string::npos || cut < kMax / 2) cut = kMax;
    out = out.substr(0, cut) + " ... (" + std::to_string(out.size() - cut) + " more characters)";
  }
  return out;
}

// The first line of a message, as one_line (a BuildError's message is followed by the build log).
inline std::string first_line(const std::string& s) { return one_line(s.substr(0, s.find('\n'))); }

// The value `v` of option `opt` as an int (base 10, the whole text, within the int range), else
// UsageError "OPT V: not an integer".
inline int parse_int(const std::string& opt, const std::string& v) {
  long x = 0;
  if (!dvanet::rt::parse_integer(v, INT_MIN, INT_MAX, &x)) throw UsageError(opt + " " + v + ": not an integer");
  return int(x);
}

// The value `v` of option `opt` as a finite double (the whole text), else UsageError
// "OPT V: not a number".
inline double parse_double(const std::string& opt, const std::string& v) {
  char* end = nullptr;
  errno = 0;
  const double x = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0' || errno == ERANGE || !std::isfinite(x)) throw UsageError(opt + " " + v + ": not a number");
  return x;
}

// The value of --precision: fp32 or fp16, else UsageError naming the option.
inline Precision parse_precision(const std::string& opt, const std::string& v) {
  if (v == "fp32") return Precision::FP32;
  if (v == "fp16") return Precision::FP16;
  throw UsageError(opt + " " + v + ": expected fp32 or fp16");
}

// The mean; 0 for none.
inline double mean(const std::vector<double>& v) {
  double s = 0;
  for (double x : v) s += x;
  return v.empty() ? 0 : s / double(v.size());
}

// The median (the mean of the two middle values for an even count); 0 for none.
inline double median(std::vector<double> v) {
  if (v.empty()) return 0;
  std::sort(v.begin(), v.end());
  const size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

// n values drawn from Normal(0, scale) by a generator seeded with `seed` (the same at every run).
inline std::vector<float> randn(size_t n, unsigned seed, float scale) {
  std::mt19937 g(seed);
  std::normal_distribution<float> d(0.0f, scale);
  std::vector<float> v(n);
  for (auto& x : v) x = d(g);
  return v;
}

// User + system CPU seconds of this process so far (every thread, the OpenCL runtime's included).
inline double cpu_seconds() {
  rusage ru{};
  getrusage(RUSAGE_SELF, &ru);
  return double(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) + 1e-6 * double(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
}

// The real path of the running executable (/proc/self/exe resolved), "" when unknown.
inline std::string exe_path() {
  std::error_code ec;
  const std::filesystem::path p = std::filesystem::read_symlink("/proc/self/exe", ec);
  return ec ? std::string() : p.string();
}

// The bundled model (io::find_bundled_weights from this executable's place), "" when not found.
inline std::string find_bundled_model() { return io::find_bundled_weights(exe_path()); }

// "the bundled model dvanet_synth.safetensors was not found (looked in A, B, ...)".
inline std::string bundled_model_not_found() {
  std::string looked;
  for (const auto& c : io::bundled_weights_candidates(exe_path())) looked += (looked.empty() ? "" : ", ") + c;
  return std::string("the bundled model ") + io::kBundledWeightsName + " was not found (looked in " + looked + ")";
}

// The weights file to load: `given` (--weights) when it names a file, else the bundled model; "" when
// nothing is given and no bundled model exists. Throws InputError for a missing or directory `given`.
inline std::string resolve_weights(const std::string& given) {
  if (given.empty()) return find_bundled_model();
  std::error_code ec;
  if (!std::filesystem::exists(given, ec)) throw InputError("--weights " + given + ": no such file");
  if (std::filesystem::is_directory(given, ec)) throw InputError("--weights " + given + ": is a directory, not a weights file");
  return given;
}

// --info: a weights file, its format, its metadata and the maxdisp a run takes without --maxdisp.
inline int print_weights_info(const std::string& weights) {
  WeightMetadata meta;
  const WeightMap w = load_weights(weights, &meta);
  size_t values = 0;
  for (const auto& kv : w) values += kv.second.f32.size() + kv.second.i64.size();
  std::printf("weights  %s\n", weights.c_str());
  std::printf("tensors  %zu (%zu values)\n", w.size(), values);
  char magic[2] = {0, 0};
  if (FILE* f = std::fopen(weights.c_str(), "rb")) {
    if (std::fread(magic, 1, 2, f) != 2) magic[0] = 0;
    std::fclose(f);
  }
  const bool ckpt = magic[0] == 'P' && magic[1] == 'K';
  std::printf("format   %s\n", ckpt ? "PyTorch checkpoint (zip)" : "safetensors");
  std::printf("maxdisp  %d (%s)\n", model_maxdisp(meta, weights),
              meta.count("maxdisp") ? "from the metadata" : "not in the file: the paper's 192");
  if (meta.empty()) std::printf("metadata none\n");
  for (const auto& [k, v] : meta) std::printf("metadata %s: %s\n", k.c_str(), one_line(v).c_str());
  return 0;
}

}  // namespace dvanet::cli
