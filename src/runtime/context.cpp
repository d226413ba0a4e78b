#include "runtime/context.hpp"

#include <CL/cl_ext.h>
#include <clblast.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <mutex>
#include <sstream>

#include "runtime/embedded.hpp"

namespace dvanet::rt {

// ---------------------------------------------------------------- checks and fault injection

namespace {
std::atomic<long> g_calls{0};
std::atomic<long> g_fault_at{0};
std::atomic<int> g_fault_status{CL_SUCCESS};

int status_from_name(const std::string& s) {
  for (int st = 0; st >= -70; --st)
    if (s == cl_status_name(st)) return st;
  if (s == "CL_PLATFORM_NOT_FOUND_KHR") return CL_PLATFORM_NOT_FOUND_KHR;
  char* end = nullptr;
  long v = std::strtol(s.c_str(), &end, 10);
  if (end && *end == '\0' && v < 0) return int(v);
  return CL_OUT_OF_RESOURCES;
}

struct FaultEnv {
  FaultEnv() {
    if (const char* e = std::getenv("DVANET_FAULT_INJECT")) {
      std::string s(e);
      auto p = s.find(':');
      long n = std::atol(s.substr(0, p).c_str());
      int st = p == std::string::npos ? CL_OUT_OF_RESOURCES : status_from_name(s.substr(p + 1));
      if (n > 0) set_fault_injection(n, st);
    }
  }
};
}  // namespace

void set_fault_injection(long n, cl_int status) {
  g_fault_status = status;
  g_fault_at = n <= 0 ? 0 : g_calls.load() + n;
}

long checked_calls() { return g_calls.load(); }

void check(cl_int status, const char* call, const std::string& where) {
  static FaultEnv env;  // reads DVANET_FAULT_INJECT once
  const long n = ++g_calls;
  const long at = g_fault_at.load();
  if (at != 0 && n == at) {
    g_fault_at = 0;
    status = g_fault_status.load();
  }
  if (status != CL_SUCCESS) throw ClError(call, status, where);
}

// ---------------------------------------------------------------- small helpers

namespace {

std::string platform_str(cl_platform_id p, cl_platform_info what) {
  size_t n = 0;
  if (clGetPlatformInfo(p, what, 0, nullptr, &n) != CL_SUCCESS || n == 0) return "";
  std::string s(n, '\0');
  clGetPlatformInfo(p, what, n, s.data(), nullptr);
  while (!s.empty() && s.back() == '\0') s.pop_back();
  return s;
}
std::string device_str(cl_device_id d, cl_device_info what) {
  size_t n = 0;
  if (clGetDeviceInfo(d, what, 0, nullptr, &n) != CL_SUCCESS || n == 0) return "";
  std::string s(n, '\0');
  clGetDeviceInfo(d, what, n, s.data(), nullptr);
  while (!s.empty() && s.back() == '\0') s.pop_back();
  return s;
}
template <class T>
T device_val(cl_device_id d, cl_device_info what) {
  T v{};
  clGetDeviceInfo(d, what, sizeof(T), &v, nullptr);
  return v;
}

struct FlatDevice {
  cl_platform_id platform;
  cl_device_id device;
};

std::vector<FlatDevice> all_devices() {
  cl_uint np = 0;
  cl_int st = clGetPlatformIDs(0, nullptr, &np);
  if (st == CL_PLATFORM_NOT_FOUND_KHR || (st == CL_SUCCESS && np == 0))
    throw DeviceError(
        "no OpenCL platform found: install an OpenCL driver (for the CPU: `apt-get install pocl-opencl-icd`; "
        "or your GPU vendor's OpenCL driver)");
  check(st, "clGetPlatformIDs", "enumerating platforms");
  std::vector<cl_platform_id> ps(np);
  check(clGetPlatformIDs(np, ps.data(), nullptr), "clGetPlatformIDs", "enumerating platforms");
  std::vector<FlatDevice> out;
  for (cl_platform_id p : ps) {
    cl_uint nd = 0;
    if (clGetDeviceIDs(p, CL_DEVICE_TYPE_ALL, 0, nullptr, &nd) != CL_SUCCESS || nd == 0) continue;
    std::vector<cl_device_id> ds(nd);
    if (clGetDeviceIDs(p, CL_DEVICE_TYPE_ALL, nd, ds.data(), nullptr) != CL_SUCCESS) continue;
    for (cl_device_id d : ds) out.push_back({p, d});
  }
  if (out.empty())
    throw DeviceError(
        "no OpenCL device found on any platform: install an OpenCL driver (for the CPU: `apt-get install "
        "pocl-opencl-icd`; or your GPU vendor's OpenCL driver)");
  return out;
}

DeviceInfo describe(int index, const FlatDevice& fd) {
  DeviceInfo i;
  i.index = index;
  i.platform = platform_str(fd.platform, CL_PLATFORM_NAME);
  i.name = device_str(fd.device, CL_DEVICE_NAME);
  i.vendor = device_str(fd.device, CL_DEVICE_VENDOR);
  i.version = device_str(fd.device, CL_DEVICE_VERSION);
  i.driver = device_str(fd.device, CL_DRIVER_VERSION);
  const auto type = device_val<cl_device_type>(fd.device, CL_DEVICE_TYPE);
  i.type = (type & CL_DEVICE_TYPE_GPU) ? "GPU" : (type & CL_DEVICE_TYPE_CPU) ? "CPU"
           : (type & CL_DEVICE_TYPE_ACCELERATOR) ? "ACCELERATOR" : "OTHER";
  i.global_mem = device_val<cl_ulong>(fd.device, CL_DEVICE_GLOBAL_MEM_SIZE);
  i.max_alloc = device_val<cl_ulong>(fd.device, CL_DEVICE_MAX_MEM_ALLOC_SIZE);
  i.compute_units = device_val<cl_uint>(fd.device, CL_DEVICE_MAX_COMPUTE_UNITS);
  return i;
}

uint64_t fnv1a(const std::string& s, uint64_t h = 1469598103934665603ull) {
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

std::string default_cache_dir() {
  if (const char* e = std::getenv("DVANET_CL_CACHE_DIR")) {
    std::string s(e);
    if (s == "off" || s == "0" || s.empty()) return "";
    return s;
  }
  if (const char* x = std::getenv("XDG_CACHE_HOME"); x && *x) return std::string(x) + "/dvanet-cl";
  if (const char* h = std::getenv("HOME"); h && *h) return std::string(h) + "/.cache/dvanet-cl";
  return "";
}

constexpr char kCacheMagic[8] = {'D', 'V', 'C', 'L', 'B', 'I', 'N', '1'};

// Cache file: magic, u64 key length, key, u64 binary length, binary, u64 fnv1a(binary).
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

void write_cache(const std::string& dir, const std::string& path, const std::string& key,
                 const std::vector<unsigned char>& bin) noexcept {
  if (!mkdirs(dir)) return;
  // Unique per process and per call: two Contexts of one process (threads) may write the same entry.
  static std::atomic<unsigned long> seq{0};
  const std::string tmp = path + ".tmp." + std::to_string(::getpid()) + "." + std::to_string(seq.fetch_add(1));
  {
    std::ofstream f(tmp, std::ios::binary);
    if (!f) return;
    const uint64_t klen = key.size(), blen = bin.size(), sum = fnv1a(std::string(bin.begin(), bin.end()));
    f.write(kCacheMagic, 8);
    f.write(reinterpret_cast<const char*>(&klen), 8);
    f.write(key.data(), std::streamsize(klen));
    f.write(reinterpret_cast<const char*>(&blen), 8);
    f.write(reinterpret_cast<const char*>(bin.data()), std::streamsize(blen));
    f.write(reinterpret_cast<const char*>(&sum), 8);
    if (!f) {
      f.close();
      std::remove(tmp.c_str());
      return;
    }
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) std::remove(tmp.c_str());
}

std::string build_log(cl_program p, cl_device_id d) {
  size_t n = 0;
  clGetProgramBuildInfo(p, d, CL_PROGRAM_BUILD_LOG, 0, nullptr, &n);
  std::string log(n, '\0');
  if (n) clGetProgramBuildInfo(p, d, CL_PROGRAM_BUILD_LOG, n, log.data(), nullptr);
  while (!log.empty() && log.back() == '\0') log.pop_back();
  return log;
}

}  // namespace

std::string shape_str(const std::vector<int>& shape) {
  std::string s;
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? "x" : "") + std::to_string(shape[i]);
  return s.empty() ? "scalar" : s;
}

size_t Tensor::numel() const {
  size_t n = 1;
  for (int s : shape) n *= size_t(s);
  return n;
}
std::string Tensor::shape_str() const { return rt::shape_str(shape); }

// ---------------------------------------------------------------- Buffer

Buffer::Buffer(Buffer&& o) noexcept : mem_(o.mem_), bytes_(o.bytes_), owner_(o.owner_) {
  o.mem_ = nullptr;
  o.bytes_ = 0;
  o.owner_ = nullptr;
}
Buffer& Buffer::operator=(Buffer&& o) noexcept {
  if (this != &o) {
    reset();
    mem_ = o.mem_;
    bytes_ = o.bytes_;
    owner_ = o.owner_;
    o.mem_ = nullptr;
    o.bytes_ = 0;
    o.owner_ = nullptr;
  }
  return *this;
}
Buffer::~Buffer() { reset(); }
void Buffer::reset() noexcept {
  if (mem_) {
    if (owner_ && owner_->defer_release_) {
      try {
        owner_->deferred_.push_back(mem_);
      } catch (...) {
        clReleaseMemObject(mem_);
      }
    } else {
      clReleaseMemObject(mem_);
    }
    if (owner_) owner_->released(bytes_);
  }
  mem_ = nullptr;
  bytes_ = 0;
  owner_ = nullptr;
}

// ---------------------------------------------------------------- Context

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

// DVANET_DEVICE_MEM_LIMIT=GLOBAL[:MAX_ALLOC] (test-only; see context.hpp).
void apply_mem_limit(DeviceInfo& info) {
  const char* e = std::getenv("DVANET_DEVICE_MEM_LIMIT");
  if (!e || !*e) return;
  const std::string s(e);
  const auto colon = s.find(':');
  uint64_t g = 0, a = 0;
  if (!parse_bytes(s.substr(0, colon), &g) || (colon != std::string::npos && !parse_bytes(s.substr(colon + 1), &a)))
    throw InputError("DVANET_DEVICE_MEM_LIMIT='" + s + "': expected GLOBAL[:MAX_ALLOC] in bytes (suffix K, M or G)");
  if (colon == std::string::npos) a = g;
  info.global_mem = std::min<uint64_t>(info.global_mem, g);
  info.max_alloc = std::min<uint64_t>(info.max_alloc, std::min(a, info.global_mem));
}
}  // namespace

