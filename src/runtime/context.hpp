// The OpenCL runtime layer: one Context owns the device, queue, programs, kernels and buffers.
// Every OpenCL call goes through check(), which throws ClError naming the call, its status and the
// layer, and which a test can make fail on purpose (fault injection, see set_fault_injection).
#pragma once
#define CL_TARGET_OPENCL_VERSION 120
#include <CL/cl.h>

#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"
#include "runtime/settings.hpp"
#include "runtime/tuning.hpp"

namespace dvanet::rt {

// Throws ClError(call, status, where) when status != CL_SUCCESS; also the fault-injection point.
void check(cl_int status, const char* call, const std::string& where);

// Fault injection: the n-th (1-based) call of check() from now on reports `status` instead of its
// real result. n = 0 disables it. Settings::fault_at (DVANET_FAULT_INJECT="N:CL_STATUS_NAME" or
// "N:-5") arms the same when a Context is constructed.
void set_fault_injection(long n, cl_int status);
long checked_calls();  // number of check() calls so far in this process
// cl_mem objects the library's contexts created (buffers and sub-buffers) and have not released
// yet, process-wide: back to its earlier value once everything that allocated is gone (tested).
long live_mem_objects();
void mem_created() noexcept;
void mem_released() noexcept;

class Context;

// Planned handles: with Settings::plan_only a Context creates no OpenCL object; its buffers and kernels
// are distinct stand-in handles from a reserved address range that no OpenCL call is ever given (the
// context, set_args and Buffer recognise them), so the launchers take every decision they take in a
// run (aliasing checks included) while nothing is built, allocated or enqueued.
bool planned_handle(const void* h) noexcept;
void* planned_new_handle() noexcept;  // the next one

// One kernel launch as the context was asked for it (Context::record_launches, Settings::plan_only):
// the layer it belongs to (the profiling tag), the program and kernel with the exact build options,
// the launcher's description (`where`), and the global and local sizes as enqueued (global rounded
// up to local; local empty = the driver's choice). CLBlast's GEMMs have program "clblast" and the
// routine as kernel, with its M N K in `options`.
struct LaunchRecord {
  std::string layer, program, kernel, options, where;
  std::vector<size_t> global, local;
};

// An owning device buffer (move-only). Its destructor releases the memory and never throws.
class Buffer {
 public:
  Buffer() = default;
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;
  Buffer(Buffer&& o) noexcept;
  Buffer& operator=(Buffer&& o) noexcept;
  ~Buffer();
  cl_mem get() const { return mem_; }
  size_t bytes() const { return bytes_; }
  explicit operator bool() const { return mem_ != nullptr; }

 private:
  friend class Context;
  Buffer(cl_mem m, size_t bytes, Context* owner) noexcept : mem_(m), bytes_(bytes), owner_(owner) {
    if (m) mem_created();  // counted here, uncounted where released (live_mem_objects)
  }
  void reset() noexcept;
  cl_mem mem_ = nullptr;
  size_t bytes_ = 0;
  Context* owner_ = nullptr;
};

// Element type of a device tensor: float32, or half (IEEE binary16) storage of the fp16 precision
// (ModelOptions::precision: the 3D volumes; docs/design.md, "Precision").
enum class DType { F32, F16 };
inline size_t elem_size(DType t) { return t == DType::F16 ? 2 : 4; }
// float <-> IEEE half, round to nearest even (as vstore_half_rte); infinities and NaN kept, values above
// the half range become infinity (src/runtime/half.cpp).
uint16_t float_to_half(float f);
float half_to_float(uint16_t h);

// A device tensor, C order, batch 1: shape {C,H,W} or {C,D,H,W} (or any rank), float32 or half.
struct Tensor {
  Buffer buf;
  std::vector<int> shape;
  DType dtype = DType::F32;
  bool half() const { return dtype == DType::F16; }
  size_t bytes() const { return numel() * elem_size(dtype); }
  size_t numel() const;
  int dim(int i) const { return shape.at(i < 0 ? shape.size() + i : i); }
  cl_mem mem() const { return buf.get(); }
  std::string shape_str() const;  // "32x16x32x64"
};
std::string shape_str(const std::vector<int>& shape);

struct DeviceLimits {
  uint64_t max_alloc = 0;       // CL_DEVICE_MAX_MEM_ALLOC_SIZE
  uint64_t global_mem = 0;      // CL_DEVICE_GLOBAL_MEM_SIZE
  uint64_t local_mem = 0;       // CL_DEVICE_LOCAL_MEM_SIZE
  bool local_mem_dedicated = false;  // CL_DEVICE_LOCAL_MEM_TYPE == CL_LOCAL (not main memory, as on Mali)
  size_t max_work_group = 0;    // CL_DEVICE_MAX_WORK_GROUP_SIZE
  std::vector<size_t> max_work_item_sizes;
  cl_uint compute_units = 0;
  uint64_t base_align = 128;    // CL_DEVICE_MEM_BASE_ADDR_ALIGN, in bytes (sub-buffer origins)
  bool is_cpu = false;
  // Intel's OpenCL CPU runtime (the second CPU implementation beside PoCL), where some kernels and the
  // huge-page buffers have other measured defaults: it vectorizes scalar kernels across neighbouring
  // work-items (as a GPU does) and pays more per work-item than PoCL (bench/RESULTS.md).
  bool intel_cpu = false;
  // The sub-group size register-heavy kernels request (-DREQD_SG, intel_reqd_sub_group_size): 16 on
  // GPUs with cl_intel_required_subgroup_size, else 0 (DeviceProfile::sub_group under a profile).
  unsigned sub_group = 0;
  // CL_KERNEL_PREFERRED_WORK_GROUP_SIZE_MULTIPLE of the device profile (0 = none: the kernel's own)
  size_t preferred_multiple = 0;
  // The device profile these limits were planned with (Settings::device_profile; "" = the device's
  // own, device_profiles.hpp).
  std::string profile;
};

struct ContextOptions {
  bool profiling = false;  // enable CL_QUEUE_PROFILING_ENABLE and per-launch timing
};

class Context {
 public:
  // Picks the device by its flat index over all platforms (as list_devices() numbers them). The
  // settings (runtime/settings.hpp; settings_for() makes them from ModelOptions and the environment)
  // are used as given: the Context reads no environment variable.
  Context(int device_index, const Settings& settings, ContextOptions opts = {});
  ~Context();
  Context(const Context&) = delete;
  Context& operator=(const Context&) = delete;

