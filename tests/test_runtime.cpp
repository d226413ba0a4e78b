// The runtime layer: device listing, buffers and limits, kernel builds and the on-disk program
// cache, typed errors and fault injection.
#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>

#include "test_util.hpp"

using dvanet::rt::Context;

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
    Context c(9999);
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
  const fs::path dir = fs::temp_directory_path() / ("dvanet_cache_test_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  setenv("DVANET_CL_CACHE_DIR", dir.c_str(), 1);
  {
    Context c1(dvt::ctx().info().index);
    c1.kernel("runtime_test", "add_scaled", "-DSCALE=5.0f");
    CHECK(c1.programs_compiled() == 1);
  }
  {
    Context c2(dvt::ctx().info().index);
    c2.kernel("runtime_test", "add_scaled", "-DSCALE=5.0f");
    CHECK(c2.programs_compiled() == 0);  // loaded from the cache: a second process compiles nothing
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
    Context c3(dvt::ctx().info().index);
    cl_kernel k = c3.kernel("runtime_test", "add_scaled", "-DSCALE=5.0f");
    CHECK(c3.programs_compiled() == 1);  // the corrupt entry was rebuilt, not trusted
    auto a = c3.from_host(std::vector<float>(4, 1.0f), {4}, "a");
    auto b = c3.from_host(std::vector<float>(4, 1.0f), {4}, "b");
    auto out = c3.tensor({4}, "out");
    dvanet::rt::set_args(k, "t", a, b, out, 4);
    c3.launch(k, {4}, {}, "t");
    CHECK(c3.to_host(out)[3] == doctest::Approx(6.0f));
  }
  unsetenv("DVANET_CL_CACHE_DIR");
  fs::remove_all(dir);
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