Context::Context(int device_index, ContextOptions opts) : opts_(opts) {
  const auto devs = all_devices();
  if (device_index < 0 || size_t(device_index) >= devs.size()) {
    std::string list;
    for (size_t i = 0; i < devs.size(); ++i) {
      DeviceInfo d = describe(int(i), devs[i]);
      list += "\n  " + std::to_string(i) + ": " + d.name + " (" + d.platform + ")";
    }
    throw InputError("device index " + std::to_string(device_index) + " is out of range; valid devices:" + list);
  }
  platform_ = devs[device_index].platform;
  device_ = devs[device_index].device;
  info_ = describe(device_index, devs[device_index]);
  apply_mem_limit(info_);
  if (const char* e = std::getenv("DVANET_CL_DEFER_RELEASE")) defer_release_ = *e && std::string(e) != "0";
  limits_.max_alloc = info_.max_alloc;
  limits_.global_mem = info_.global_mem;
  limits_.local_mem = device_val<cl_ulong>(device_, CL_DEVICE_LOCAL_MEM_SIZE);
  limits_.max_work_group = device_val<size_t>(device_, CL_DEVICE_MAX_WORK_GROUP_SIZE);
  limits_.compute_units = info_.compute_units;
  limits_.is_cpu = info_.type == "CPU";
  limits_.base_align = std::max<uint64_t>(1, device_val<cl_uint>(device_, CL_DEVICE_MEM_BASE_ADDR_ALIGN) / 8);
  {
    cl_uint dims = device_val<cl_uint>(device_, CL_DEVICE_MAX_WORK_ITEM_DIMENSIONS);
    limits_.max_work_item_sizes.assign(dims, 0);
    if (dims) clGetDeviceInfo(device_, CL_DEVICE_MAX_WORK_ITEM_SIZES, sizeof(size_t) * dims,
                              limits_.max_work_item_sizes.data(), nullptr);
  }
  cl_int st = CL_SUCCESS;
  const std::string where = "device " + std::to_string(device_index) + " (" + info_.name + ")";
  ctx_ = clCreateContext(nullptr, 1, &device_, nullptr, nullptr, &st);
  check(st, "clCreateContext", where);
  cl_command_queue_properties props = opts_.profiling ? CL_QUEUE_PROFILING_ENABLE : 0;
  queue_ = clCreateCommandQueue(ctx_, device_, props, &st);
  if (st != CL_SUCCESS) {
    clReleaseContext(ctx_);
    ctx_ = nullptr;
    check(st, "clCreateCommandQueue", where);
  }
  cache_dir_ = default_cache_dir();
  cache_key_base_ = "platform=" + info_.platform + " " + platform_str(platform_, CL_PLATFORM_VERSION) +
                    "\ndevice=" + info_.name + "\nvendor=" + info_.vendor + "\ndriver=" + info_.driver +
                    "\nversion=" + info_.version;
  load_tuning();
}