  cl_context context() const { return ctx_; }
  cl_command_queue queue() const { return queue_; }
  cl_command_queue* queue_ptr() { return &queue_; }
  cl_device_id device() const { return device_; }
  const DeviceInfo& info() const { return info_; }
  const DeviceLimits& limits() const { return limits_; }

  // Device memory. alloc() checks the size against CL_DEVICE_MAX_MEM_ALLOC_SIZE and the live total
  // against CL_DEVICE_GLOBAL_MEM_SIZE, and throws DeviceLimitError naming `what` and the numbers.
  Buffer alloc(size_t bytes, const std::string& what);
  Tensor tensor(const std::vector<int>& shape, const std::string& what, DType dtype = DType::F32);
  // A region [offset, offset+bytes) of `parent` (offset a multiple of limits().base_align). It does not
  // count as new device memory; the parent must outlive it.
  Buffer sub_buffer(const Buffer& parent, size_t offset, size_t bytes, const std::string& what);
  // A scratch buffer shared by every op that asks for `key`, at least `bytes` long; it grows (and is
  // reallocated) only when a larger size is asked for, so steady-state runs allocate nothing.
  const Buffer& scratch(const std::string& key, size_t bytes);
  // Lends `region` (a sub-buffer of the caller's memory, e.g. the workspace's) as the scratch of `key`:
  // scratch(key, n) returns it while n <= its size, instead of allocating. An empty Buffer ends the
  // loan (the lender must end it before its memory goes). The model lends the 1x1 convolutions'
  // packed input this way, so that it lives inside the 3D volumes' memory (net::plan).
  void lend_scratch(const std::string& key, Buffer region);
  // Frees every scratch buffer the context owns (not the lent ones); the next scratch() allocates
  // again. A model under a memory budget calls it when the input size changes, so a larger scratch
  // of an earlier size never counts together with the buffers of the new one.
  void release_scratch() { scratch_.clear(); }
  void upload(const Buffer& dst, const void* src, size_t bytes, const std::string& what);
  void download(const Buffer& src, void* dst, size_t bytes, const std::string& what);
  // Host floats in and out; a half tensor converts on the way (round to nearest even going in).
  Tensor from_host(const std::vector<float>& data, const std::vector<int>& shape, const std::string& what,
                   DType dtype = DType::F32);
  std::vector<float> to_host(const Tensor& t, const std::string& what = "download");
  // The device buffer of `v` as float32, or as half when `half` (weights of the fp16 precision).
  Buffer upload_values(const std::vector<float>& v, bool half, const std::string& what);
  void fill_zero(const Buffer& b, const std::string& what);
  uint64_t live_bytes() const { return live_bytes_; }
  uint64_t peak_bytes() const { return peak_bytes_; }
  void reset_peak() { peak_bytes_ = live_bytes_; }

