// The runtime layer: device listing, buffers and limits, kernel builds and the on-disk program
// cache, typed errors and fault injection, and the settings (rt::settings_for with its DVANET_*
// environment overrides: the one test of this suite that sets environment variables).
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <set>
#include <sstream>
#include <fstream>
#include <string>
#include <utility>
#include <vector>

#include "io/image.hpp"
#include "test_util.hpp"

using dvanet::rt::Context;

TEST_CASE("the library's version is the package's: 2.1.0") {
  // One version everywhere (CMakeLists.txt project(), dvanet::version(), the CMake package version file,
  // the .deb; tools/package/check_install.sh and check_deb.sh check the last two against CMake's).
  CHECK(std::string(dvanet::version()) == "2.1.0");
}

TEST_CASE("list_devices numbers every device and the test device exists") {
  auto devs = dvanet::list_devices();
  REQUIRE(!devs.empty());
  for (size_t i = 0; i < devs.size(); ++i) {
    CHECK(devs[i].index == int(i));
    CHECK(!devs[i].name.empty());
    CHECK(devs[i].global_mem > 0);
    CHECK(devs[i].max_alloc > 0);
  }
}

TEST_CASE("an out-of-range device index names the valid devices") {
  try {
    Context c(9999, dvt::settings());
    FAIL("no exception");
  } catch (const dvanet::InputError& e) {
    CHECK(std::string(e.what()).find("device index 9999 is out of range") != std::string::npos);
    CHECK(std::string(e.what()).find("0: ") != std::string::npos);
  }
}

TEST_CASE("buffers round-trip and live bytes are tracked") {
  auto& c = dvt::ctx();
  const auto before = c.live_bytes();
  {
    auto v = dvt::randn(1000, 1);
    auto t = c.from_host(v, {10, 100}, "roundtrip");
    CHECK(c.live_bytes() == before + 4000);
    CHECK(c.to_host(t) == v);
  }
  CHECK(c.live_bytes() == before);
}

// Settings::huge_pages: a buffer of 4 MiB or more is a CL_MEM_USE_HOST_PTR buffer inside 2 MiB-aligned
// host memory (memory.cpp; its start skewed by a few odd multiples of the base alignment, never
// more than 16 * 9 units) on every CPU device with On, on Intel's CPU runtime with Auto; smaller
// ones, GPUs and Off get the runtime's own memory. Data round-trip either way, the handles are released.
TEST_CASE("huge-page buffers: host-backed on CPU devices from 4 MiB, round-trip, released") {
  const long live0 = dvanet::rt::live_mem_objects();
  for (const dvanet::rt::Toggle mode : {dvanet::rt::Toggle::On, dvanet::rt::Toggle::Off, dvanet::rt::Toggle::Auto}) {
    auto s = dvt::settings();
    s.huge_pages = mode;
    dvanet::rt::Context c(dvt::test_device_index(), s);
    const bool cpu = c.limits().is_cpu, intel = c.info().platform.find("Intel") != std::string::npos;
    const bool huge = mode == dvanet::rt::Toggle::On || (mode == dvanet::rt::Toggle::Auto && intel);
    for (const size_t n : {size_t(1) << 20, (size_t(5) << 20) / 4 + 3}) {  // 4 MiB and 5 MiB + 12 bytes
      CAPTURE(int(mode));
      CAPTURE(n);
      auto v = dvt::randn(n, 7);
      auto t = c.from_host(v, {int(n)}, "huge-page test");
      cl_mem_flags flags = 0;
      void* host = nullptr;
      REQUIRE(clGetMemObjectInfo(t.mem(), CL_MEM_FLAGS, sizeof flags, &flags, nullptr) == CL_SUCCESS);
      REQUIRE(clGetMemObjectInfo(t.mem(), CL_MEM_HOST_PTR, sizeof host, &host, nullptr) == CL_SUCCESS);
      const bool backed = (flags & CL_MEM_USE_HOST_PTR) != 0;
      CHECK(backed == (huge && cpu && n * 4 >= (size_t(4) << 20)));
      if (backed) {
        const uintptr_t unit = std::max<uintptr_t>(128, c.limits().base_align);
        const uintptr_t a = reinterpret_cast<uintptr_t>(host);
        CHECK(a % unit == 0);
        CHECK(a % (uintptr_t(2) << 20) < 16 * 9 * unit);  // the skew inside the 2 MiB-aligned block
      }
      CHECK(c.to_host(t) == v);
    }
    auto small = c.from_host(dvt::randn(1000, 3), {1000}, "small");
    cl_mem_flags flags = 0;
    REQUIRE(clGetMemObjectInfo(small.mem(), CL_MEM_FLAGS, sizeof flags, &flags, nullptr) == CL_SUCCESS);
    CHECK((flags & CL_MEM_USE_HOST_PTR) == 0);
  }
  CHECK(dvanet::rt::live_mem_objects() == live0);
}

