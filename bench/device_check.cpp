// device_check: the slim program of the GPU check bundle (bench/make_device_bundle.sh,
// bench/device_check.sh). It links only the public library (include/dvanet/, libdvanet.so) and
// reads no image files: the inputs are .npy arrays (the official fixture) or built in memory.
//
//   device_check list                                   the OpenCL devices, as JSON
//   device_check self-test --weights W [--fixture F]    dvanet::self_test: every kernel path
//   device_check parity --dir OFFICIAL_DIR              the official fixture vs its float64 answer
//   device_check bench --weights W --size HxW           median time after warm-up, peak memory
// Common options: --device N, --json FILE (else stdout), --label TEXT (copied into the JSON);
// path options (parity, bench): --conv3d auto|direct|winograd|clblast, --winograd-m 2|4,
// --conv2d auto|direct|clblast, --precision fp32|fp16 (the ModelOptions fields; DVANET_CONV3D_MAP picks the direct kernel's
// mapping, README "Settings"). Exit codes: 0 ok, 1 a parity check outside its limits, 2 usage or
// input error, 3 device or runtime error.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <unistd.h>

#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"
#include "io/npy.hpp"  // compiled into this program (src/io/npy.cpp: no dependency beyond errors.hpp)

namespace {

using Clock = std::chrono::steady_clock;
double ms_since(Clock::time_point t) { return std::chrono::duration<double, std::milli>(Clock::now() - t).count(); }

struct Usage : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// ---- a minimal JSON writer (objects and arrays are written by the caller in order)
std::string jstr(const std::string& s) {
  std::string o = "\"";
  for (unsigned char c : s) {
    if (c == '"' || c == '\\') o += '\\', o += char(c);
    else if (c == '\n') o += "\\n";
    else if (c == '\t') o += "\\t";
    else if (c < 0x20) {
      char b[8];
      std::snprintf(b, sizeof b, "\\u%04x", c);
      o += b;
    } else o += char(c);
  }
  return o + "\"";
}
std::string jnum(double v) {
  if (!std::isfinite(v)) return "null";
  char b[32];
  std::snprintf(b, sizeof b, "%.9g", v);
  return b;
}
std::string jbool(bool b) { return b ? "true" : "false"; }
std::string jmap(const std::map<std::string, double>& m) {
  std::string o = "{";
  for (const auto& [k, v] : m) o += (o.size() > 1 ? "," : "") + jstr(k) + ":" + jnum(v);
  return o + "}";
}
std::string jdevice(const dvanet::DeviceInfo& d) {
  return "{\"index\":" + std::to_string(d.index) + ",\"platform\":" + jstr(d.platform) + ",\"name\":" + jstr(d.name) +
         ",\"vendor\":" + jstr(d.vendor) + ",\"type\":" + jstr(d.type) + ",\"version\":" + jstr(d.version) +
         ",\"driver\":" + jstr(d.driver) + ",\"global_mem\":" + std::to_string(d.global_mem) +
         ",\"max_alloc\":" + std::to_string(d.max_alloc) + ",\"compute_units\":" + std::to_string(d.compute_units) + "}";
}

// The JSON goes to a temporary name and is renamed into place: a reader (device_check.sh) sees the
// whole object or none, also when the process is killed by its timeout.
void emit(const std::string& json, const std::string& path) {
  if (path.empty()) {
    std::cout << json << "\n";
    return;
  }
  const std::string tmp = path + ".tmp." + std::to_string(getpid());
  {
    std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
    if (!f || !(f << json << "\n") || !f.flush()) throw dvanet::InputError("--json " + path + ": cannot be written");
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    std::remove(tmp.c_str());
    throw dvanet::InputError("--json " + path + ": cannot be renamed into place");
  }
}

struct Args {
  std::string cmd, json, label, weights, fixture, dir;
  int device = 0, width = 512, height = 256, maxdisp = 192, warmup = 1, reps = 5;
  bool profile = false, maxdisp_set = false;
  dvanet::Conv3dPath conv3d = dvanet::Conv3dPath::Auto;
  int winograd_m = 2;
  dvanet::Conv2dPath conv2d = dvanet::Conv2dPath::Auto;
  dvanet::Precision precision = dvanet::Precision::FP32;
  double mean_limit = 2e-3, max_limit = 0.1;  // issue 3: vs float64, px
};

int to_int(const std::string& opt, const std::string& v, int lo, int hi) {
  size_t used = 0;
  long x = 0;
  try {
    x = std::stol(v, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != v.size() || v.empty() || x < lo || x > hi)
    throw Usage(opt + " '" + v + "': expected an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]");
  return int(x);
}
double to_double(const std::string& opt, const std::string& v) {
  size_t used = 0;
  double x = 0;
  try {
    x = std::stod(v, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != v.size() || v.empty() || !(x > 0)) throw Usage(opt + " '" + v + "': expected a positive number");
  return x;
}

Args parse(int argc, char** argv) {
  Args a;
  if (argc < 2) throw Usage("expected a command: list, self-test, parity or bench (--help)");
  a.cmd = argv[1];
  if (a.cmd != "list" && a.cmd != "self-test" && a.cmd != "parity" && a.cmd != "bench")
    throw Usage("unknown command '" + a.cmd + "': expected list, self-test, parity or bench");
  for (int i = 2; i < argc; ++i) {
    const std::string o = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) throw Usage(o + " needs a value");
      return argv[++i];
    };
    if (o == "--json") a.json = next();
    else if (o == "--label") a.label = next();
    else if (o == "--device") a.device = to_int(o, next(), 0, 1 << 20);
    else if (o == "--weights") a.weights = next();
    else if (o == "--fixture") a.fixture = next();
    else if (o == "--dir") a.dir = next();
    else if (o == "--maxdisp") a.maxdisp = to_int(o, next(), 64, 1024), a.maxdisp_set = true;
    else if (o == "--warmup") a.warmup = to_int(o, next(), 0, 100);
    else if (o == "--reps") a.reps = to_int(o, next(), 1, 1000);
    else if (o == "--profile") a.profile = true;
    else if (o == "--mean-limit") a.mean_limit = to_double(o, next());
    else if (o == "--max-limit") a.max_limit = to_double(o, next());
    else if (o == "--size") {
      const std::string v = next();
      const size_t x = v.find('x');
      if (x == std::string::npos) throw Usage("--size '" + v + "': expected HxW, e.g. 256x512");
      a.height = to_int("--size height", v.substr(0, x), 32, 8192);
      a.width = to_int("--size width", v.substr(x + 1), 32, 8192);
    } else if (o == "--conv3d") {
      const std::string v = next();
      if (v == "auto") a.conv3d = dvanet::Conv3dPath::Auto;
      else if (v == "direct") a.conv3d = dvanet::Conv3dPath::Direct;
      else if (v == "winograd") a.conv3d = dvanet::Conv3dPath::Winograd;
      else if (v == "clblast") a.conv3d = dvanet::Conv3dPath::CLBlast;
      else throw Usage("--conv3d '" + v + "': expected auto, direct, winograd or clblast");
    } else if (o == "--winograd-m") {
      const std::string v = next();
      if (v != "2" && v != "4") throw Usage("--winograd-m '" + v + "': expected 2 or 4");
      a.winograd_m = v[0] - '0';
    } else if (o == "--conv2d") {
      const std::string v = next();
      if (v == "direct") a.conv2d = dvanet::Conv2dPath::Direct;
      else if (v == "clblast") a.conv2d = dvanet::Conv2dPath::CLBlast;
      else if (v == "auto") a.conv2d = dvanet::Conv2dPath::Auto;
      else throw Usage("--conv2d '" + v + "': expected auto, direct or clblast");
    } else if (o == "--precision") {
      const std::string v = next();
      if (v == "fp32") a.precision = dvanet::Precision::FP32;
      else if (v == "fp16") a.precision = dvanet::Precision::FP16;
      else throw Usage("--precision '" + v + "': expected fp32 or fp16");
    } else throw Usage("unknown option '" + o + "'");
  }
  if ((a.cmd == "self-test" || a.cmd == "bench") && a.weights.empty()) throw Usage(a.cmd + " needs --weights FILE");
  if (a.cmd == "parity" && a.dir.empty()) throw Usage("parity needs --dir OFFICIAL_FIXTURE_DIR");
  if (a.cmd == "parity" && !a.maxdisp_set) a.maxdisp = 64;  // the official fixture's
  if (a.maxdisp % 64) throw Usage("--maxdisp " + std::to_string(a.maxdisp) + ": expected a multiple of 64");
  return a;
}

dvanet::ModelOptions model_options(const Args& a, const std::string& weights, int maxdisp) {
  dvanet::ModelOptions o;
  o.device = a.device;
  o.weights = weights;
  o.maxdisp = maxdisp;
  o.profiling = a.profile;
  o.conv3d_path = a.conv3d;
  o.winograd_m = a.winograd_m;
  o.conv2d_path = a.conv2d;
  o.precision = a.precision;
  return o;
}
std::string path_json(const Args& a) {
  static const char* c3[] = {"auto", "direct", "winograd", "clblast"};
  return "{\"conv3d\":" + jstr(c3[int(a.conv3d)]) + ",\"winograd_m\":" + std::to_string(a.winograd_m) +
         ",\"conv2d\":" + jstr(a.conv2d == dvanet::Conv2dPath::Direct ? "direct" : a.conv2d == dvanet::Conv2dPath::CLBlast ? "clblast" : "auto") +
         ",\"precision\":" + jstr(a.precision == dvanet::Precision::FP16 ? "fp16" : "fp32") + "}";
}
std::string head(const Args& a) { return "{\"command\":" + jstr(a.cmd) + ",\"label\":" + jstr(a.label); }

// One 8-bit RGB view from a normalized 1x3xHxW float array ((x/255 - 0.5)/0.5, the library's own
// normalization, so the bytes round-trip exactly: measured max |error| 3.8e-6 of one grey level).
dvanet::ImageRGB8 image_from_npy(const std::string& path) {
  const auto a = dvanet::io::read_npy(path);
  if (a.shape.size() != 4 || a.shape[0] != 1 || a.shape[1] != 3)
    throw dvanet::InputError(path + ": expected shape 1x3xHxW");
  dvanet::ImageRGB8 im;
  im.height = int(a.shape[2]);
  im.width = int(a.shape[3]);
  const size_t plane = size_t(im.width) * im.height;
  im.data.resize(plane * 3);
  for (size_t p = 0; p < plane; ++p)
    for (int c = 0; c < 3; ++c) {
      const double v = std::round((a.data[c * plane + p] * 0.5 + 0.5) * 255.0);
      im.data[p * 3 + c] = uint8_t(std::clamp(v, 0.0, 255.0));
    }
  return im;
}

// A textured pair built in memory: smooth random blobs (left) and the same shifted by a
// disparity that grows from 4 px at the top to maxdisp/3 at the bottom (right). Only the timing and
// the memory of a run matter here, not its answer.
void synthetic_pair(int w, int h, int maxdisp, dvanet::ImageRGB8* l, dvanet::ImageRGB8* r) {
  uint32_t s = 12345u;
  auto rnd = [&]() { return (s = s * 1664525u + 1013904223u) >> 8; };
  const int cell = 8, gw = w / cell + 2, gh = h / cell + 2;
  std::vector<uint8_t> grid(size_t(gw) * gh * 3);
  for (auto& g : grid) g = uint8_t(rnd() & 255);
  for (auto* im : {l, r}) im->width = w, im->height = h, im->data.assign(size_t(w) * h * 3, 0);
  for (int y = 0; y < h; ++y) {
    const int d = 4 + (maxdisp / 3 - 4) * y / std::max(1, h - 1);
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {
        auto at = [&](int xx) { return grid[(size_t(y / cell) * gw + std::clamp(xx, 0, w - 1) / cell) * 3 + c]; };
        l->data[(size_t(y) * w + x) * 3 + c] = at(x);
        r->data[(size_t(y) * w + x) * 3 + c] = at(x + d);
      }
  }
}

int cmd_list(const Args& a) {
  std::string o = head(a) + ",\"devices\":[";
  const auto devs = dvanet::list_devices();
  for (size_t i = 0; i < devs.size(); ++i) o += (i ? "," : "") + jdevice(devs[i]);
  emit(o + "]}", a.json);
  return 0;
}

int cmd_self_test(const Args& a) {
  dvanet::SelfTestOptions so;
  so.device = a.device;
  so.weights = a.weights;
  so.fixture = a.fixture;
  const auto rep = dvanet::self_test(so);
  std::string o = head(a) + ",\"device\":" + jdevice(rep.device) + ",\"width\":" + std::to_string(rep.width) +
                  ",\"height\":" + std::to_string(rep.height) + ",\"maxdisp\":" + std::to_string(rep.maxdisp) +
                  ",\"default_pass\":" + jbool(rep.default_pass) + ",\"paths\":[";
  bool all_pass = true;
  for (size_t i = 0; i < rep.paths.size(); ++i) {
    const auto& p = rep.paths[i];
    all_pass &= p.pass || !p.ran;
    o += std::string(i ? "," : "") + "{\"name\":" + jstr(p.name) + ",\"is_default\":" + jbool(p.is_default) +
         ",\"ran\":" + jbool(p.ran) + ",\"pass\":" + jbool(p.pass) + ",\"mean_abs\":" + jnum(p.mean_abs) +
         ",\"max_abs\":" + jnum(p.max_abs) + ",\"mean_bar\":" + jnum(p.mean_bar) + ",\"max_bar\":" + jnum(p.max_bar) +
         ",\"seconds\":" + jnum(p.seconds) + ",\"note\":" + jstr(p.note) + "}";
  }
  emit(o + "],\"all_ran_pass\":" + jbool(all_pass) + "}", a.json);
  return rep.default_pass && all_pass ? 0 : 1;
}

int cmd_parity(const Args& a) {
  const std::string dir = a.dir + "/";
  const auto left = image_from_npy(dir + "input_left.npy"), right = image_from_npy(dir + "input_right.npy");
  const auto want = dvanet::io::read_npy(dir + "disparity_fp64.npy");
  if (want.numel() != int64_t(left.width) * left.height)
    throw dvanet::InputError(dir + "disparity_fp64.npy: " + std::to_string(want.numel()) + " values, expected " +
                             std::to_string(left.width) + "x" + std::to_string(left.height));
  const auto t0 = Clock::now();
  dvanet::Model m(model_options(a, dir + "weights.ckpt", a.maxdisp));
  const auto out = m.run(left, right);
  const double seconds = ms_since(t0) / 1e3;
  double sum = 0, bias = 0, mx = 0;
  size_t imax = 0, bad = 0;
  for (size_t i = 0; i < want.data.size(); ++i) {
    const double e = double(out.disparity[i]) - want.data[i];
    if (!std::isfinite(e)) {
      ++bad;
      continue;
    }
    sum += std::fabs(e), bias += e;
    if (std::fabs(e) > mx) mx = std::fabs(e), imax = i;
  }
  const double n = double(want.data.size()), mean = sum / n;
  const bool pass = bad == 0 && mean <= a.mean_limit && mx <= a.max_limit;
  emit(head(a) + ",\"device\":" + jdevice(m.device()) + ",\"path\":" + path_json(a) + ",\"maxdisp\":" +
           std::to_string(m.maxdisp()) + ",\"width\":" + std::to_string(left.width) + ",\"height\":" +
           std::to_string(left.height) + ",\"mean_abs\":" + jnum(mean) + ",\"max_abs\":" + jnum(mx) +
           ",\"max_at\":" + std::to_string(imax) + ",\"bias\":" + jnum(bias / n) + ",\"non_finite\":" +
           std::to_string(bad) + ",\"mean_limit\":" + jnum(a.mean_limit) + ",\"max_limit\":" + jnum(a.max_limit) +
           ",\"pass\":" + jbool(pass) + ",\"seconds\":" + jnum(seconds) + "}",
       a.json);
  return pass ? 0 : 1;
}

int cmd_bench(const Args& a) {
  dvanet::ImageRGB8 l, r;
  synthetic_pair(a.width, a.height, a.maxdisp, &l, &r);
  const auto t0 = Clock::now();
  dvanet::Model m(model_options(a, a.weights, a.maxdisp));
  const double construct_ms = ms_since(t0);
  const uint64_t needed = m.memory_needed(a.width, a.height);
  std::vector<double> warm, times, totals;
  dvanet::Outputs out;
  for (int i = 0; i < a.warmup + a.reps; ++i) {
    const auto t = Clock::now();
    out = m.run(l, r);
    (i < a.warmup ? warm : times).push_back(ms_since(t));
    if (i >= a.warmup) totals.push_back(out.total_ms);
  }
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    const size_t n = v.size();
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
  };
  auto arr = [](const std::vector<double>& v) {
    std::string o = "[";
    for (size_t i = 0; i < v.size(); ++i) o += (i ? "," : "") + jnum(v[i]);
    return o + "]";
  };
  double gmac = 0;
  for (const auto& kv : out.layer_macs) gmac += kv.second * 1e-9;
  const double med = median(times);
  std::string o = head(a) + ",\"device\":" + jdevice(m.device()) + ",\"path\":" + path_json(a) +
                  ",\"height\":" + std::to_string(a.height) + ",\"width\":" + std::to_string(a.width) +
                  ",\"maxdisp\":" + std::to_string(m.maxdisp()) + ",\"construct_ms\":" + jnum(construct_ms) +
                  ",\"warmup_ms\":" + arr(warm) + ",\"times_ms\":" + arr(times) + ",\"median_ms\":" + jnum(med) +
                  ",\"median_total_ms\":" + jnum(median(totals)) + ",\"gmac\":" + jnum(gmac) +
                  ",\"gflops\":" + jnum(2 * gmac / (med * 1e-3)) + ",\"memory_needed_bytes\":" + std::to_string(needed) +
                  ",\"peak_device_bytes\":" + std::to_string(m.peak_device_bytes()) + ",\"stage_ms\":" + jmap(out.stage_ms);
  if (a.profile) o += ",\"layer_ms\":" + jmap(out.layer_ms) + ",\"layer_macs\":" + jmap(out.layer_macs);
  emit(o + "}", a.json);
  return 0;
}

