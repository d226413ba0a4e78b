// Program builds: the embedded (and added) OpenCL sources, compiled once per (program, options) and
// kept in the on-disk cache of program binaries, keyed by platform, device, driver, options and
// source; and the kernels of those programs.
#include "runtime/program_cache.hpp"

#include <dirent.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <sstream>

#include "runtime/context.hpp"
#include "runtime/embedded.hpp"

namespace dvanet::rt {

uint64_t fnv1a(const std::string& s, uint64_t h) {
  for (unsigned char c : s) {
    h ^= c;
    h *= 1099511628211ull;
  }
  return h;
}
std::string hex(uint64_t v) {
  char b[17];
  std::snprintf(b, sizeof b, "%016llx", static_cast<unsigned long long>(v));
  return b;
}

bool mkdirs(const std::string& dir) {
  if (dir.empty()) return false;
  std::string cur;
  std::stringstream ss(dir);
  std::string part;
  if (dir[0] == '/') cur = "/";
  while (std::getline(ss, part, '/')) {
    if (part.empty()) continue;
    cur += part + "/";
    if (::mkdir(cur.c_str(), 0755) != 0 && errno != EEXIST) return false;
  }
  return true;
}

namespace {

// A cache directory that cannot be written (read-only, full, not a directory) means "no cache": the
// builds go on from source, with one warning per process however many entries fail.
std::atomic<bool> g_cache_warned{false};
void warn_unwritable(const std::string& dir, const std::string& why) noexcept {
  if (g_cache_warned.exchange(true)) return;
  std::fprintf(stderr, "dvanet-cl: warning: cannot write the program cache in %s (%s); compiled programs are not cached\n",
               dir.c_str(), why.c_str());
}

constexpr char kCacheMagic[8] = {'D', 'V', 'C', 'L', 'B', 'I', 'N', '1'};

std::string build_log(cl_program p, cl_device_id d) {
  size_t n = 0;
  clGetProgramBuildInfo(p, d, CL_PROGRAM_BUILD_LOG, 0, nullptr, &n);
  std::string log(n, '\0');
  if (n) clGetProgramBuildInfo(p, d, CL_PROGRAM_BUILD_LOG, n, log.data(), nullptr);
  while (!log.empty() && log.back() == '\0') log.pop_back();
  return log;
}

}  // namespace

bool read_cache(const std::string& path, const std::string& key, std::vector<unsigned char>& bin) {
  std::ifstream f(path, std::ios::binary);
  if (!f) return false;
  char magic[8];
  uint64_t klen = 0, blen = 0, sum = 0;
  if (!f.read(magic, 8) || std::memcmp(magic, kCacheMagic, 8) != 0) return false;
  if (!f.read(reinterpret_cast<char*>(&klen), 8) || klen != key.size()) return false;
  std::string k(klen, '\0');
  if (!f.read(k.data(), std::streamsize(klen)) || k != key) return false;
  if (!f.read(reinterpret_cast<char*>(&blen), 8) || blen == 0 || blen > (uint64_t(1) << 30)) return false;
  bin.resize(blen);
  if (!f.read(reinterpret_cast<char*>(bin.data()), std::streamsize(blen))) return false;
  if (!f.read(reinterpret_cast<char*>(&sum), 8)) return false;
  return sum == fnv1a(std::string(bin.begin(), bin.end()));
}

int remove_stale_cache_temps(const std::string& dir) noexcept {
  if (dir.empty()) return 0;
  DIR* d = ::opendir(dir.c_str());
  if (!d) return 0;
  int removed = 0;
  while (const dirent* e = ::readdir(d)) {
    const std::string n = e->d_name;
    const size_t t = n.find(".bin.tmp.");
    if (t == std::string::npos) continue;
    const std::string rest = n.substr(t + 9);  // PID.SEQ
    const size_t dot = rest.find('.');
    if (dot == 0 || dot == std::string::npos || dot > 9) continue;
    long pid = 0;
    bool digits = true;
    for (size_t i = 0; i < dot; ++i) {
      digits = digits && rest[i] >= '0' && rest[i] <= '9';
      pid = pid * 10 + (rest[i] - '0');
    }
    if (!digits || pid <= 0 || pid == long(::getpid()) || ::kill(pid_t(pid), 0) == 0 || errno != ESRCH) continue;
    if (::unlink((dir + "/" + n).c_str()) == 0) ++removed;
  }
  ::closedir(d);
  return removed;
}

void write_cache(const std::string& dir, const std::string& path, const std::string& key,
                 const std::vector<unsigned char>& bin) noexcept {
  if (!mkdirs(dir)) return warn_unwritable(dir, std::strerror(errno));
  // Unique per process and per call: two Contexts of one process (threads) may write the same entry.
  static std::atomic<unsigned long> seq{0};
  const std::string tmp = path + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(seq.fetch_add(1));
  {
    std::ofstream f(tmp, std::ios::binary);
    if (!f) return warn_unwritable(dir, std::strerror(errno));
    const uint64_t klen = key.size(), blen = bin.size(), sum = fnv1a(std::string(bin.begin(), bin.end()));
    f.write(kCacheMagic, 8);
    f.write(reinterpret_cast<const char*>(&klen), 8);
    f.write(key.data(), std::streamsize(klen));
    f.write(reinterpret_cast<const char*>(&blen), 8);
    f.write(reinterpret_cast<const char*>(bin.data()), std::streamsize(blen));
    f.write(reinterpret_cast<const char*>(&sum), 8);
    f.flush();
    if (!f) {
      const int e = errno;
      f.close();
      std::remove(tmp.c_str());
      return warn_unwritable(dir, e ? std::strerror(e) : "write failed");
    }
    f.close();
    if (!f) {
      std::remove(tmp.c_str());
      return warn_unwritable(dir, "write failed (disk full?)");
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    std::remove(tmp.c_str());
    warn_unwritable(dir, std::strerror(e));
  }
}

cl_program Context::build_program(const std::string& program, const std::string& options) {
  const auto& srcs = embedded_sources();
  auto it = srcs.find(program);
  if (it == srcs.end()) {
    it = added_programs_.find(program);
    if (it == added_programs_.end()) throw DeviceError("no embedded OpenCL program named '" + program + "'");
  }
  const std::string& source = it->second;
  const std::string where = "program '" + program + "' options '" + options + "'";
  const std::string key = cache_key_base_ + "\noptions=" + options + "\nsource=" + hex(fnv1a(source)) + "/" +
                          std::to_string(source.size());
  const std::string path = cache_dir_.empty() ? "" : cache_dir_ + "/" + program + "-" + hex(fnv1a(key)) + ".bin";
  cl_int st = CL_SUCCESS;

  // 1) a cached binary, verified; anything wrong with it means a rebuild from source.
  std::vector<unsigned char> bin;
  if (!path.empty() && read_cache(path, key, bin)) {
    const unsigned char* ptr = bin.data();
    size_t len = bin.size();
    cl_int bst = CL_SUCCESS;
    cl_program p = clCreateProgramWithBinary(ctx_, 1, &device_, &len, &ptr, &bst, &st);
    if (st == CL_SUCCESS && bst == CL_SUCCESS && p) {
      if (clBuildProgram(p, 1, &device_, options.c_str(), nullptr, nullptr) == CL_SUCCESS) return p;
    }
    if (p) clReleaseProgram(p);
  }

  // 2) from source.
  const char* s = source.c_str();
  const size_t slen = source.size();
  cl_program p = clCreateProgramWithSource(ctx_, 1, &s, &slen, &st);
  check(st, "clCreateProgramWithSource", where);
  st = clBuildProgram(p, 1, &device_, options.c_str(), nullptr, nullptr);
  if (st == CL_BUILD_PROGRAM_FAILURE || st == CL_INVALID_BUILD_OPTIONS) {
    std::string log = build_log(p, device_);
    clReleaseProgram(p);
    throw BuildError(program, options, log);
  }
  try {
    check(st, "clBuildProgram", where);
  } catch (...) {
    clReleaseProgram(p);
    throw;
  }
  ++programs_compiled_;
  if (!path.empty()) {
    size_t blen = 0;
    if (clGetProgramInfo(p, CL_PROGRAM_BINARY_SIZES, sizeof blen, &blen, nullptr) == CL_SUCCESS && blen > 0) {
      std::vector<unsigned char> out(blen);
      unsigned char* optr = out.data();
      if (clGetProgramInfo(p, CL_PROGRAM_BINARIES, sizeof optr, &optr, nullptr) == CL_SUCCESS)
        write_cache(cache_dir_, path, key, out);
    }
  }
  return p;
}

cl_kernel Context::kernel(const std::string& program, const std::string& name, const std::string& options) {
  const std::string pkey = program + "\n" + options;
  const std::string kkey = pkey + "\n" + name;
  if (!settings_.dump_programs.empty()) {
    KernelUse& u = uses_[kkey];
    if (u.kernel.empty()) u.program = program, u.options = options, u.kernel = name;
    u.layers.insert(tag_.empty() ? "untagged" : tag_);
  }
  if (auto it = kernels_.find(kkey); it != kernels_.end()) return it->second;
  if (settings_.plan_only) {
    // Nothing is built: a planned handle stands for the kernel (planned_handle).
    cl_kernel k = static_cast<cl_kernel>(planned_new_handle());
    kernels_[kkey] = k;
    kernel_key_[k] = kkey;
    return k;
  }
  cl_kernel k = create_kernel(program, name, options);
  kernels_[kkey] = k;
  kernel_key_[k] = kkey;  // launch records and the program dump
  return k;
}

cl_kernel Context::create_kernel(const std::string& program, const std::string& name, const std::string& options) {
  const std::string pkey = program + "\n" + options;
  auto it = programs_.find(pkey);
  if (it == programs_.end()) it = programs_.emplace(pkey, build_program(program, options)).first;
  cl_int st = CL_SUCCESS;
  cl_kernel k = clCreateKernel(it->second, name.c_str(), &st);
  check(st, "clCreateKernel", "kernel '" + name + "' of program '" + program + "' options '" + options + "'");
  return k;
}

void Context::add_programs(const std::map<std::string, std::string>& sources) {
  for (const auto& kv : sources) {
    if (embedded_sources().count(kv.first))
      throw DeviceError("program '" + kv.first + "' is already embedded in the library");
    added_programs_[kv.first] = kv.second;
  }
}

}  // namespace dvanet::rt