TEST_CASE("allocations above CL_DEVICE_MAX_MEM_ALLOC_SIZE are refused with numbers") {
  auto& c = dvt::ctx();
  const size_t too_big = size_t(c.limits().max_alloc) + 1;
  try {
    c.alloc(too_big, "huge volume");
    FAIL("no exception");
  } catch (const dvanet::DeviceLimitError& e) {
    const std::string m = e.what();
    CHECK(m.find("huge volume") != std::string::npos);
    CHECK(m.find("CL_DEVICE_MAX_MEM_ALLOC_SIZE") != std::string::npos);
    CHECK(m.find(std::to_string(too_big)) != std::string::npos);
  }
}

TEST_CASE("a kernel from the embedded test program runs and guards its range") {
  auto& c = dvt::ctx();
  cl_kernel k = c.kernel("runtime_test", "add_scaled", "-DSCALE=3.0f");
  auto a = c.from_host(std::vector<float>(37, 1.0f), {37}, "a");
  auto b = c.from_host(std::vector<float>(37, 2.0f), {37}, "b");
  auto out = c.tensor({37}, "out");
  const int n = 37;
  dvanet::rt::set_args(k, "add_scaled", a, b, out, n);
  c.launch(k, {37}, {16}, "add_scaled 37");  // rounded up to 48 work-items: the kernel must guard
  auto v = c.to_host(out);
  for (int i = 0; i < n; ++i) CHECK(v[i] == doctest::Approx(7.0f));
}

TEST_CASE("a failed build carries the build log") {
  auto& c = dvt::ctx();
  try {
    c.kernel("runtime_test", "add_scaled", "-DBREAK_BUILD=1");
    FAIL("no exception");
  } catch (const dvanet::BuildError& e) {
    CHECK(std::string(e.what()).find("runtime_test") != std::string::npos);
    CHECK(!e.log().empty());
  }
}