  // A kernel from the embedded program `program` (cl/<program>.cl) built with `options`
  // ("-DK=3 -DSTRIDE=2"). Programs are built once per (program, options) and cached on disk.
  cl_kernel kernel(const std::string& program, const std::string& name, const std::string& options = "");
  // Programs that are not part of the library (the test suite's own kernels, tests/cl/), by name ->
  // OpenCL source; kernel() finds them after the embedded ones. A name of the library is refused.
  void add_programs(const std::map<std::string, std::string>& sources);

  // Enqueues `k` over `global` (1-3 dims). With a non-empty `local`, global sizes are rounded up to
  // multiples of it (kernels guard their ranges). `where` names the layer and shapes for errors.
  void launch(cl_kernel k, const std::vector<size_t>& global, const std::vector<size_t>& local,
              const std::string& where);
  // clFinish; an error names `where` and the kernels enqueued since the previous finish (an
  // asynchronous failure can come from any of them).
  void finish(const std::string& where);
  // The `where` of the latest launch() (tests: which kernel variant a launcher chose).
  const std::string& last_launch() const { return last_since_sync_; }
  // Settings::plan_only: this context builds, allocates and enqueues nothing (see planned_handle).
  bool plan_only() const { return settings_.plan_only; }
  // Launch records (LaunchRecord): kept from now on while `on` (always under plan_only); cleared by
  // clear_launches().
  void record_launches(bool on) { record_ = on; }
  const std::vector<LaunchRecord>& launches() const { return launches_; }
  void clear_launches() { launches_.clear(); }
  // A routine that enqueues its own kernels (CLBlast): recorded as a launch of program `program`,
  // kernel `routine`, options `args`. Returns false under plan_only: the caller must not call it.
  bool external_launch(const std::string& program, const std::string& routine, const std::string& args,
                       const std::string& where);
  // CL_KERNEL_WORK_GROUP_SIZE / CL_KERNEL_PREFERRED_WORK_GROUP_SIZE_MULTIPLE of a kernel of this
  // context. Under plan_only on a real device the planned kernel's program is built (through the
  // binary cache) and the driver asked, since a driver may allow a kernel less than the device's
  // maximum work-group (Mesa's rusticl: 32 for the chunked Winograd kernel) and the launchers
  // decide on it; with a profile alone, where nothing is compiled, the profile's maximum work-group
  // and preferred multiple (0 when unknown).
  size_t kernel_work_group(cl_kernel k, const std::string& where) const;
  // Whether the driver allowed some kernel asked about fewer work-items than the device's maximum
  // work-group (then a plan from a profile alone, which cannot know that, may differ from the run).
  bool kernels_narrowed() const { return kernels_narrowed_; }
  size_t kernel_preferred_multiple(cl_kernel k, const std::string& where) const;

  // Profiling: when enabled, launch() records the kernel time (ns) under the current tag.
  bool profiling() const { return opts_.profiling; }
  void set_tag(const std::string& tag) { tag_ = tag; }
  const std::map<std::string, double>& kernel_ms() const { return kernel_ms_; }
  void clear_profile() { kernel_ms_.clear(); }
  void record_event(cl_event ev);  // adds the event's run time to the current tag, releases it

  // The settings this Context was made with; the op launchers read settings().ops at every call.
  const Settings& settings() const { return settings_; }
  // Replaces the op settings for later launches and weight uploads (validated: InputError).
  void set_op_settings(const OpSettings& ops);

  // Program cache directory in use ("" when disabled).
  const std::string& cache_dir() const { return cache_dir_; }
  // Autotuned kernel parameters of this device (runtime/tuning.hpp), loaded at construction from
  // tuning_path() (or Settings::tuning_file: a file, or "off"). set_tuning() replaces them (the tuner and
  // tests); weights uploaded earlier keep the layout of the tuning they were packed with, so set it
  // before loading a model. CLBlast parameters are installed with clblast::OverrideParameters.
  const Tuning& tuning() const { return tuning_; }
  void set_tuning(const Tuning& t);
  std::string tuning_path() const;  // "" without a cache directory
  // Number of programs compiled from source (not loaded from the cache) by this context.
  int programs_compiled() const { return programs_compiled_; }
  // Settings::dump_programs: every (program, options) this context built, with the kernels created
  // from it, the layers (tags) that used each and the work-groups launched; written at destruction
  // (program_dump.cpp) as DIR/<program>-<hash>.cl (the exact source the driver was given) and
  // DIR/plan.json. Empty unless dumping.
  struct KernelUse {
    std::string program, options, kernel;
    std::set<std::string> layers, local_sizes;
  };
  const std::map<std::string, KernelUse>& kernel_uses() const { return uses_; }
  // Writes the dump now (also done by the destructor); returns the number of program files, and
  // throws DeviceError naming the file it could not write.
  int write_program_dump() const;

