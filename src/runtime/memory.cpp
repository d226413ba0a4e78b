// Device memory: Buffer, tensors, Context::alloc with its checks against the device's (possibly
// capped, Settings::mem_limit_*) limits, sub-buffers, scratch buffers and host transfers.
#include <algorithm>
#include <atomic>
#include <cstdlib>
#if defined(__linux__)
#include <sys/mman.h>
#endif

#include "runtime/context.hpp"

namespace dvanet::rt {

namespace {
std::atomic<long> g_live_mem{0};  // cl_mem handles created by Context and not yet released
}  // namespace
void mem_created() noexcept { ++g_live_mem; }
void mem_released() noexcept { --g_live_mem; }
long live_mem_objects() { return g_live_mem.load(); }

namespace {
// The object that clCreateBuffer / clCreateSubBuffer returned with status `st`, through check();
// when the call failed, whatever it returned is released before the error propagates.
cl_mem checked_mem(cl_mem m, cl_int st, const char* call, const std::string& where) {
  try {
    check(st, call, where);
  } catch (...) {
    if (m) clReleaseMemObject(m);
    throw;
  }
  return m;
}

// Host memory behind a CPU device's large buffers (Settings::huge_pages): 2 MiB-aligned, rounded up to
// whole 2 MiB pages, and marked for transparent huge pages. The convolutions walk volumes whose
// channels lie megabytes apart, so each work-item touches hundreds of distinct 4 KiB pages; with
// 2 MiB pages the TLB covers them (Intel's CPU runtime, AMD EPYC, 2 cores, the direct-path network's
// per-layer sum: 9-14 % less time, every layer class faster; bench/RESULTS.md). By default on Intel's
// CPU runtime only: on PoCL 3.1 the network ran no faster (0-2 %). Linux only: elsewhere, and where
// the kernel's THP mode is "never", the memory is plain aligned memory.
constexpr size_t kHugePage = size_t(2) << 20;
constexpr size_t kHugeMinBytes = size_t(4) << 20;  // smaller buffers keep the runtime's own memory

// Each such buffer starts `skew` bytes into its 2 MiB-aligned memory, a different small multiple of
// an odd number of alignment units per buffer: with every buffer at a 2 MiB boundary, the tensors a
// kernel reads and writes at equal offsets fall into the same cache sets (measured on PoCL 3.1,
// AMD EPYC: the difference volume 2.4x slower, 85 vs 35 ms, the 1x1x1 convolutions 1.1-1.3x; with
// the skew as fast as without huge pages).
size_t huge_skew(unsigned seq, uint64_t base_align) {
  return size_t(seq % 16) * 9 * size_t(std::max<uint64_t>(128, base_align));
}

void* huge_host_alloc(size_t bytes) {
  const size_t n = (bytes + kHugePage - 1) / kHugePage * kHugePage;
  void* p = std::aligned_alloc(kHugePage, n);
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  if (p) madvise(p, n, MADV_HUGEPAGE);  // advice only: a refusal leaves ordinary pages
#endif
  return p;
}
// The runtime calls this once the buffer is really gone (after the commands that used it).
void CL_CALLBACK free_host(cl_mem, void* p) { std::free(p); }

// A host transfer (`op` "upload" into / "download" from the device buffer `b`) must fit the buffer.
void check_fits(const char* op, const char* dir, size_t bytes, const Buffer& b, const std::string& what) {
  if (bytes > b.bytes())
    throw InputError(std::string(op) + " of " + std::to_string(bytes) + " bytes " + dir + " the " +
                     std::to_string(b.bytes()) + "-byte buffer " + what);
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
  if (mem_ && planned_handle(mem_)) {
    mem_released();
    if (owner_) owner_->released(bytes_);
  } else if (mem_) {
    if (owner_ && owner_->defer_release_) {
      try {
        owner_->deferred_.push_back(mem_);  // released (and uncounted) when the context goes
      } catch (...) {
        clReleaseMemObject(mem_);
        mem_released();
      }
    } else {
      clReleaseMemObject(mem_);
      mem_released();
    }
    if (owner_) owner_->released(bytes_);
  }
  mem_ = nullptr;
  bytes_ = 0;
  owner_ = nullptr;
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
  if (settings_.plan_only) {
    Buffer b(static_cast<cl_mem>(planned_new_handle()), bytes, this);
    live_bytes_ += bytes;
    if (live_bytes_ > peak_bytes_) peak_bytes_ = live_bytes_;
    return b;
  }
  cl_int st = CL_SUCCESS;
  cl_mem m = nullptr;
  const bool huge = limits_.is_cpu && resolve(settings_.huge_pages, limits_.intel_cpu);
  if (huge && bytes >= kHugeMinBytes) {
    // The host memory is freed by the destructor callback; calls outside check() so that the
    // fault-injection count (Settings::fault_at) is the same with and without huge pages.
    const size_t skew = huge_skew(huge_buffers_++, limits_.base_align);
    if (void* host = huge_host_alloc(bytes + skew)) {
      m = clCreateBuffer(ctx_, CL_MEM_READ_WRITE | CL_MEM_USE_HOST_PTR, bytes, static_cast<char*>(host) + skew, &st);
      if (st != CL_SUCCESS || !m || clSetMemObjectDestructorCallback(m, free_host, host) != CL_SUCCESS) {
        if (m) {
          clReleaseMemObject(m);
          clFinish(queue_);  // nothing can use it; the memory is returned below
        }
        std::free(host);
        m = nullptr;
        st = CL_SUCCESS;
      }
    }
  }
  if (!m) m = clCreateBuffer(ctx_, CL_MEM_READ_WRITE, bytes, nullptr, &st);
  if (st == CL_SUCCESS && m == nullptr) st = CL_MEM_OBJECT_ALLOCATION_FAILURE;
  Buffer b(checked_mem(m, st, "clCreateBuffer", what + " (" + std::to_string(bytes) + " bytes)"), bytes, this);
  live_bytes_ += bytes;
  if (live_bytes_ > peak_bytes_) peak_bytes_ = live_bytes_;
  return b;
}

void Context::lend_scratch(const std::string& key, Buffer region) {
  if (region) {
    scratch_.erase(key);  // an own buffer of this key is not needed any more
    lent_[key] = std::move(region);
  } else {
    lent_.erase(key);
  }
}

const Buffer& Context::scratch(const std::string& key, size_t bytes) {
  const auto lent = lent_.find(key);
  if (lent != lent_.end() && lent->second.bytes() >= bytes) return lent->second;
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
  if (settings_.plan_only) return Buffer(static_cast<cl_mem>(planned_new_handle()), bytes, nullptr);
  cl_buffer_region region{offset, bytes};
  cl_int st = CL_SUCCESS;
  cl_mem m = clCreateSubBuffer(parent.get(), CL_MEM_READ_WRITE, CL_BUFFER_CREATE_TYPE_REGION, &region, &st);
  // No owner: its bytes are not counted (the parent holds the memory); the handle is.
  return Buffer(checked_mem(m, st, "clCreateSubBuffer", what), bytes, nullptr);
}

Tensor Context::tensor(const std::vector<int>& shape, const std::string& what, DType dtype) {
  Tensor t;
  t.shape = shape;
  t.dtype = dtype;
  t.buf = alloc(t.bytes(), what + " " + shape_str(shape) + (dtype == DType::F16 ? " (fp16)" : ""));
  return t;
}

Buffer Context::upload_values(const std::vector<float>& v, bool half, const std::string& what) {
  if (!half) {
    Buffer b = alloc(v.size() * sizeof(float), what);
    upload(b, v.data(), v.size() * sizeof(float), what);
    return b;
  }
  std::vector<uint16_t> h(v.size());
  for (size_t i = 0; i < v.size(); ++i) h[i] = float_to_half(v[i]);
  Buffer b = alloc(h.size() * sizeof(uint16_t), what + " (fp16)");
  upload(b, h.data(), h.size() * sizeof(uint16_t), what);
  return b;
}

void Context::upload(const Buffer& dst, const void* src, size_t bytes, const std::string& what) {
  check_fits("upload", "into", bytes, dst, what);
  if (bytes == 0 || settings_.plan_only) return;
  check(clEnqueueWriteBuffer(queue_, dst.get(), CL_TRUE, 0, bytes, src, 0, nullptr, nullptr), "clEnqueueWriteBuffer",
        what);
  launches_since_sync_ = 0;  // a blocking transfer on the in-order queue: every earlier kernel completed
}

void Context::download(const Buffer& src, void* dst, size_t bytes, const std::string& what) {
  check_fits("download", "from", bytes, src, what);
  if (bytes == 0 || settings_.plan_only) return;  // plan only: dst is left as it is
  check(clEnqueueReadBuffer(queue_, src.get(), CL_TRUE, 0, bytes, dst, 0, nullptr, nullptr), "clEnqueueReadBuffer",
        what);
  launches_since_sync_ = 0;
}

Tensor Context::from_host(const std::vector<float>& data, const std::vector<int>& shape, const std::string& what,
                          DType dtype) {
  {
    Tensor probe;
    probe.shape = shape;
    if (data.size() != probe.numel())
      throw InputError(what + ": " + std::to_string(data.size()) + " values for shape " + shape_str(shape));
  }
  Tensor t;
  t.shape = shape;
  t.dtype = dtype;
  t.buf = upload_values(data, dtype == DType::F16, what + " " + shape_str(shape));
  return t;
}

std::vector<float> Context::to_host(const Tensor& t, const std::string& what) {
  std::vector<float> v(t.numel());
  if (!t.half()) {
    download(t.buf, v.data(), v.size() * sizeof(float), what + " " + t.shape_str());
    return v;
  }
  std::vector<uint16_t> h(t.numel());
  download(t.buf, h.data(), h.size() * sizeof(uint16_t), what + " " + t.shape_str() + " (fp16)");
  for (size_t i = 0; i < h.size(); ++i) v[i] = half_to_float(h[i]);
  return v;
}

void Context::fill_zero(const Buffer& b, const std::string& what) {
  // clEnqueueFillBuffer is OpenCL 1.2; a zero pattern of 4 bytes covers float buffers.
  const cl_uint zero = 0;
  if (settings_.plan_only) return;
  check(clEnqueueFillBuffer(queue_, b.get(), &zero, sizeof zero, 0, b.bytes() / 4 * 4, 0, nullptr, nullptr),
        "clEnqueueFillBuffer", what);
}

}  // namespace dvanet::rt