TEST_CASE("program binaries are cached on disk and a corrupt entry is rebuilt") {
  namespace fs = std::filesystem;
  const dvt::TempDir tmp("dvanet_cache_test");
  const fs::path& dir = tmp.path;
  auto s = dvt::settings();
  s.cache_dir = dir.string();
  {
    auto c1 = dvt::make_context(s);
    c1->kernel("runtime_test", "add_scaled", "-DSCALE=5.0f");
    CHECK(c1->programs_compiled() == 1);
  }
  {
    auto c2 = dvt::make_context(s);
    c2->kernel("runtime_test", "add_scaled", "-DSCALE=5.0f");
    CHECK(c2->programs_compiled() == 0);  // loaded from the cache: a second process compiles nothing
  }
  int files = 0;
  for (auto& e : fs::directory_iterator(dir)) {
    ++files;
    // Corrupt the entry: flip bytes in the middle.
    std::fstream f(e.path(), std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(64);
    f.write("garbage!", 8);
  }
  CHECK(files == 1);
  {
    auto c3 = dvt::make_context(s);
    cl_kernel k = c3->kernel("runtime_test", "add_scaled", "-DSCALE=5.0f");
    CHECK(c3->programs_compiled() == 1);  // the corrupt entry was rebuilt, not trusted
    auto a = c3->from_host(std::vector<float>(4, 1.0f), {4}, "a");
    auto b = c3->from_host(std::vector<float>(4, 1.0f), {4}, "b");
    auto out = c3->tensor({4}, "out");
    dvanet::rt::set_args(k, "t", a, b, out, 4);
    c3->launch(k, {4}, {}, "t");
    CHECK(c3->to_host(out)[3] == doctest::Approx(6.0f));
  }
}

TEST_CASE("fault injection makes the n-th OpenCL call fail with the chosen status, naming the call") {
  auto& c = dvt::ctx();
  auto t = c.tensor({8}, "fault buffer");
  dvanet::rt::set_fault_injection(1, CL_OUT_OF_RESOURCES);
  try {
    c.finish("layer volume_agg.0");
    FAIL("no exception");
  } catch (const dvanet::ClError& e) {
    CHECK(e.status() == CL_OUT_OF_RESOURCES);
    CHECK(std::string(e.what()) == "clFinish failed with CL_OUT_OF_RESOURCES (-5) in layer volume_agg.0");
  }
  c.finish("after the fault");  // injection is one-shot
}

TEST_CASE("the test suite's kernels are not part of the library; a library program name cannot be added") {
  Context c(dvt::test_device_index(), dvt::settings());  // without add_programs
  try {
    c.kernel("runtime_test", "add_scaled", "-DSCALE=3.0f");
    FAIL("no exception");
  } catch (const dvanet::DeviceError& e) {
    CHECK(std::string(e.what()).find("no embedded OpenCL program named 'runtime_test'") != std::string::npos);
  }
  CHECK_THROWS_AS(c.add_programs({{"conv3d_rows", "__kernel void f() {}"}}), dvanet::DeviceError);
}

TEST_CASE("Settings::fault_at arms fault injection when the Context is constructed") {
  auto s = dvt::settings();
  s.fault_at = 1;
  s.fault_status = CL_INVALID_VALUE;
  try {
    Context c(dvt::test_device_index(), s);
    FAIL("no exception");
  } catch (const dvanet::ClError& e) {
    CHECK(e.status() == CL_INVALID_VALUE);
    CHECK(e.call() == "clGetPlatformIDs");  // the Context's first checked call
  }
  s.fault_at = 0;
  Context ok(dvt::test_device_index(), s);
  CHECK(ok.settings().fault_at == 0);
}

// ---------------------------------------------------------------- settings and the environment

namespace {
// The variables rt::settings_for reads (its table, and the cache directory's fallbacks), cleared for
// the scope of the test and restored at its end.
std::vector<std::string> settings_vars() {
  std::vector<std::string> v = {"XDG_CACHE_HOME", "HOME"};
  for (const auto& e : dvanet::rt::env_settings())
    if (e.apply) v.push_back(e.name);
  return v;
}
struct ClearedEnvironment {
  std::vector<std::pair<std::string, std::string>> saved;
  ClearedEnvironment() {
    for (const auto& n : settings_vars()) {
      if (const char* v = std::getenv(n.c_str())) saved.emplace_back(n, v);
      unsetenv(n.c_str());
    }
  }
  ~ClearedEnvironment() {
    for (const auto& n : settings_vars()) unsetenv(n.c_str());
    for (const auto& kv : saved) setenv(kv.first.c_str(), kv.second.c_str(), 1);
  }
};
void set(const char* n, const char* v) { setenv(n, v, 1); }

// settings_for(o) must throw InputError naming `var` and containing `accepted`.
void check_refused(const dvanet::ModelOptions& o, const std::string& var, const std::string& value,
                   const std::string& accepted) {
  INFO(var << "='" << value << "'");
  try {
    (void)dvanet::rt::settings_for(o);
    FAIL("no exception");
  } catch (const dvanet::InputError& e) {
    const std::string m = e.what();
    INFO(m);
    CHECK(m.find(var) != std::string::npos);
    CHECK(m.find(accepted) != std::string::npos);
  }
}
}  // namespace

TEST_CASE("settings_for: ModelOptions fields, the DVANET_* overrides, invalid values named with the accepted ones") {
  namespace rt = dvanet::rt;
  using dvanet::ModelOptions;
  ClearedEnvironment env;
  const ModelOptions def;

  // Defaults; the cache directory follows the XDG base-directory rules.
  set("XDG_CACHE_HOME", "/tmp/xdg");
  set("HOME", "/tmp/home");
  rt::Settings s = rt::settings_for(def);
  CHECK(s.cache_dir == "/tmp/xdg/dvanet-cl");
  CHECK(s.tuning_file.empty());
  CHECK(s.ops.conv3d_path == rt::Conv3dPath::Auto);
  CHECK(s.ops.conv2d_path == rt::Conv2dPath::Auto);  // the per-layer table (direct without one)
  CHECK(s.ops.winograd_m == 2);
  CHECK((s.ops.conv3d_cob == 0 && s.ops.conv3d_xb == 0 && s.ops.conv2d_vw == 0 && s.ops.conv2d_xv == 0));
  CHECK((s.mem_limit_global == 0 && s.mem_limit_alloc == 0 && !s.defer_release && s.fault_at == 0));
  CHECK(s.huge_pages == rt::Toggle::Auto);
  unsetenv("XDG_CACHE_HOME");
  CHECK(rt::settings_for(def).cache_dir == "/tmp/home/.cache/dvanet-cl");
  unsetenv("HOME");
  CHECK(rt::settings_for(def).cache_dir.empty());

  // The ModelOptions fields.
  ModelOptions o;
  o.cache_dir = "/tmp/mine";
  o.tuning_file = "/tmp/tune.txt";
  o.conv3d_path = rt::Conv3dPath::Winograd;
  o.winograd_m = 4;
  o.conv2d_path = rt::Conv2dPath::CLBlast;
  s = rt::settings_for(o);
  CHECK(s.cache_dir == "/tmp/mine");
  CHECK(s.tuning_file == "/tmp/tune.txt");
  CHECK(s.ops.conv3d_path == rt::Conv3dPath::Winograd);
  CHECK(s.ops.winograd_m == 4);
  CHECK(s.ops.conv2d_path == rt::Conv2dPath::CLBlast);
  {
    ModelOptions off = o;
    off.cache_dir = "off";
    CHECK(rt::settings_for(off).cache_dir.empty());
    ModelOptions bad = o;
    bad.winograd_m = 3;
    CHECK_THROWS_WITH_AS(rt::settings_for(bad), doctest::Contains("ModelOptions::winograd_m"), dvanet::InputError);
  }

  // An empty variable is an unset one: the fields stay.
  for (const char* n : {"DVANET_TUNING", "DVANET_CONV3D", "DVANET_WINOGRAD_M", "DVANET_CONV2D", "DVANET_CONV3D_TILE",
                        "DVANET_CONV2D_VEC", "DVANET_DEVICE_MEM_LIMIT", "DVANET_CL_DEFER_RELEASE", "DVANET_FAULT_INJECT"})
    set(n, "");
  s = rt::settings_for(o);
  CHECK(s.tuning_file == "/tmp/tune.txt");
  CHECK(s.ops.conv3d_path == rt::Conv3dPath::Winograd);
  CHECK(s.ops.winograd_m == 4);
  CHECK(s.ops.conv2d_path == rt::Conv2dPath::CLBlast);
  CHECK((s.ops.conv3d_cob == 0 && s.ops.conv2d_vw == 0 && s.mem_limit_global == 0 && s.fault_at == 0));

  // The overrides win over the fields.
  set("DVANET_CL_CACHE_DIR", "/tmp/env-cache");
  set("DVANET_TUNING", "off");
  set("DVANET_CONV3D", "clblast");
  set("DVANET_WINOGRAD_M", "2");
  set("DVANET_CONV2D", "direct");
  set("DVANET_CONV3D_TILE", "8x6");
  set("DVANET_CONV2D_VEC", "1,4");
  set("DVANET_DEVICE_MEM_LIMIT", "2G:64K");
  set("DVANET_CL_DEFER_RELEASE", "1");
  set("DVANET_FAULT_INJECT", "12:CL_INVALID_VALUE");
  s = rt::settings_for(o);
  CHECK(s.cache_dir == "/tmp/env-cache");
  CHECK(s.tuning_file == "off");
  CHECK(s.ops.conv3d_path == rt::Conv3dPath::CLBlast);
  CHECK(s.ops.winograd_m == 2);
  CHECK(s.ops.conv2d_path == rt::Conv2dPath::Direct);
  CHECK((s.ops.conv3d_cob == 8 && s.ops.conv3d_xb == 6));
  CHECK((s.ops.conv2d_vw == 1 && s.ops.conv2d_xv == 4));
  CHECK(s.mem_limit_global == uint64_t(2) << 30);
  CHECK(s.mem_limit_alloc == 65536);
  CHECK(s.defer_release);
  CHECK(s.fault_at == 12);
  CHECK(s.fault_status == CL_INVALID_VALUE);
  for (const char* off : {"off", "0", ""}) {
    set("DVANET_CL_CACHE_DIR", off);
    CHECK(rt::settings_for(o).cache_dir.empty());
  }
  set("DVANET_FAULT_INJECT", "5");
  CHECK(rt::settings_for(o).fault_status == CL_OUT_OF_RESOURCES);
  set("DVANET_FAULT_INJECT", "3:-42");
  CHECK(rt::settings_for(o).fault_status == -42);
  set("DVANET_FAULT_INJECT", "0");
  CHECK(rt::settings_for(o).fault_at == 0);
  set("DVANET_CL_DEFER_RELEASE", "0");
  CHECK(!rt::settings_for(o).defer_release);
  set("DVANET_HUGE_PAGES", "0");
  CHECK(rt::settings_for(o).huge_pages == rt::Toggle::Off);
  set("DVANET_HUGE_PAGES", "1");
  CHECK(rt::settings_for(o).huge_pages == rt::Toggle::On);
  set("DVANET_HUGE_PAGES", "auto");
  CHECK(rt::settings_for(o).huge_pages == rt::Toggle::Auto);
  // The direct conv3d's mapping, work-group, staging and head kernel (issue 21).
  set("DVANET_CONV3D_MAP", "interleaved");
  set("DVANET_CONV3D_LOCAL", "32x4");
  set("DVANET_CONV3D_STAGE", "on");
  set("DVANET_CONV3D_HEAD", "off");
  s = rt::settings_for(o);
  CHECK(s.ops.conv3d_map == rt::Conv3dMap::Interleaved);
  CHECK((s.ops.conv3d_lw == 32 && s.ops.conv3d_lc == 4));
  CHECK(s.ops.conv3d_stage == rt::Toggle::On);
  CHECK(s.ops.conv3d_head == rt::Toggle::Off);
  set("DVANET_CONV3D_STAGE", "off");
  set("DVANET_CONV3D_HEAD", "on");
  s = rt::settings_for(o);
  CHECK((s.ops.conv3d_stage == rt::Toggle::Off && s.ops.conv3d_head == rt::Toggle::On));
  for (const char* n : {"DVANET_CONV3D_MAP", "DVANET_CONV3D_LOCAL", "DVANET_CONV3D_STAGE", "DVANET_CONV3D_HEAD"}) unsetenv(n);
  // The dense conv2d's variant (pixel lanes / channel vectors).
  CHECK(rt::settings_for(o).ops.conv2d_dense_map == rt::DenseMap::Auto);  // the device's default
  set("DVANET_CONV2D_DENSE", "pixels");
  CHECK(rt::settings_for(o).ops.conv2d_dense_map == rt::DenseMap::Pixels);
  set("DVANET_CONV2D_DENSE", "channels");
  CHECK(rt::settings_for(o).ops.conv2d_dense_map == rt::DenseMap::Channels);
  unsetenv("DVANET_CONV2D_DENSE");
  // The Winograd weight layout and the local-memory cap (a test aid: a GPU's limit on any device).
  CHECK(rt::settings_for(o).ops.winograd_layout == rt::WinogradLayout::Auto);  // the device's default
  set("DVANET_WINOGRAD_LAYOUT", "cpu");
  CHECK(rt::settings_for(o).ops.winograd_layout == rt::WinogradLayout::Cpu);
  set("DVANET_WINOGRAD_LAYOUT", "gpu");
  CHECK(rt::settings_for(o).ops.winograd_layout == rt::WinogradLayout::Gpu);
  unsetenv("DVANET_WINOGRAD_LAYOUT");
  CHECK(rt::settings_for(o).ops.local_mem_limit == 0);  // the device's own
  set("DVANET_LOCAL_MEM_LIMIT", "32768");
  CHECK(rt::settings_for(o).ops.local_mem_limit == 32768);
  set("DVANET_LOCAL_MEM_LIMIT", "48K");
  CHECK(rt::settings_for(o).ops.local_mem_limit == 48u * 1024);
  set("DVANET_LOCAL_MEM_LIMIT", "1M");
  CHECK(rt::settings_for(o).ops.local_mem_limit == 1u << 20);
  unsetenv("DVANET_LOCAL_MEM_LIMIT");
  set("DVANET_DEVICE_MEM_LIMIT", "999999999999999");
  s = rt::settings_for(o);
  CHECK(s.mem_limit_global == 999999999999999ull);
  CHECK(s.mem_limit_alloc == 0);

  // The overrides reach a Context made with them: memory caps only lower the device's limits.
  {
    set("DVANET_DEVICE_MEM_LIMIT", "999999999999999");  // above the device: unchanged
    set("DVANET_FAULT_INJECT", "0");
    const auto real = Context(dvt::test_device_index(), dvt::settings()).limits();
    set("DVANET_DEVICE_MEM_LIMIT", "2G:64K");
    Context c(dvt::test_device_index(), dvt::settings());
    CHECK(c.limits().global_mem == std::min<uint64_t>(real.global_mem, uint64_t(2) << 30));
    CHECK(c.limits().max_alloc == 65536);
    CHECK(c.info().max_alloc == 65536);
    CHECK(c.settings().defer_release == false);
  }
  for (const auto& n : settings_vars()) unsetenv(n.c_str());

  // Invalid values: InputError naming the variable and the accepted values.
  const struct {
    const char* var;
    std::vector<const char*> values;
    const char* accepted;
  } bad[] = {
      {"DVANET_CONV3D", {"gemm", "Direct", " auto"}, "expected auto, direct, winograd or clblast"},
      {"DVANET_CONV2D", {"fast", "Auto", " auto"}, "expected auto, direct or clblast"},
      {"DVANET_WINOGRAD_M", {"3", "4x", "0"}, "expected 2 or 4"},
      {"DVANET_CONV3D_TILE", {"16x", "3x4", "16x4x", "x4", "16x33", "16"}, "cob 1, 4, 8 or 16 and xb 1..32"},
      {"DVANET_CONV2D_VEC", {"2,1", "1,9", "1", "1,4,", "a,b"}, "VW 1, 4 or 8 and XV 1..8"},
      {"DVANET_DEVICE_MEM_LIMIT", {"lots", "12Q", "-5", "0", "1G:", ":1M", "99999999999999999999999"},
       "expected GLOBAL[:MAX_ALLOC] in bytes"},
      {"DVANET_CL_DEFER_RELEASE", {"yes", "2"}, "expected 0 or 1"},
      {"DVANET_HUGE_PAGES", {"on", "2", " 1", "Auto"}, "expected auto, 0 or 1"},
      {"DVANET_CONV3D_MAP", {"row", "Interleaved", "3"}, "expected rows, linear or interleaved"},
      {"DVANET_CONV3D_LOCAL", {"32", "0x1", "32x0", "257x1", "8x65", "8x1x"}, "expected <lw>x<lc> with lw 1..256 and lc 1..64"},
      {"DVANET_CONV3D_STAGE", {"1", "yes"}, "expected off or on"},
      {"DVANET_CONV3D_HEAD", {"1", "auto"}, "expected off or on"},
      {"DVANET_CONV2D_DENSE", {"pixel", "Channels", "2"}, "expected pixels or channels"},
      {"DVANET_FAULT_INJECT", {"abc", "3:NOPE", "3:5", "-1", "2:"}, "expected N[:STATUS]"},
      {"DVANET_WINOGRAD_LAYOUT", {"CPU", "gpus", "1"}, "expected cpu or gpu"},
      {"DVANET_LOCAL_MEM_LIMIT", {"0", "lots", "-1", "32Q", "99999999999999999999999"},
       "expected a positive size in bytes (suffix K, M or G)"},
  };
  for (const auto& b : bad)
    for (const char* v : b.values) {
      set(b.var, v);
      check_refused(def, b.var, v, b.accepted);
      unsetenv(b.var);
    }
}

TEST_CASE("a changed kernel source is never served from the cache: it is compiled and its new result used") {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("dvanet_cache_src_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  auto s = dvt::settings();
  s.cache_dir = dir.string();
  auto src = [](const char* expr) {
    return std::string("__kernel void f(__global float* out) { out[get_global_id(0)] = ") + expr + "; }\n";
  };
  auto result = [&](const std::string& source, int* compiled) {
    dvanet::rt::Context c(dvt::test_device_index(), s);
    c.add_programs({{"cache_probe", source}});
    cl_kernel k = c.kernel("cache_probe", "f");
    *compiled = c.programs_compiled();
    auto out = c.tensor({2}, "out");
    dvanet::rt::set_args(k, "f", out);
    c.launch(k, {2}, {}, "f");
    return c.to_host(out)[1];
  };
  int n = -1;
  CHECK(result(src("1.0f"), &n) == 1.0f);
  CHECK(n == 1);
  CHECK(result(src("1.0f"), &n) == 1.0f);
  CHECK(n == 0);  // the same source: from the cache
  CHECK(result(src("2.0f"), &n) == 2.0f);  // same program name and options, new source
  CHECK(n == 1);
  CHECK(result(src("1.0f"), &n) == 1.0f);  // the first entry is still valid
  CHECK(n == 0);
  fs::remove_all(dir);
}

TEST_CASE("every cl_mem the library creates is released: the live count returns to its baseline") {
  // A leaked buffer of ours would be invisible to LeakSanitizer (its memory belongs to the OpenCL
  // driver, whose allocations the suppressions cover); the library counts its own handles instead.
  const long base = dvanet::rt::live_mem_objects();
  {
    dvanet::ModelOptions o;
    o.device = dvt::test_device_index();
    o.weights = dvt::data_path("e2e/official/weights.ckpt");
    o.maxdisp = 64;
    dvanet::Model m(o);
    const auto l = dvanet::io::load_image_rgb8(dvt::data_path("e2e/official/left.png"));
    const auto r = dvanet::io::load_image_rgb8(dvt::data_path("e2e/official/right.png"));
    m.run(l, r);
    dvanet::RunOptions ro;
    ro.probability = true;
    m.run(l, r, ro);  // a second plan (with the probability volume) replaces the first
    MESSAGE("cl_mem objects alive during a run: " << dvanet::rt::live_mem_objects() - base);
    CHECK(dvanet::rt::live_mem_objects() > base + 100);
  }
  CHECK(dvanet::rt::live_mem_objects() == base);
  // and the count does see a buffer that outlives its owner's scope (so the check above can fail)
  auto c = dvt::make_context();
  auto* kept = new dvanet::rt::Buffer(c->alloc(64, "kept"));
  CHECK(dvanet::rt::live_mem_objects() == base + 1);
  delete kept;
  CHECK(dvanet::rt::live_mem_objects() == base);
}

TEST_CASE("settings_for: ModelOptions::precision, DVANET_PRECISION, and fp16 with the CLBlast conv3d path refused") {
  namespace rt = dvanet::rt;
  using dvanet::ModelOptions;
  using dvanet::Precision;
  ClearedEnvironment env;
  ModelOptions o;
  CHECK(rt::settings_for(o).precision == Precision::FP32);  // the default
  o.precision = Precision::FP16;
  CHECK(rt::settings_for(o).precision == Precision::FP16);
  set("DVANET_PRECISION", "");
  CHECK(rt::settings_for(o).precision == Precision::FP16);  // empty = unset
  set("DVANET_PRECISION", "fp32");
  CHECK(rt::settings_for(o).precision == Precision::FP32);  // the variable wins
  set("DVANET_PRECISION", "fp16");
  CHECK(rt::settings_for(ModelOptions{}).precision == Precision::FP16);
  set("DVANET_CONV3D", "clblast");
  check_refused(ModelOptions{}, "precision fp16", "fp16", "conv3d path clblast");
  unsetenv("DVANET_CONV3D");
  set("DVANET_PRECISION", "FP16");
  check_refused(ModelOptions{}, "DVANET_PRECISION", "FP16", "expected fp32 or fp16");
  unsetenv("DVANET_PRECISION");
  ModelOptions bad;
  bad.precision = static_cast<Precision>(7);
  check_refused(bad, "ModelOptions::precision", "7", "FP32 or FP16");
}

TEST_CASE("the README's settings table is generated from the one settings table, whole and row for row") {
  // README.md's table under "## Settings", from its header to the first blank line, equals
  // rt::settings_markdown() (made from rt::env_settings(), which settings_for applies): a variable
  // added, removed or documented differently in one place only fails here.
  const std::string path = std::string(DVANET_TEST_DATA_DIR) + "/../../README.md";
  std::ifstream f(path);
  REQUIRE_MESSAGE(f, "cannot read " << path);
  std::string line, table;
  bool in = false;
  while (std::getline(f, line)) {
    if (!in && line.rfind("| Variable | Values | Default |", 0) == 0) in = true;
    if (!in) continue;
    if (line.empty()) break;
    table += line + "\n";
  }
  const std::string want = dvanet::rt::settings_markdown();
  // The first differing line, with its number.
  std::istringstream a(table), b(want);
  std::string la, lb;
  int n = 0;
  while (true) {
    const bool ga = bool(std::getline(a, la)), gb = bool(std::getline(b, lb));
    ++n;
    if (!ga && !gb) break;
    if (!ga || !gb || la != lb) {
      FAIL_CHECK("table line " << n << ": README '" << (ga ? la : "<end>") << "' vs the settings table '"
                               << (gb ? lb : "<end>") << "' (regenerate it: dvanet::rt::settings_markdown())");
      break;
    }
  }
  // Every variable a row, each name once, each with its five cells.
  std::set<std::string> names;
  for (const auto& e : dvanet::rt::env_settings()) {
    CHECK(names.insert(e.name).second);
    CHECK(std::string(e.name).rfind("DVANET_", 0) == 0);
    CHECK(*e.values);
    CHECK(*e.default_value);
    CHECK(*e.doc);
    CHECK(*e.field);
  }
  CHECK(names.size() >= 21);
}
