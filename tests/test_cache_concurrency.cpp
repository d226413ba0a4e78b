// The on-disk program cache used by several processes at once (issue 19): processes started together
// on an empty cache directory all succeed and leave one valid entry per program and no temporary;
// a truncated or corrupted entry is detected and rebuilt; a cache directory that cannot be written
// means "no cache" with exactly one warning. (Several Contexts of one process on threads:
// tests/test_threads.cpp.) The processes are this test binary itself, running the skipped case
// "cache child" (a helper, not a check of its own), which builds the test suite's small program
// runtime_test with three option sets through the cache that DVANET_CL_CACHE_DIR names.
#include <chrono>
#include <cstring>
#include <filesystem>
#include <thread>

#include "runtime/program_cache.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;

namespace {

const char* kOpts[] = {"-DSCALE=21.0f", "-DSCALE=22.0f", "-DSCALE=23.0f"};

std::string self_exe() {
  char buf[4096];
  const ssize_t n = ::readlink("/proc/self/exe", buf, sizeof buf - 1);
  REQUIRE(n > 0);
  return std::string(buf, size_t(n));
}

// Starts the child case with the cache in `dir`; while DIR.wait exists it waits before it builds.
pid_t start_child(const std::string& dir, const std::string& log) {
  return dvt::spawn({self_exe(), "--no-skip", "--test-case=cache child*"}, log, {"DVANET_CL_CACHE_DIR=" + dir});
}

// Each entry of `dir`: a valid cache file (magic, key, binary and its checksum, read back with the
// key it holds), counted; any other file (a temporary) counted apart.
void count_entries(const fs::path& dir, int* valid, int* other) {
  *valid = *other = 0;
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string bytes = dvt::slurp(e.path().string());
    uint64_t klen = 0;
    std::vector<unsigned char> bin;
    if (bytes.size() > 16) std::memcpy(&klen, bytes.data() + 8, 8);
    const bool ok = e.path().extension() == ".bin" && klen > 0 && klen < bytes.size() &&
                    dvanet::rt::read_cache(e.path().string(), bytes.substr(16, size_t(klen)), bin);
    (ok ? *valid : *other) += 1;
  }
}

int run_child(const std::string& dir, const std::string& log) {
  return dvt::wait_exit(start_child(dir, log));
}

}  // namespace

// The helper each process runs (skipped in the normal run: it is started by the cases below).
TEST_CASE("cache child: builds runtime_test with three option sets through the cache of DVANET_CL_CACHE_DIR" *
          doctest::skip()) {
  const auto s = dvt::settings();  // settings_for(): the cache dir of DVANET_CL_CACHE_DIR
  REQUIRE(!s.cache_dir.empty());
  while (fs::exists(s.cache_dir + ".wait")) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  auto c = dvt::make_context(s);
  for (const char* o : kOpts) {
    cl_kernel k = c->kernel("runtime_test", "add_scaled", o);
    auto a = c->from_host(std::vector<float>(8, 1.0f), {8}, "a");
    auto b = c->from_host(std::vector<float>(8, 1.0f), {8}, "b");
    auto out = c->tensor({8}, "out");
    dvanet::rt::set_args(k, "t", a, b, out, 8);
    c->launch(k, {8}, {}, "t");
    for (float v : c->to_host(out)) REQUIRE(v == 1.0f + float(std::atof(o + 8)));
  }
  std::printf("compiled %d\n", c->programs_compiled());
}

TEST_CASE("processes started together on an empty cache all succeed and leave a consistent cache") {
  constexpr int kProcs = 4;
  dvt::TempDir d("dvanet_cache_procs");
  const std::string dir = d / "cache";
  dvt::write_file(dir + ".wait", "");
  std::vector<pid_t> pids;
  for (int i = 0; i < kProcs; ++i) pids.push_back(start_child(dir, d / ("child" + std::to_string(i) + ".log")));
  std::this_thread::sleep_for(std::chrono::milliseconds(500));  // all started and waiting
  fs::remove(dir + ".wait");  // go
  for (int i = 0; i < kProcs; ++i) {
    const int rc = dvt::wait_exit(pids[size_t(i)]);
    CHECK_MESSAGE(rc == 0, "child " << i << ": " << dvt::slurp(d / ("child" + std::to_string(i) + ".log")));
  }
  int valid = 0, other = 0;
  count_entries(dir, &valid, &other);
  CHECK(valid == 3);  // one per option set
  CHECK(other == 0);  // no temporary left, nothing half-written
  // A later process loads all three and compiles none.
  const std::string log = d / "warm.log";
  REQUIRE(run_child(dir, log) == 0);
  CHECK(dvt::slurp(log).find("compiled 0\n") != std::string::npos);
}

TEST_CASE("a truncated or corrupted cache entry is detected, rebuilt and rewritten") {
  dvt::TempDir d("dvanet_cache_corrupt");
  const std::string dir = d / "cache";
  REQUIRE(run_child(dir, d / "cold.log") == 0);
  CHECK(dvt::slurp(d / "cold.log").find("compiled 3\n") != std::string::npos);
  std::vector<fs::path> entries;
  for (const auto& e : fs::directory_iterator(dir)) entries.push_back(e.path());
  std::sort(entries.begin(), entries.end());
  REQUIRE(entries.size() == 3);
  std::string b0 = dvt::slurp(entries[0].string()), b1 = dvt::slurp(entries[1].string());
  dvt::write_file(entries[0].string(), b0.substr(0, b0.size() / 2));  // truncated
  b1[b1.size() / 2] = char(b1[b1.size() / 2] ^ 0x40);                 // one bit of the binary flipped
  dvt::write_file(entries[1].string(), b1);
  // The temporary of a process killed while it wrote an entry (pid 999999999 exists on no system)
  // is removed when the next Context opens the cache.
  dvt::write_file(entries[2].string() + ".tmp.999999999.0", b0.substr(0, 10));
  REQUIRE(run_child(dir, d / "again.log") == 0);
  CHECK_FALSE(fs::exists(entries[2].string() + ".tmp.999999999.0"));
  CHECK(dvt::slurp(d / "again.log").find("compiled 2\n") != std::string::npos);  // the two damaged ones
  int valid = 0, other = 0;
  count_entries(dir, &valid, &other);
  CHECK(valid == 3);
  CHECK(other == 0);
}

TEST_CASE("a cache directory that cannot be written: no cache, one warning, the builds succeed") {
  // The tests run as root, for whom a chmod'ed read-only directory is still writable; a directory
  // path below a regular file fails for every user (ENOTDIR from mkdir and open).
  dvt::TempDir d("dvanet_cache_ro");
  dvt::write_file(d / "file", "a regular file");
  const std::string dir = d / "file/cache", log = d / "ro.log";
  REQUIRE(run_child(dir, log) == 0);
  const std::string out = dvt::slurp(log);
  INFO(out);
  CHECK(out.find("compiled 3\n") != std::string::npos);
  size_t warnings = 0;
  for (size_t p = out.find("warning: cannot write the program cache"); p != std::string::npos;
       p = out.find("warning: cannot write the program cache", p + 1))
    ++warnings;
  CHECK(warnings == 1);  // three programs, one warning
  CHECK(out.find("Not a directory") != std::string::npos);
}