std::string Context::tuning_path() const {
  return cache_dir_.empty() ? "" : cache_dir_ + "/tune-" + hex(fnv1a(cache_key_base_)) + ".txt";
}

void Context::load_tuning() {
  std::string path = tuning_path();
  if (const char* e = std::getenv("DVANET_TUNING"); e && *e) {
    if (std::string(e) == "off") return;
    path = e;
  }
  if (path.empty()) return;
  std::ifstream f(path, std::ios::binary);
  if (!f) return;  // not tuned yet: defaults
  std::string text;
  char buf[4096];
  while (f.read(buf, sizeof buf) || f.gcount() > 0) {
    text.append(buf, size_t(f.gcount()));
    if (text.size() > (1u << 16)) break;
  }
  try {
    set_tuning(parse_tuning(text, path));
  } catch (const Error& e) {
    std::fprintf(stderr, "dvanet-cl: warning: ignoring the tuning file (defaults used): %s\n", e.what());
    tuning_ = Tuning{};
  }
}

void Context::set_tuning(const Tuning& t) {
  if (!t.clblast_xgemm.empty()) {
    const auto st = clblast::OverrideParameters(device_, "Xgemm", clblast::Precision::kSingle, t.clblast_xgemm);
    if (st != clblast::StatusCode::kSuccess)
      throw ClError("clblast::OverrideParameters", int(st), "Xgemm parameters of " + t.source);
  }
  tuning_ = t;
}

