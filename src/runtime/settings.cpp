// settings_for(): ModelOptions fields, then the DVANET_* environment overrides. This file is the only
// one of the library (and of apps/ and bench/) that reads the environment.
#include "runtime/settings.hpp"

#include "runtime/device_profiles.hpp"

#define CL_TARGET_OPENCL_VERSION 120
#include <CL/cl.h>
#include <CL/cl_ext.h>

#include <cstdio>
#include <cstdlib>
#include <initializer_list>
#include <utility>
#include <vector>
#include <string>

#include "dvanet/errors.hpp"
#include "runtime/memory_size.hpp"

namespace dvanet::rt {

namespace {

// "123", "4K", "200M", "2G" (any size parse_memory_size takes) -> bytes; false when malformed or zero.
bool parse_bytes(const std::string& s, uint64_t* out) {
  try {
    *out = parse_memory_size(s, "size");
    return true;
  } catch (const InputError&) {
    return false;
  }
}

// A decimal integer in [lo, hi] filling the whole string (the one integer parser: memory_size.hpp).
bool parse_int(const std::string& s, long lo, long hi, long* out) { return parse_integer(s, lo, hi, out); }

// "CL_OUT_OF_RESOURCES" (any CL_* status name of cl_status_name) or a negative number.
bool parse_cl_status(const std::string& s, int* out) {
  for (int st = -1; st >= -70; --st)
    if (s == cl_status_name(st) && s.rfind("CL_", 0) == 0) {
      *out = st;
      return true;
    }
  if (s == "CL_PLATFORM_NOT_FOUND_KHR") {
    *out = CL_PLATFORM_NOT_FOUND_KHR;
    return true;
  }
  long v = 0;
  if (!parse_int(s, -100000, -1, &v)) return false;
  *out = int(v);
  return true;
}

// DVANET_CONV3D_TILE=<cob>x<xb>.
void parse_conv3d_tile(const std::string& s, const char* var, OpSettings& ops) {
  const auto x = s.find('x');
  long c = 0, b = 0;
  if (x == std::string::npos || !parse_int(s.substr(0, x), 1, 16, &c) || !parse_int(s.substr(x + 1), 1, 32, &b) ||
      (c != 1 && c != 4 && c != 8 && c != 16))
    throw InputError(std::string(var) + "='" + s +
                     "' is invalid: expected <cob>x<xb> with cob 1, 4, 8 or 16 and xb 1..32 (e.g. 16x4)");
  ops.conv3d_cob = int(c);
  ops.conv3d_xb = int(b);
}

// DVANET_CONV2D_VEC=VW,XV.
void parse_conv2d_vec(const std::string& s, const char* var, OpSettings& ops) {
  const auto comma = s.find(',');
  long vw = 0, xv = 0;
  if (comma == std::string::npos || !parse_int(s.substr(0, comma), 1, 8, &vw) ||
      !parse_int(s.substr(comma + 1), 1, 8, &xv) || (vw != 1 && vw != 4 && vw != 8))
    throw InputError(std::string(var) + "='" + s + "': expected \"VW,XV\" with VW 1, 4 or 8 and XV 1..8");
  ops.conv2d_vw = int(vw);
  ops.conv2d_xv = int(xv);
}

// DVANET_DEVICE_MEM_LIMIT=GLOBAL[:MAX_ALLOC].
void parse_mem_limit(const std::string& s, const char* var, Settings& out) {
  const auto colon = s.find(':');
  uint64_t g = 0, a = 0;
  if (!parse_bytes(s.substr(0, colon), &g) || (colon != std::string::npos && !parse_bytes(s.substr(colon + 1), &a)))
    throw InputError(std::string(var) + "='" + s + "': expected GLOBAL[:MAX_ALLOC] in bytes (suffix K, M or G)");
  out.mem_limit_global = g;
  out.mem_limit_alloc = colon == std::string::npos ? 0 : a;
}

// DVANET_FAULT_INJECT=N[:STATUS].
void parse_fault(const std::string& s, const char* var, Settings& out) {
  const auto colon = s.find(':');
  long n = 0;
  int st = CL_OUT_OF_RESOURCES;
  if (!parse_int(s.substr(0, colon), 0, 1L << 40, &n) ||
      (colon != std::string::npos && !parse_cl_status(s.substr(colon + 1), &st)))
    throw InputError(std::string(var) + "='" + s +
                     "': expected N[:STATUS] with N >= 0 (the N-th checked OpenCL call; 0 = off) and STATUS a CL_* "
                     "error name or a negative number (default CL_OUT_OF_RESOURCES)");
  out.fault_at = n;
  out.fault_status = st;
}

// One of `options` (value, code), else InputError "VAR='v': expected a, b or c".
template <class Code>
Code choice(const std::string& v, const char* var, std::initializer_list<std::pair<const char*, Code>> options) {
  std::string list;
  size_t i = 0;
  for (const auto& [name, code] : options) {
    if (v == name) return code;
    list += std::string(i == 0 ? "" : i + 1 == options.size() ? " or " : ", ") + name;
    ++i;
  }
  throw InputError(std::string(var) + "='" + v + "': expected " + list);
}

// DVANET_CONV3D_LOCAL=<lw>x<lc>.
void parse_conv3d_local(const std::string& v, const char* var, OpSettings& ops) {
  const auto x = v.find('x');
  long a = 0, b = 0;
  if (x == std::string::npos || !parse_int(v.substr(0, x), 1, 256, &a) || !parse_int(v.substr(x + 1), 1, 64, &b))
    throw InputError(std::string(var) + "='" + v + "': expected <lw>x<lc> with lw 1..256 and lc 1..64 (e.g. 16x4)");
  ops.conv3d_lw = int(a);
  ops.conv3d_lc = int(b);
}

// A positive size in bytes with an optional unit.
uint64_t parse_size(const std::string& v, const char* var) {
  uint64_t b = 0;
  if (!parse_bytes(v, &b)) throw InputError(std::string(var) + "='" + v + "': expected a positive size in bytes (suffix K, M or G)");
  return b;
}

}  // namespace

// Every environment variable, once: its README row (tests/test_runtime.cpp compares the README's
// table with settings_markdown()) and what it sets. Applied in this order by settings_for; no two
// set the same field. A null `apply` is read outside the library (the test suites, the packaging
// checks), listed here so that the README's table has one source.
const std::vector<EnvSetting>& env_settings() {
  static const std::vector<EnvSetting> table = {
    {"DVANET_CL_CACHE_DIR",
     R"(a directory; `off`, `0` or empty: no cache)",
     R"(`$XDG_CACHE_HOME/dvanet-cl`, else `~/.cache/dvanet-cl`)",
     R"(where compiled OpenCL programs (and the tuning file) are kept)",
     R"(`cache_dir` (`""` = default, `"off"`))",
     [](const std::string& v, Settings&, std::string& cache) { cache = v.empty() ? "off" : v; }},
    {"DVANET_TUNING",
     R"(`off`, or a file)",
     R"(the device's `tune-<hash>.txt` in the cache directory, if any)",
     R"(kernel parameters written by `dvanet_tune`; `off` = built-in defaults (a broken file: warning, defaults))",
     R"(`tuning_file` (`""` = default, `"off"`))",
     [](const std::string& v, Settings& s, std::string&) { s.tuning_file = v; }},
    {"DVANET_CONV3D",
     R"(`auto`, `direct`, `winograd`, `clblast`)",
     R"(`auto`)",
     R"(3D convolution kernels: `auto` = per layer the tuning file's table (else the device type's built-in one; [Tuning](#tuning-for-your-device)), for a layer in neither Winograd for 3x3x3 stride-1 layers with >= 16 output channels whose block fits the local memory, direct for the rest; the others force a path on every layer (`clblast`: im2col + SGEMM))",
     R"(`conv3d_path` (`Conv3dPath`))",
     [](const std::string& v, Settings& s, std::string&) { s.ops.conv3d_path = parse_conv3d_path(v, "DVANET_CONV3D"); }},
    {"DVANET_WINOGRAD_M",
     R"(`2`, `4`)",
     R"(`2`)",
     R"(Winograd tile F(m^3, 3^3) of the layers without a per-layer table entry (an entry's `winograd2` / `winograd4` wins); 4 is ~1.1x faster end to end on PoCL, rounds more (see How it works), falls back to 2 where it does not fit)",
     R"(`winograd_m`)",
     [](const std::string& v, Settings& s, std::string&) { s.ops.winograd_m = choice<int>(v, "DVANET_WINOGRAD_M", {{"2", 2}, {"4", 4}}); }},
    {"DVANET_CONV2D",
     R"(`auto`, `direct`, `clblast`)",
     R"(`auto`)",
     R"(2D convolution kernels: `auto` = per layer the tuning file's table (else the built-in one), direct for a layer in neither; the others force a path on every layer (`clblast`: im2col + SGEMM; depthwise layers stay direct))",
     R"(`conv2d_path` (`Conv2dPath`))",
     [](const std::string& v, Settings& s, std::string&) { s.ops.conv2d_path = parse_conv2d_path(v, "DVANET_CONV2D"); }},
    {"DVANET_PRECISION",
     R"(`fp32`, `fp16`)",
     R"(`fp32`)",
     R"(storage of the cost volumes and the 3D weights: `fp16` = IEEE half, float arithmetic, about 55 % of fp32's device memory ([Precision](#precision)); `fp16` with `DVANET_CONV3D=clblast` is refused)",
     R"(`precision` (`Precision`))",
     [](const std::string& v, Settings& s, std::string&) { s.precision = parse_precision(v, "DVANET_PRECISION"); }},
    {"DVANET_CONV3D_MAP",
     R"(`rows`, `linear`, `interleaved`)",
     R"(`rows` on CPUs, `interleaved` on GPUs)",
     R"(mapping of the direct 3D convolution: one work-item row per output row; or (row, x tile) in one dimension with branch-free borders and a work-group from the kernel's preferred multiple; or interleaved: a work-group owns LW x XB positions of one row and work-item l the positions l, l + LW, ... (neighbouring work-items read and write neighbouring addresses; [docs/gpu.md](docs/gpu.md)))",
     R"(— (`rt::OpSettings::conv3d_map`))",
     [](const std::string& v, Settings& s, std::string&) { s.ops.conv3d_map = choice<Conv3dMap>(v, "DVANET_CONV3D_MAP", {{"rows", Conv3dMap::Rows}, {"linear", Conv3dMap::Linear}, {"interleaved", Conv3dMap::Interleaved}}); }},
    {"DVANET_CONV3D_LOCAL",
     R"(`LWxLC`: LW 1..256, LC 1..64 (e.g. `32x4`))",
     R"(the tuning file's `layer` line, else the launcher's per mapping)",
     R"(work-group of the direct 3D convolution: LW work-items along x (interleaved and head kernel: the group's width), LC along the channel blocks (head kernel: input-channel slices, rounded down to a power of two); capped by the device)",
     R"(— (`rt::OpSettings::conv3d_lw/_lc`))",
     [](const std::string& v, Settings& s, std::string&) { parse_conv3d_local(v, "DVANET_CONV3D_LOCAL", s.ops); }},
    {"DVANET_CONV3D_STAGE",
     R"(`off`, `on`)",
     R"(`on` where the device's local memory is its own (`CL_LOCAL`), else `off`)",
     R"(interleaved mapping only: the work-group stages the input rows it reads in local memory)",
     R"(— (`rt::OpSettings::conv3d_stage`))",
     [](const std::string& v, Settings& s, std::string&) { s.ops.conv3d_stage = choice<Toggle>(v, "DVANET_CONV3D_STAGE", {{"off", Toggle::Off}, {"on", Toggle::On}}); }},
    {"DVANET_CONV3D_HEAD",
     R"(`off`, `on`)",
     R"(`on` on GPUs and Intel's CPU runtime, `off` on PoCL)",
     R"(the 1-output-channel 3D layers (the 32 -> 1 classifier heads) on their own kernel: a reduction over the input channels split across the work-group, fixed-order, deterministic)",
     R"(— (`rt::OpSettings::conv3d_head`))",
     [](const std::string& v, Settings& s, std::string&) { s.ops.conv3d_head = choice<Toggle>(v, "DVANET_CONV3D_HEAD", {{"off", Toggle::Off}, {"on", Toggle::On}}); }},
    {"DVANET_WINOGRAD_LAYOUT",
     R"(`cpu`, `gpu`)",
     R"(`cpu` on CPUs (on Intel's CPU runtime for F(4) only), `gpu` on GPUs)",
     R"(work-item layout of the Winograd 3D convolution: transforms with lanes across output channels and four input channels at a time (fewer, wider vector operations), or one channel per work-item (every work-item of a GPU work-group busy); same results)",
     R"(— (`rt::OpSettings::winograd_layout`))",
     [](const std::string& v, Settings& s, std::string&) { s.ops.winograd_layout = choice<WinogradLayout>(v, "DVANET_WINOGRAD_LAYOUT", {{"cpu", WinogradLayout::Cpu}, {"gpu", WinogradLayout::Gpu}}); }},
    {"DVANET_CONV3D_TILE",
     R"(`COBxXB`: COB 1, 4, 8, 16; XB 1..32 (e.g. `16x4`))",
     R"(the tuning file's, else per device type (CPUs: 16x5 for 3x3x3 stride 1, 16x4 for the other convolutions, 8x8 for the transposed one; GPUs 8x4))",
     R"(register tile of the direct 3D convolution and the transposed one (output channels x x positions per work-item))",
     R"(— (`rt::OpSettings::conv3d_cob/_xb`))",
     [](const std::string& v, Settings& s, std::string&) { parse_conv3d_tile(v, "DVANET_CONV3D_TILE", s.ops); }},
    {"DVANET_CONV2D_VEC",
     R"(`VW,XV`: VW 1, 4, 8; XV 1..8 (e.g. `1,4`))",
     R"(the tuning file's, else per device type)",
     R"(register tile of the direct 2D convolutions (pixels per vector, vectors per work-item))",
     R"(— (`rt::OpSettings::conv2d_vw/_xv`))",
     [](const std::string& v, Settings& s, std::string&) { parse_conv2d_vec(v, "DVANET_CONV2D_VEC", s.ops); }},
    {"DVANET_CONV2D_DENSE",
     R"(`pixels`, `channels`)",
     R"(`channels` on CPUs (unless `DVANET_CONV2D_VEC` or a tuning file sets the dense tile), `pixels` on GPUs)",
     R"(variant of the dense 2D convolution: VW x XV pixels x 8 channels with the weights broadcast, or 8 channels in a vector x 8 pixels with the inputs broadcast)",
     R"(— (`rt::OpSettings::conv2d_dense_map`))",
     [](const std::string& v, Settings& s, std::string&) { s.ops.conv2d_dense_map = choice<DenseMap>(v, "DVANET_CONV2D_DENSE", {{"pixels", DenseMap::Pixels}, {"channels", DenseMap::Channels}}); }},
    {"DVANET_LOCAL_MEM_LIMIT",
     R"(bytes, suffix `K`, `M`, `G` (e.g. `32K`))",
     R"(the device's)",
     R"(the local memory the kernels plan with is at most this, so that a CPU device chooses kernels as a GPU with that much would (the chunked Winograd kernel below 64 KB at 32 channels))",
     R"(— (`rt::OpSettings::local_mem_limit`))",
     [](const std::string& v, Settings& s, std::string&) { s.ops.local_mem_limit = parse_size(v, "DVANET_LOCAL_MEM_LIMIT"); }},
    {"DVANET_DEVICE_PROFILE",
     R"(`nvidia-h100`, `nvidia-rtx4090`, `amd-mi250`, `amd-rx7900`, `intel-arc-a770`, `arm-mali-g710`, `pocl-cpu`)",
     R"(the device's own)",
     R"(plans every kernel as on that device (its type, local-memory kind and size, work-group limits, memory; each capped by the real device's), while running on this one: what a GPU would build and launch, checked here on PoCL (`src/runtime/device_profiles.cpp`; [docs/gpu.md](docs/gpu.md)))",
     R"(— (`rt::Settings::device_profile`))",
     [](const std::string& v, Settings& s, std::string&) { s.device_profile = find_device_profile(v, "DVANET_DEVICE_PROFILE").name; }},
    {"DVANET_DUMP_PROGRAMS",
     R"(a directory)",
     R"(off)",
     R"(each program the model builds is written there as the exact source its driver got (`PROGRAM-HASH.cl`), with `plan.json` naming its `-D` options, kernels, layers and work-groups, when the model is destroyed (as `dvanet_cl --plan --dump-programs DIR` writes them without running; [Plan](#plan-what-a-run-would-launch-on-this-device-or-on-a-gpu-you-do-not-have)))",
     R"(— (`rt::Settings::dump_programs`))",
     [](const std::string& v, Settings& s, std::string&) { s.dump_programs = v; }},
    {"DVANET_DEVICE_MEM_LIMIT",
     R"(`GLOBAL[:MAX_ALLOC]` in bytes, suffix `K`, `M`, `G` (e.g. `4G:1M`))",
     R"(the device's)",
     R"(lowers the device's reported global memory (and largest allocation; without `:MAX_ALLOC` capped to GLOBAL), to test the memory checks on any device)",
     R"(— (`rt::Settings::mem_limit_global/_alloc`))",
     [](const std::string& v, Settings& s, std::string&) { parse_mem_limit(v, "DVANET_DEVICE_MEM_LIMIT", s); }},
    {"DVANET_CL_DEFER_RELEASE",
     R"(`0`, `1`)",
     R"(`0`)",
     R"(`1` keeps freed device buffers until the model is destroyed (oclgrind's `--uninitialized` check needs it; `tests/CMakeLists.txt`))",
     R"(— (`rt::Settings::defer_release`))",
     [](const std::string& v, Settings& s, std::string&) { s.defer_release = choice<int>(v, "DVANET_CL_DEFER_RELEASE", {{"0", 0}, {"1", 1}}) == 1; }},
    {"DVANET_HUGE_PAGES",
     R"(`auto`, `0`, `1`)",
     R"(`auto`)",
     R"(buffers of 4 MiB and more in 2 MiB-aligned host memory advised for transparent huge pages (`madvise`; the TLB then covers the volumes' channel planes): `auto` = on Intel's CPU runtime (the direct-path network 9-14 % faster there), `1` = on every CPU device (on PoCL no faster), `0` = the runtime's own memory; GPUs never)",
     R"(— (`rt::Settings::huge_pages`))",
     [](const std::string& v, Settings& s, std::string&) { s.huge_pages = choice<Toggle>(v, "DVANET_HUGE_PAGES", {{"auto", Toggle::Auto}, {"0", Toggle::Off}, {"1", Toggle::On}}); }},
    {"DVANET_FAULT_INJECT",
     R"(`N[:STATUS]`: N >= 0 (0 = off), STATUS a `CL_*` error name or a negative number)",
     R"(off (`CL_OUT_OF_RESOURCES` when STATUS is left out))",
     R"(the N-th checked OpenCL call counted from the model's construction reports STATUS (tests of the error paths, e.g. the CLI's exit code))",
     R"(— (`rt::Settings::fault_at/_status`))",
     [](const std::string& v, Settings& s, std::string&) { parse_fault(v, "DVANET_FAULT_INJECT", s); }},
    {"DVANET_TEST_DEVICE",
     R"(a device index, or part of a platform name (`pocl`, `intel`, `oclgrind`, `rusticl`))",
     R"(`0`)",
     R"(test suite only (`tests/`): the device the tests run on; a name that matches no platform fails the tests ([docs/testing.md](docs/testing.md)))",
     R"(—)",
     nullptr},
    {"DVANET_TEST_E2E_CASES",
     R"(comma-separated names of `tests/data/e2e/` cases)",
     R"(all)",
     R"(test suite only: the end-to-end cases `test_network` runs (each must exist; for slow OpenCL implementations such as Mesa's rusticl, CI stage 1f))",
     R"(—)",
     nullptr},
    {"DVANET_PYTHON",
     R"(an interpreter)",
     R"(`/usr/bin/python3`)",
     R"(test suite only: the Python of the `python_*` tests)",
     R"(—)",
     nullptr},
    {"DVANET_PKG_DEVICE",
     R"(a device index)",
     R"(`0`)",
     R"(packaging checks only (`tools/package/check_install.sh`, `check_deb.sh`): the device the installed tools and the consumer run on)",
     R"(—)",
     nullptr},
    {"DVANET_BUILD_DIR",
     R"(a CMake build folder)",
     R"(`build`)",
     R"(Python test suite only (`tests/python`): where `dvanet_cl` and `dvanet_eval` are for the comparisons with the tools)",
     R"(—)",
     nullptr},
    {"DVANET_WHEEL",
     R"(a `.whl` file)",
     R"((built by the test))",
     R"(Python test suite only: the wheel the fresh-venv test installs (`.ci/run` passes the one it built))",
     R"(—)",
     nullptr},
  };
  return table;
}

std::string settings_markdown() {
  std::string t = "| Variable | Values | Default | What it does | `ModelOptions` field |\n|---|---|---|---|---|\n";
  for (const EnvSetting& e : env_settings())
    t += std::string("| `") + e.name + "` | " + e.values + " | " + e.default_value + " | " + e.doc + " | " + e.field + " |\n";
  return t;
}

Conv3dPath parse_conv3d_path(const std::string& v, const std::string& what) {
  if (v == "auto") return Conv3dPath::Auto;
  if (v == "direct") return Conv3dPath::Direct;
  if (v == "winograd") return Conv3dPath::Winograd;
  if (v == "clblast") return Conv3dPath::CLBlast;
  throw InputError(what + "='" + v + "': expected auto, direct, winograd or clblast");
}

Conv2dPath parse_conv2d_path(const std::string& v, const std::string& what) {
  if (v == "auto") return Conv2dPath::Auto;
  if (v == "direct") return Conv2dPath::Direct;
  if (v == "clblast") return Conv2dPath::CLBlast;
  throw InputError(what + "='" + v + "': expected auto, direct or clblast");
}

Precision parse_precision(const std::string& v, const std::string& what) {
  if (v == "fp32") return Precision::FP32;
  if (v == "fp16") return Precision::FP16;
  throw InputError(what + "='" + v + "': expected fp32 or fp16");
}

const char* to_string(Precision p) { return p == Precision::FP16 ? "fp16" : "fp32"; }

const char* to_string(Conv3dPath p) {
  switch (p) {
    case Conv3dPath::Auto: return "auto";
    case Conv3dPath::Direct: return "direct";
    case Conv3dPath::Winograd: return "winograd";
    case Conv3dPath::CLBlast: return "clblast";
  }
  return "?";
}
const char* to_string(Conv2dPath p) {
  switch (p) {
    case Conv2dPath::Direct: return "direct";
    case Conv2dPath::CLBlast: return "clblast";
    case Conv2dPath::Auto: return "auto";
  }
  return "?";
}

void validate(const OpSettings& o) {
  const int p3 = int(o.conv3d_path), p2 = int(o.conv2d_path);
  if (p3 < int(Conv3dPath::Auto) || p3 > int(Conv3dPath::CLBlast))
    throw InputError("conv3d path " + std::to_string(p3) + " is not a Conv3dPath value");
  if (p2 < int(Conv2dPath::Direct) || p2 > int(Conv2dPath::Auto))
    throw InputError("conv2d path " + std::to_string(p2) + " is not a Conv2dPath value");
  if (o.winograd_m != 2 && o.winograd_m != 4)
    throw InputError("winograd_m = " + std::to_string(o.winograd_m) + ": expected 2 or 4");
  if (int(o.winograd_layout) < 0 || int(o.winograd_layout) > int(WinogradLayout::Gpu))
    throw InputError("Winograd layout " + std::to_string(int(o.winograd_layout)) + " is not a WinogradLayout value");
  if (int(o.conv3d_map) < 0 || int(o.conv3d_map) > int(Conv3dMap::Interleaved))
    throw InputError("conv3d map " + std::to_string(int(o.conv3d_map)) + " is not a Conv3dMap value");
  if ((o.conv3d_lw || o.conv3d_lc) && (o.conv3d_lw < 1 || o.conv3d_lw > 256 || o.conv3d_lc < 1 || o.conv3d_lc > 64))
    throw InputError("conv3d local size " + std::to_string(o.conv3d_lw) + "x" + std::to_string(o.conv3d_lc) +
                     ": expected lw 1..256 and lc 1..64 (or 0x0 for the default)");
  if (int(o.conv3d_head) < 0 || int(o.conv3d_head) > int(Toggle::On))
    throw InputError("conv3d head " + std::to_string(int(o.conv3d_head)) + " is not a Toggle value");
  if (int(o.conv3d_stage) < 0 || int(o.conv3d_stage) > int(Toggle::On))
    throw InputError("conv3d stage " + std::to_string(int(o.conv3d_stage)) + " is not a Toggle value");
  if (int(o.conv2d_dense_map) < 0 || int(o.conv2d_dense_map) > int(DenseMap::Channels))
    throw InputError("conv2d dense map " + std::to_string(int(o.conv2d_dense_map)) + " is not a DenseMap value");
  const bool tile3 = o.conv3d_cob || o.conv3d_xb;
  if (tile3 && (!(o.conv3d_cob == 1 || o.conv3d_cob == 4 || o.conv3d_cob == 8 || o.conv3d_cob == 16) ||
                o.conv3d_xb < 1 || o.conv3d_xb > 32))
    throw InputError("conv3d tile " + std::to_string(o.conv3d_cob) + "x" + std::to_string(o.conv3d_xb) +
                     ": expected cob 1, 4, 8 or 16 and xb 1..32 (or 0x0 for the default)");
  const bool tile2 = o.conv2d_vw || o.conv2d_xv;
  if (tile2 && (!(o.conv2d_vw == 1 || o.conv2d_vw == 4 || o.conv2d_vw == 8) || o.conv2d_xv < 1 || o.conv2d_xv > 8))
    throw InputError("conv2d tile " + std::to_string(o.conv2d_vw) + "," + std::to_string(o.conv2d_xv) +
                     ": expected VW 1, 4 or 8 and XV 1..8 (or 0,0 for the default)");
}

Settings settings_for(const ModelOptions& o) {
  Settings s;
  // 1) The ModelOptions fields.
  s.tuning_file = o.tuning_file;
  s.ops.conv3d_path = o.conv3d_path;
  s.ops.conv2d_path = o.conv2d_path;
  if (o.winograd_m != 2 && o.winograd_m != 4)
    throw InputError("ModelOptions::winograd_m = " + std::to_string(o.winograd_m) + ": expected 2 or 4");
  s.ops.winograd_m = o.winograd_m;
  if (o.precision != Precision::FP32 && o.precision != Precision::FP16)
    throw InputError("ModelOptions::precision = " + std::to_string(int(o.precision)) + ": expected FP32 or FP16");
  s.precision = o.precision;
  validate(s.ops);  // the enums
  std::string cache = o.cache_dir;

  // 2) The environment: overrides of the fields above, and the variables of the test aids, in the
  // order of env_settings(). An empty value counts as unset, but for DVANET_CL_CACHE_DIR (= off).
  for (const EnvSetting& e : env_settings()) {
    if (!e.apply) continue;
    const char* v = std::getenv(e.name);
    if (!v || (!*v && std::string(e.name) != "DVANET_CL_CACHE_DIR")) continue;
    e.apply(v, s, cache);
  }
  // The CLBlast conv3d path multiplies float32 matrices: it cannot read half volumes.
  if (s.precision == Precision::FP16 && s.ops.conv3d_path == Conv3dPath::CLBlast)
    throw InputError("precision fp16 cannot run the conv3d path clblast (CLBlast SGEMM is float32 only): use auto, "
                     "direct or winograd, or precision fp32");

  // The cache directory: "off" / "0" none; "" the XDG base-directory default.
  if (cache == "off" || cache == "0") {
    s.cache_dir.clear();
  } else if (!cache.empty()) {
    s.cache_dir = cache;
  } else if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) {
    s.cache_dir = std::string(x) + "/dvanet-cl";
  } else if (const char* h = std::getenv("HOME"); h && *h) {
    s.cache_dir = std::string(h) + "/.cache/dvanet-cl";
  }
  return s;
}

}  // namespace dvanet::rt
