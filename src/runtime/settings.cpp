// settings_for(): ModelOptions fields, then the DVANET_* environment overrides. This file is the only
// one of the library (and of apps/ and bench/) that reads the environment.
#include "runtime/settings.hpp"

#include "runtime/device_profiles.hpp"

#define CL_TARGET_OPENCL_VERSION 120
#include <CL/cl.h>
#include <CL/cl_ext.h>

#include <cstdio>
#include <cstdlib>
#include <string>

#include "dvanet/errors.hpp"

namespace dvanet::rt {

namespace {

// "123", "4K", "200M", "2G" -> bytes; false when malformed or zero.
bool parse_bytes(const std::string& s, uint64_t* out) {
  if (s.empty() || s.size() > 24) return false;
  size_t i = 0;
  uint64_t v = 0;
  while (i < s.size() && s[i] >= '0' && s[i] <= '9') {
    const uint64_t d = uint64_t(s[i] - '0');
    if (v > (UINT64_MAX - d) / 10) return false;
    v = v * 10 + d;
    ++i;
  }
  if (i == 0) return false;
  int shift = 0;
  if (i < s.size()) {
    const char u = s[i++];
    shift = (u == 'K' || u == 'k') ? 10 : (u == 'M' || u == 'm') ? 20 : (u == 'G' || u == 'g') ? 30 : -1;
    if (shift < 0 || i != s.size()) return false;
  }
  if (shift && v > (UINT64_MAX >> shift)) return false;
  *out = v << shift;
  return *out > 0;
}

// A decimal integer in [lo, hi] filling the whole string.
bool parse_int(const std::string& s, long lo, long hi, long* out) {
  if (s.empty() || s.size() > 18) return false;
  char* end = nullptr;
  const long v = std::strtol(s.c_str(), &end, 10);
  if (!end || *end != '\0' || v < lo || v > hi) return false;
  *out = v;
  return true;
}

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

int parse_winograd_m(const std::string& s, const std::string& what) {
  if (s == "2") return 2;
  if (s == "4") return 4;
  throw InputError(what + "='" + s + "': expected 2 or 4");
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

}  // namespace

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
  if (o.winograd_layout < 0 || o.winograd_layout > 2)
    throw InputError("Winograd layout " + std::to_string(o.winograd_layout) +
                     ": expected 0 (device default), 1 (cpu) or 2 (gpu)");
  if (o.conv3d_map < 0 || o.conv3d_map > 3)
    throw InputError("conv3d map " + std::to_string(o.conv3d_map) +
                     ": expected 0 (device default), 1 (rows), 2 (linear) or 3 (interleaved)");
  if ((o.conv3d_lw || o.conv3d_lc) && (o.conv3d_lw < 1 || o.conv3d_lw > 256 || o.conv3d_lc < 1 || o.conv3d_lc > 64))
    throw InputError("conv3d local size " + std::to_string(o.conv3d_lw) + "x" + std::to_string(o.conv3d_lc) +
                     ": expected lw 1..256 and lc 1..64 (or 0x0 for the default)");
  if (o.conv3d_head < 0 || o.conv3d_head > 2)
    throw InputError("conv3d head " + std::to_string(o.conv3d_head) + ": expected 0 (device default), 1 (off) or 2 (on)");
  if (o.conv3d_stage < 0 || o.conv3d_stage > 2)
    throw InputError("conv3d stage " + std::to_string(o.conv3d_stage) + ": expected 0 (device default), 1 (off) or 2 (on)");
  if (o.conv2d_dense_map < 0 || o.conv2d_dense_map > 2)
    throw InputError("conv2d dense map " + std::to_string(o.conv2d_dense_map) +
                     ": expected 0 (device default), 1 (pixels) or 2 (channels)");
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