Context::~Context() {
  // CLBlast caches the programs and kernels it builds per (context, device) in process-wide maps;
  // release them while our context is alive (else they outlive it, and a later context at the
  // same address could even be handed them; under oclgrind the exit-time release corrupted the
  // heap in about half the runs). Other live contexts only lose their cached CLBlast builds.
  clblast::ClearCache();
  scratch_.clear();
  for (cl_mem m : deferred_) clReleaseMemObject(m);
  for (auto& kv : kernels_) clReleaseKernel(kv.second);
  for (auto& kv : programs_) clReleaseProgram(kv.second);
  if (queue_) {
    clFinish(queue_);
    clReleaseCommandQueue(queue_);
  }
  if (ctx_) clReleaseContext(ctx_);
}

Buffer Context::alloc(size_t bytes, const std::string& what) {
  if (bytes == 0) bytes = 4;
  if (bytes > limits_.max_alloc)
    throw DeviceLimitError("buffer '" + what + "' needs " + std::to_string(bytes) +
                           " bytes, above the device's CL_DEVICE_MAX_MEM_ALLOC_SIZE of " +
                           std::to_string(limits_.max_alloc) + " bytes on " + info_.name);
  if (live_bytes_ + bytes > limits_.global_mem)
    throw DeviceLimitError("buffer '" + what + "' (" + std::to_string(bytes) + " bytes) would bring device memory in use to " +
                           std::to_string(live_bytes_ + bytes) + " bytes, above CL_DEVICE_GLOBAL_MEM_SIZE of " +
                           std::to_string(limits_.global_mem) + " bytes on " + info_.name);
  cl_int st = CL_SUCCESS;
  cl_mem m = clCreateBuffer(ctx_, CL_MEM_READ_WRITE, bytes, nullptr, &st);
  if (st == CL_SUCCESS && m == nullptr) st = CL_MEM_OBJECT_ALLOCATION_FAILURE;
  try {
    check(st, "clCreateBuffer", what + " (" + std::to_string(bytes) + " bytes)");
  } catch (...) {
    if (m) clReleaseMemObject(m);
    throw;
  }
  Buffer b;
  b.mem_ = m;
  b.bytes_ = bytes;
  b.owner_ = this;
  live_bytes_ += bytes;
  if (live_bytes_ > peak_bytes_) peak_bytes_ = live_bytes_;
  return b;
}

