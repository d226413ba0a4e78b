// The Context: device selection, context and queue, the Settings it was made with, tuning, kernel
// launches and synchronisation. Split by job: faults.cpp (check, fault injection), devices.cpp
// (enumeration, list_devices), memory.cpp (buffers, limits, transfers), program_cache.cpp (builds,
// the on-disk cache of program binaries).
#include "runtime/context.hpp"

#include <clblast.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <cstdio>
#include <fstream>

#include "runtime/device_profiles.hpp"
#include "runtime/devices.hpp"
#include "runtime/program_cache.hpp"

namespace dvanet::rt {

namespace {
// Settings::mem_limit_*: lowers the device's reported limits (test aid, DVANET_DEVICE_MEM_LIMIT).
void apply_mem_limit(const Settings& s, DeviceInfo& info) {
  if (s.mem_limit_global == 0) return;
  const uint64_t g = s.mem_limit_global, a = s.mem_limit_alloc ? s.mem_limit_alloc : g;
  info.global_mem = std::min<uint64_t>(info.global_mem, g);
  info.max_alloc = std::min<uint64_t>(info.max_alloc, std::min(a, info.global_mem));
}
}  // namespace

namespace {
// The reserved range of planned handles (planned_handle): bytes of a static array that is never read
// or written (it stays untouched zero pages), handed out in turn.
constexpr size_t kPlannedHandles = size_t(1) << 20;
char planned_pool[kPlannedHandles];
std::atomic<size_t> planned_next{0};
}  // namespace

void* planned_new_handle() noexcept { return planned_pool + planned_next.fetch_add(1) % kPlannedHandles; }

bool planned_handle(const void* h) noexcept {
  // As integers: the order of pointers into different objects is unspecified.
  const uintptr_t c = reinterpret_cast<uintptr_t>(h), base = reinterpret_cast<uintptr_t>(planned_pool);
  return c >= base && c < base + kPlannedHandles;
}

Context::Context(int device_index, const Settings& settings, ContextOptions opts)
    : opts_(opts), settings_(settings) {
  validate(settings_.ops);
  record_ = settings_.plan_only;
  if (device_index == -1 && settings_.plan_only && !settings_.device_profile.empty()) {
    // The profile's device alone: its limits as the profile states them, no OpenCL call.
    const DeviceProfile& p = find_device_profile(settings_.device_profile, "device profile");
    info_.index = -1;
    info_.platform = "device profile " + std::string(p.name);
    info_.name = p.description;
    info_.vendor = p.vendor;
    info_.type = p.is_cpu ? "CPU" : "GPU";
    info_.global_mem = p.global_mem;
    info_.max_alloc = p.max_alloc;
    info_.compute_units = p.compute_units;
    limits_.max_alloc = limits_.global_mem = limits_.local_mem = UINT64_MAX;
    limits_.max_work_item_sizes.assign(3, SIZE_MAX);
    limits_.compute_units = UINT32_MAX;
    apply_device_profile(p, limits_);
    if (!settings_.tuning_file.empty() && settings_.tuning_file != "off") load_tuning();
    return;
  }
  if (settings_.fault_at > 0) set_fault_injection(settings_.fault_at, settings_.fault_status);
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
  apply_mem_limit(settings_, info_);
  defer_release_ = settings_.defer_release;
  limits_.max_alloc = info_.max_alloc;
  limits_.global_mem = info_.global_mem;
  limits_.local_mem = device_val<cl_ulong>(device_, CL_DEVICE_LOCAL_MEM_SIZE);
  limits_.local_mem_dedicated = device_val<cl_device_local_mem_type>(device_, CL_DEVICE_LOCAL_MEM_TYPE) == CL_LOCAL;
  limits_.max_work_group = device_val<size_t>(device_, CL_DEVICE_MAX_WORK_GROUP_SIZE);
  limits_.compute_units = info_.compute_units;
  limits_.is_cpu = info_.type == "CPU";
  limits_.intel_cpu = limits_.is_cpu && info_.platform.find("Intel") != std::string::npos;
  if (!limits_.is_cpu &&
      device_str(device_, CL_DEVICE_EXTENSIONS).find("cl_intel_required_subgroup_size") != std::string::npos)
    limits_.sub_group = 16;
  limits_.base_align = std::max<uint64_t>(1, device_val<cl_uint>(device_, CL_DEVICE_MEM_BASE_ADDR_ALIGN) / 8);
  {
    cl_uint dims = device_val<cl_uint>(device_, CL_DEVICE_MAX_WORK_ITEM_DIMENSIONS);
    limits_.max_work_item_sizes.assign(dims, 0);
    if (dims) clGetDeviceInfo(device_, CL_DEVICE_MAX_WORK_ITEM_SIZES, sizeof(size_t) * dims,
                              limits_.max_work_item_sizes.data(), nullptr);
  }
  if (!settings_.device_profile.empty())
    apply_device_profile(find_device_profile(settings_.device_profile, "device profile"), limits_);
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
  cache_dir_ = settings_.cache_dir;
  remove_stale_cache_temps(cache_dir_);  // left by processes killed while writing an entry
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
  if (settings_.tuning_file == "off") return;
  if (!settings_.tuning_file.empty()) path = settings_.tuning_file;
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
  if (!t.clblast_xgemm.empty() && device_) {
    const auto st = clblast::OverrideParameters(device_, "Xgemm", clblast::Precision::kSingle, t.clblast_xgemm);
    if (st != clblast::StatusCode::kSuccess)
      throw ClError("clblast::OverrideParameters", int(st), "Xgemm parameters of " + t.source);
  }
  tuning_ = t;
}

void Context::set_op_settings(const OpSettings& ops) {
  validate(ops);
  settings_.ops = ops;
}

Context::~Context() {
  if (!settings_.dump_programs.empty()) {
    try {
      write_program_dump();
    } catch (const std::exception& e) {
      std::fprintf(stderr, "dvanet-cl: warning: program dump not written: %s\n", e.what());
    }
  }
  // CLBlast caches the programs and kernels it builds per (context, device) in process-wide maps;
  // release them while our context is alive (else they outlive it, and a later context at the
  // same address could even be handed them; under oclgrind the exit-time release corrupted the
  // heap in about half the runs). Other live contexts only lose their cached CLBlast builds.
  clblast::ClearCache();
  scratch_.clear();
  lent_.clear();
  for (cl_mem m : deferred_) {
    clReleaseMemObject(m);
    mem_released();
  }
  for (auto& kv : kernels_)
    if (!planned_handle(kv.second)) clReleaseKernel(kv.second);
  for (auto& kv : probe_kernels_) clReleaseKernel(kv.second);
  for (auto& kv : programs_) clReleaseProgram(kv.second);
  if (queue_) {
    clFinish(queue_);
    clReleaseCommandQueue(queue_);
  }
  if (ctx_) clReleaseContext(ctx_);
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
  if (record_) record(k, g, local, global.size(), where);
  if (!settings_.dump_programs.empty() && !local.empty()) {
    auto it = kernel_key_.find(k);
    if (it != kernel_key_.end()) {
      std::string ls;
      for (size_t i = 0; i < local.size(); ++i) ls += (i ? "x" : "") + std::to_string(local[i]);
      uses_[it->second].local_sizes.insert(ls);
    }
  }
  if (planned_handle(k)) return;  // plan only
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

void Context::record(cl_kernel k, const size_t* g, const std::vector<size_t>& local, size_t dims,
                     const std::string& where) {
  LaunchRecord r;
  r.layer = tag_.empty() ? "untagged" : tag_;
  r.where = where;
  r.global.assign(g, g + dims);
  r.local = local;
  const auto it = kernel_key_.find(k);
  if (it != kernel_key_.end()) {
    // key: program '\n' options '\n' kernel name (Context::kernel)
    const std::string& key = it->second;
    const size_t a = key.find('\n'), b = key.rfind('\n');
    r.program = key.substr(0, a);
    r.options = key.substr(a + 1, b - a - 1);
    r.kernel = key.substr(b + 1);
  }
  launches_.push_back(std::move(r));
}

bool Context::external_launch(const std::string& program, const std::string& routine, const std::string& args,
                              const std::string& where) {
  if (record_) {
    LaunchRecord r;
    r.layer = tag_.empty() ? "untagged" : tag_;
    r.program = program;
    r.kernel = routine;
    r.options = args;
    r.where = where;
    launches_.push_back(std::move(r));
  }
  if (settings_.plan_only) return false;
  if (launches_since_sync_++ == 0) first_since_sync_ = where;
  last_since_sync_ = where;
  return true;
}

namespace {
// A size_t of clGetKernelWorkGroupInfo of a built kernel.
size_t kernel_size_info(cl_kernel k, cl_device_id dev, cl_kernel_work_group_info what, const std::string& where) {
  size_t v = 0;
  check(clGetKernelWorkGroupInfo(k, dev, what, sizeof v, &v, nullptr), "clGetKernelWorkGroupInfo", where);
  return v;
}
}  // namespace

cl_kernel Context::probe_kernel(cl_kernel planned) {
  const std::string& kkey = kernel_key_.at(planned);  // program \n options \n name
  if (auto it = probe_kernels_.find(kkey); it != probe_kernels_.end()) return it->second;
  const size_t a = kkey.find('\n'), b = kkey.rfind('\n');
  cl_kernel k = create_kernel(kkey.substr(0, a), kkey.substr(b + 1), kkey.substr(a + 1, b - a - 1));
  probe_kernels_[kkey] = k;
  return k;
}

// A planned kernel on a real device is asked through the built kernel it stands for (logically
// const: building its program only fills the context's caches); with a profile alone, `planned`.
size_t Context::kernel_query(cl_kernel k, cl_kernel_work_group_info what, size_t planned, const std::string& where) const {
  if (planned_handle(k) && !device_) return planned;
  const cl_kernel real = planned_handle(k) ? const_cast<Context*>(this)->probe_kernel(k) : k;
  return kernel_size_info(real, device_, what, where);
}

size_t Context::kernel_work_group(cl_kernel k, const std::string& where) const {
  const size_t v = kernel_query(k, CL_KERNEL_WORK_GROUP_SIZE, limits_.max_work_group, where);
  if (v < limits_.max_work_group) kernels_narrowed_ = true;
  return v;
}

size_t Context::kernel_preferred_multiple(cl_kernel k, const std::string& where) const {
  return kernel_query(k, CL_KERNEL_PREFERRED_WORK_GROUP_SIZE_MULTIPLE, limits_.preferred_multiple, where);
}

void Context::finish(const std::string& where) {
  if (settings_.plan_only) {
    launches_since_sync_ = 0;
    return;
  }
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