  // 2) The environment: overrides of the fields above, and the variables of the test aids.
  auto env = [](const char* name) -> const char* { return std::getenv(name); };
  auto set = [&](const char* name) -> const char* {
    const char* e = env(name);
    return e && *e ? e : nullptr;
  };
  if (const char* e = env("DVANET_CL_CACHE_DIR")) cache = *e ? e : "off";
  if (const char* e = set("DVANET_TUNING")) s.tuning_file = e;
  if (const char* e = set("DVANET_CONV3D")) s.ops.conv3d_path = parse_conv3d_path(e, "DVANET_CONV3D");
  if (const char* e = set("DVANET_WINOGRAD_M")) s.ops.winograd_m = parse_winograd_m(e, "DVANET_WINOGRAD_M");
  if (const char* e = set("DVANET_WINOGRAD_LAYOUT")) {
    const std::string v = e;
    if (v != "cpu" && v != "gpu") throw InputError("DVANET_WINOGRAD_LAYOUT='" + v + "': expected cpu or gpu");
    s.ops.winograd_layout = v == "cpu" ? 1 : 2;
  }
  if (const char* e = set("DVANET_CONV3D_MAP")) {
    const std::string v = e;
    if (v != "rows" && v != "linear" && v != "interleaved")
      throw InputError("DVANET_CONV3D_MAP='" + v + "': expected rows, linear or interleaved");
    s.ops.conv3d_map = v == "rows" ? 1 : v == "linear" ? 2 : 3;
  }
  if (const char* e = set("DVANET_CONV3D_LOCAL")) {
    const std::string v = e;
    const auto x = v.find('x');
    long a = 0, b = 0;
    if (x == std::string::npos || !parse_int(v.substr(0, x), 1, 256, &a) || !parse_int(v.substr(x + 1), 1, 64, &b))
      throw InputError("DVANET_CONV3D_LOCAL='" + v + "': expected <lw>x<lc> with lw 1..256 and lc 1..64 (e.g. 16x4)");
    s.ops.conv3d_lw = int(a);
    s.ops.conv3d_lc = int(b);
  }
  if (const char* e = set("DVANET_CONV3D_HEAD")) {
    const std::string v = e;
    if (v != "off" && v != "on") throw InputError("DVANET_CONV3D_HEAD='" + v + "': expected off or on");
    s.ops.conv3d_head = v == "off" ? 1 : 2;
  }
  if (const char* e = set("DVANET_CONV3D_STAGE")) {
    const std::string v = e;
    if (v != "off" && v != "on") throw InputError("DVANET_CONV3D_STAGE='" + v + "': expected off or on");
    s.ops.conv3d_stage = v == "off" ? 1 : 2;
  }
  if (const char* e = set("DVANET_CONV2D_DENSE")) {
    const std::string v = e;
    if (v != "pixels" && v != "channels")
      throw InputError("DVANET_CONV2D_DENSE='" + v + "': expected pixels or channels");
    s.ops.conv2d_dense_map = v == "pixels" ? 1 : 2;
  }
  if (const char* e = set("DVANET_CONV2D")) s.ops.conv2d_path = parse_conv2d_path(e, "DVANET_CONV2D");
  if (const char* e = set("DVANET_CONV3D_TILE")) parse_conv3d_tile(e, "DVANET_CONV3D_TILE", s.ops);
  if (const char* e = set("DVANET_CONV2D_VEC")) parse_conv2d_vec(e, "DVANET_CONV2D_VEC", s.ops);
  if (const char* e = set("DVANET_LOCAL_MEM_LIMIT")) {
    if (!parse_bytes(e, &s.ops.local_mem_limit) || s.ops.local_mem_limit == 0)
      throw InputError(std::string("DVANET_LOCAL_MEM_LIMIT='") + e + "': expected a positive size in bytes (suffix K, M or G)");
  }
  if (const char* e = set("DVANET_DEVICE_MEM_LIMIT")) parse_mem_limit(e, "DVANET_DEVICE_MEM_LIMIT", s);
  if (const char* e = set("DVANET_CL_DEFER_RELEASE")) {
    const std::string v = e;
    if (v != "0" && v != "1") throw InputError("DVANET_CL_DEFER_RELEASE='" + v + "': expected 0 or 1");
    s.defer_release = v == "1";
  }
  if (const char* e = set("DVANET_HUGE_PAGES")) {
    const std::string v = e;
    if (v != "auto" && v != "0" && v != "1") throw InputError("DVANET_HUGE_PAGES='" + v + "': expected auto, 0 or 1");
    s.huge_pages = v == "auto" ? -1 : v == "1" ? 1 : 0;
  }
  if (const char* e = set("DVANET_DEVICE_PROFILE")) s.device_profile = find_device_profile(e, "DVANET_DEVICE_PROFILE").name;
  if (const char* e = set("DVANET_DUMP_PROGRAMS")) s.dump_programs = e;
  if (const char* e = set("DVANET_FAULT_INJECT")) parse_fault(e, "DVANET_FAULT_INJECT", s);
  if (const char* e = set("DVANET_PRECISION")) s.precision = parse_precision(e, "DVANET_PRECISION");
  // The CLBlast conv3d path multiplies float32 matrices: it cannot read half volumes.
  if (s.precision == Precision::FP16 && s.ops.conv3d_path == Conv3dPath::CLBlast)
    throw InputError("precision fp16 cannot run the conv3d path clblast (CLBlast SGEMM is float32 only): use auto, "
                     "direct or winograd, or precision fp32");

  // The cache directory: "off" / "0" none; "" the XDG base-directory default.
  if (cache == "off" || cache == "0") {
    s.cache_dir.clear();
  } else if (!cache.empty()) {
    s.cache_dir = cache;
  } else if (const char* x = set("XDG_CACHE_HOME")) {
    s.cache_dir = std::string(x) + "/dvanet-cl";
  } else if (const char* h = set("HOME")) {
    s.cache_dir = std::string(h) + "/.cache/dvanet-cl";
  }
  return s;
}

}  // namespace dvanet::rt