const Buffer& Context::scratch(const std::string& key, size_t bytes) {
  Buffer& b = scratch_[key];
  if (b.bytes() < bytes) {
    b = Buffer();  // release first, so the old and new sizes never count together
    b = alloc(bytes, "scratch '" + key + "'");
  }
  return b;
}

Buffer Context::sub_buffer(const Buffer& parent, size_t offset, size_t bytes, const std::string& what) {
  if (offset % limits_.base_align != 0 || offset + bytes > parent.bytes() || bytes == 0)
    throw DeviceError("internal: sub-buffer " + what + " [" + std::to_string(offset) + ", +" + std::to_string(bytes) +
                      ") does not fit its " + std::to_string(parent.bytes()) + "-byte parent");
  cl_buffer_region region{offset, bytes};
  cl_int st = CL_SUCCESS;
  cl_mem m = clCreateSubBuffer(parent.get(), CL_MEM_READ_WRITE, CL_BUFFER_CREATE_TYPE_REGION, &region, &st);
  try {
    check(st, "clCreateSubBuffer", what);
  } catch (...) {
    if (m) clReleaseMemObject(m);
    throw;
  }
  Buffer b;
  b.mem_ = m;
  b.bytes_ = bytes;
  b.owner_ = nullptr;  // not counted: the parent holds the memory
  return b;
}

Tensor Context::tensor(const std::vector<int>& shape, const std::string& what) {
  Tensor t;
  t.shape = shape;
  t.buf = alloc(t.numel() * sizeof(float), what + " " + shape_str(shape));
  return t;
}

void Context::upload(const Buffer& dst, const void* src, size_t bytes, const std::string& what) {
  if (bytes > dst.bytes())
    throw InputError("upload of " + std::to_string(bytes) + " bytes into the " + std::to_string(dst.bytes()) +
                     "-byte buffer " + what);
  if (bytes == 0) return;
  check(clEnqueueWriteBuffer(queue_, dst.get(), CL_TRUE, 0, bytes, src, 0, nullptr, nullptr), "clEnqueueWriteBuffer",
        what);
  launches_since_sync_ = 0;  // a blocking transfer on the in-order queue: every earlier kernel completed
}

void Context::download(const Buffer& src, void* dst, size_t bytes, const std::string& what) {
  if (bytes > src.bytes())
    throw InputError("download of " + std::to_string(bytes) + " bytes from the " + std::to_string(src.bytes()) +
                     "-byte buffer " + what);
  if (bytes == 0) return;
  check(clEnqueueReadBuffer(queue_, src.get(), CL_TRUE, 0, bytes, dst, 0, nullptr, nullptr), "clEnqueueReadBuffer",
        what);
  launches_since_sync_ = 0;
}

Tensor Context::from_host(const std::vector<float>& data, const std::vector<int>& shape, const std::string& what) {
  Tensor t = tensor(shape, what);
  if (data.size() != t.numel())
    throw InputError(what + ": " + std::to_string(data.size()) + " values for shape " + shape_str(shape));
  upload(t.buf, data.data(), data.size() * sizeof(float), what);
  return t;
}

std::vector<float> Context::to_host(const Tensor& t, const std::string& what) {
  std::vector<float> v(t.numel());
  download(t.buf, v.data(), v.size() * sizeof(float), what + " " + t.shape_str());
  return v;
}

void Context::fill_zero(const Buffer& b, const std::string& what) {
  // clEnqueueFillBuffer is OpenCL 1.2; a zero pattern of 4 bytes covers float buffers.
  const cl_uint zero = 0;
  check(clEnqueueFillBuffer(queue_, b.get(), &zero, sizeof zero, 0, b.bytes() / 4 * 4, 0, nullptr, nullptr),
        "clEnqueueFillBuffer", what);
}