const char* kHelp =
    "device_check COMMAND [options]   (the GPU check bundle's program; bench/device_check.sh runs it)\n"
    "  list                                  the OpenCL devices\n"
    "  self-test --weights W [--fixture F]   every kernel path on the self-test fixture (dvanet::self_test)\n"
    "  parity --dir D                        D/input_{left,right}.npy through D/weights.ckpt vs D/disparity_fp64.npy\n"
    "         [--mean-limit 2e-3] [--max-limit 0.1]  (px; exit code 1 when outside)\n"
    "  bench --weights W --size HxW [--maxdisp 192] [--warmup 1] [--reps 5] [--profile]\n"
    "Options: --device N (default 0), --json FILE (default stdout), --label TEXT,\n"
    "  --conv3d auto|direct|winograd|clblast, --winograd-m 2|4, --conv2d auto|direct|clblast, --precision fp32|fp16\n"
    "  (parity: --maxdisp defaults to the fixture's 64). DVANET_CONV3D_MAP=rows|linear picks the\n"
    "  direct 3D kernel's mapping. Exit: 0 ok, 1 parity outside its limits, 2 usage/input, 3 device.\n";

}  // namespace

int main(int argc, char** argv) {
  for (int i = 1; i < argc; ++i)
    if (std::string(argv[i]) == "--help" || std::string(argv[i]) == "-h") {
      std::cout << kHelp;
      return 0;
    }
  try {
    const Args a = parse(argc, argv);
    if (a.cmd == "list") return cmd_list(a);
    if (a.cmd == "self-test") return cmd_self_test(a);
    if (a.cmd == "parity") return cmd_parity(a);
    return cmd_bench(a);
  } catch (const Usage& e) {
    std::fprintf(stderr, "device_check: %s\n", e.what());
    return 2;
  } catch (const dvanet::InputError& e) {
    std::fprintf(stderr, "device_check: %s\n", e.what());
    return 2;
  } catch (const std::exception& e) {  // DeviceError and anything else the runtime throws
    std::fprintf(stderr, "device_check: %s\n", e.what());
    return 3;
  }
}