 private:
  friend class Buffer;
  void released(size_t bytes) noexcept { live_bytes_ -= bytes; }
  bool defer_release_ = false;
  bool record_ = false;
  std::vector<LaunchRecord> launches_;
  void record(cl_kernel k, const size_t* g, const std::vector<size_t>& local, size_t dims, const std::string& where);
  std::vector<cl_mem> deferred_;     // Settings::defer_release: released at destruction
  std::string first_since_sync_;     // the first and last launch since the last finish()
  std::string last_since_sync_;
  long launches_since_sync_ = 0;
  cl_program build_program(const std::string& program, const std::string& options);
  // The kernel `name` of the program (program, options), built (or loaded from the cache) on first use;
  // the caller owns the handle (Context::kernel keeps it in kernels_, probe_kernel in probe_kernels_).
  cl_kernel create_kernel(const std::string& program, const std::string& name, const std::string& options);
  void load_tuning();

  ContextOptions opts_;
  Settings settings_;
  std::map<std::string, std::string> added_programs_;
  cl_platform_id platform_ = nullptr;
  cl_device_id device_ = nullptr;
  cl_context ctx_ = nullptr;
  cl_command_queue queue_ = nullptr;
  DeviceInfo info_;
  DeviceLimits limits_;
  std::string cache_dir_;
  std::string cache_key_base_;
  Tuning tuning_;
  std::map<std::string, cl_program> programs_;  // key: program + '\n' + options
  std::map<std::string, cl_kernel> kernels_;    // key: program + '\n' + options + '\n' + name
  std::map<std::string, Buffer> scratch_;
  std::map<std::string, Buffer> lent_;  // lend_scratch
  uint64_t live_bytes_ = 0;
  uint64_t peak_bytes_ = 0;
  unsigned huge_buffers_ = 0;  // huge-page buffers made so far (their start offsets, memory.cpp)
  int programs_compiled_ = 0;
  std::string tag_;
  std::map<std::string, double> kernel_ms_;
  std::map<std::string, KernelUse> uses_;        // key: as kernels_ (dump_programs only)
  std::map<cl_kernel, std::string> kernel_key_;  // kernel -> its key (program, options, name)
  // plan_only on a real device: the built kernels that planned ones stand for (kernel_work_group)
  std::map<std::string, cl_kernel> probe_kernels_;
  mutable bool kernels_narrowed_ = false;
  cl_kernel probe_kernel(cl_kernel planned);
  size_t kernel_query(cl_kernel k, cl_kernel_work_group_info what, size_t planned, const std::string& where) const;
};

// A __local kernel argument of `bytes` bytes (clSetKernelArg with a NULL value).
struct LocalMem {
  size_t bytes = 0;
};

// Sets kernel arguments in order; Buffer and Tensor pass their cl_mem.
namespace detail {
inline void set_arg(cl_kernel k, cl_uint i, const LocalMem& l, const char* name) {
  check(clSetKernelArg(k, i, l.bytes, nullptr), "clSetKernelArg", name);
}
inline void set_arg(cl_kernel k, cl_uint i, const Buffer& b, const char* name) {
  cl_mem m = b.get();
  check(clSetKernelArg(k, i, sizeof(cl_mem), &m), "clSetKernelArg", name);
}
inline void set_arg(cl_kernel k, cl_uint i, const Tensor& t, const char* name) { set_arg(k, i, t.buf, name); }
inline void set_arg(cl_kernel k, cl_uint i, cl_mem m, const char* name) {
  check(clSetKernelArg(k, i, sizeof(cl_mem), &m), "clSetKernelArg", name);
}
template <class T>
inline void set_arg(cl_kernel k, cl_uint i, const T& v, const char* name) {
  static_assert(std::is_arithmetic<T>::value, "kernel argument must be a buffer, tensor or scalar");
  check(clSetKernelArg(k, i, sizeof(T), &v), "clSetKernelArg", name);
}
}  // namespace detail

template <class... Args>
void set_args(cl_kernel k, const char* where, const Args&... args) {
  if (planned_handle(k)) return;  // Settings::plan_only: nothing is enqueued
  cl_uint i = 0;
  (detail::set_arg(k, i++, args, where), ...);
}

// Rounds n up to a multiple of m.
inline size_t round_up(size_t n, size_t m) { return m == 0 ? n : (n + m - 1) / m * m; }

}  // namespace dvanet::rt