cl_program Context::build_program(const std::string& program, const std::string& options) {
  const auto& srcs = embedded_sources();
  auto it = srcs.find(program);
  if (it == srcs.end()) throw DeviceError("no embedded OpenCL program named '" + program + "'");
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
  if (auto it = kernels_.find(kkey); it != kernels_.end()) return it->second;
  cl_program p;
  if (auto it = programs_.find(pkey); it != programs_.end()) {
    p = it->second;
  } else {
    p = build_program(program, options);
    programs_[pkey] = p;
  }
  cl_int st = CL_SUCCESS;
  cl_kernel k = clCreateKernel(p, name.c_str(), &st);
  check(st, "clCreateKernel", "kernel '" + name + "' of program '" + program + "' options '" + options + "'");
  kernels_[kkey] = k;
  return k;
}

void Context::launch(cl_kernel k, const std::vector<size_t>& global, const std::vector<size_t>& local,
                     const std::string& where) {
  if (global.empty() || global.size() > 3) throw DeviceError("launch with " + std::to_string(global.size()) + " dims in " + where);
  size_t g[3] = {1, 1, 1}, l[3] = {1, 1, 1};
  size_t wg = 1;
  for (size_t i = 0; i < global.size(); ++i) {
    if (global[i] == 0) return;  // nothing to do
    g[i] = global[i];
    if (!local.empty()) {
      l[i] = local.at(i);
      wg *= l[i];
      if (i < limits_.max_work_item_sizes.size() && l[i] > limits_.max_work_item_sizes[i])
        throw DeviceLimitError("work-group size " + std::to_string(l[i]) + " in dimension " + std::to_string(i) +
                               " exceeds CL_DEVICE_MAX_WORK_ITEM_SIZES on " + info_.name + " in " + where);
      g[i] = round_up(g[i], l[i]);
    }
  }
  if (!local.empty() && wg > limits_.max_work_group)
    throw DeviceLimitError("work-group of " + std::to_string(wg) + " items exceeds CL_DEVICE_MAX_WORK_GROUP_SIZE " +
                           std::to_string(limits_.max_work_group) + " on " + info_.name + " in " + where);
  cl_event ev = nullptr;
  if (launches_since_sync_++ == 0) first_since_sync_ = where;
  last_since_sync_ = where;
  check(clEnqueueNDRangeKernel(queue_, k, cl_uint(global.size()), nullptr, g, local.empty() ? nullptr : l, 0, nullptr,
                               opts_.profiling ? &ev : nullptr),
        "clEnqueueNDRangeKernel", where);
  if (ev) record_event(ev);
}

void Context::record_event(cl_event ev) {
  if (!ev) return;
  if (clWaitForEvents(1, &ev) == CL_SUCCESS) {
    cl_ulong t0 = 0, t1 = 0;
    if (clGetEventProfilingInfo(ev, CL_PROFILING_COMMAND_START, sizeof t0, &t0, nullptr) == CL_SUCCESS &&
        clGetEventProfilingInfo(ev, CL_PROFILING_COMMAND_END, sizeof t1, &t1, nullptr) == CL_SUCCESS && t1 >= t0)
      kernel_ms_[tag_.empty() ? "untagged" : tag_] += double(t1 - t0) * 1e-6;
  }
  clReleaseEvent(ev);
}

void Context::finish(const std::string& where) {
  const cl_int st = clFinish(queue_);
  const long n = launches_since_sync_;
  launches_since_sync_ = 0;
  if (n == 0) {
    check(st, "clFinish", where);
    return;
  }
  std::string w = where + " (after " + std::to_string(n) + " kernel" + (n == 1 ? "" : "s") + " since the last sync: ";
  w += n == 1 ? "'" + last_since_sync_ + "')" : "from '" + first_since_sync_ + "' to '" + last_since_sync_ + "')";
  check(st, "clFinish", w);
}

}  // namespace dvanet::rt

namespace dvanet {

const char* version() noexcept { return DVANET_VERSION; }

std::vector<DeviceInfo> list_devices() {
  const auto devs = rt::all_devices();
  std::vector<DeviceInfo> out;
  for (size_t i = 0; i < devs.size(); ++i) out.push_back(rt::describe(int(i), devs[i]));
  return out;
}

}  // namespace dvanet
