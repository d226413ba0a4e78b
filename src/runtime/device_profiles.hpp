// Device profiles: the limits the launchers plan with, as named data records.
//
// A Context normally plans with the limits its device reports (DeviceLimits, context.hpp). With a
// profile (Settings::device_profile, DVANET_DEVICE_PROFILE=NAME) it plans as the named device would:
// its type (the device-class defaults of every launcher), whether its local memory is its own, and
// each size limit (local and global memory, largest allocation, work-group and work-item sizes,
// compute units) taken from the profile but capped by the real device's, so that a run never asks
// for more than the device it runs on has. The kernels then run on the device at hand: the GPU plans
// are checked on PoCL, oclgrind or any CPU runtime, and `DVANET_DUMP_PROGRAMS` records the exact
// programs such a GPU's driver would be given (tools/gpu/compile_matrix.sh compiles them with the
// vendors' compilers).
//
// The GPU records hold what each vendor's OpenCL driver reports for that device (public clinfo
// figures and vendor documentation, not measured here: no GPU has been lent to the project); the CPU
// records were read with clinfo on the machines of docs/testing.md.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace dvanet::rt {

struct DeviceLimits;

struct DeviceProfile {
  const char* name;         // DVANET_DEVICE_PROFILE value
  const char* description;  // the device, its architecture and the compiler target
  const char* vendor;
  bool is_cpu;
  bool intel_cpu;            // Intel's OpenCL CPU runtime (its measured defaults)
  uint64_t local_mem;        // CL_DEVICE_LOCAL_MEM_SIZE
  bool local_mem_dedicated;  // CL_DEVICE_LOCAL_MEM_TYPE == CL_LOCAL
  size_t max_work_group;     // CL_DEVICE_MAX_WORK_GROUP_SIZE
  size_t max_work_item[3];   // CL_DEVICE_MAX_WORK_ITEM_SIZES
  size_t preferred_multiple; // CL_KERNEL_PREFERRED_WORK_GROUP_SIZE_MULTIPLE (warp / wave / SIMD width)
  unsigned compute_units;    // CL_DEVICE_MAX_COMPUTE_UNITS
  uint64_t global_mem;       // CL_DEVICE_GLOBAL_MEM_SIZE
  uint64_t max_alloc;        // CL_DEVICE_MAX_MEM_ALLOC_SIZE
  bool fp16;                 // cl_khr_fp16 reported
  // The sub-group size the register-heavy kernels ask for (intel_reqd_sub_group_size) where the
  // compiler's own choice is narrower: Intel GPUs 16 (IGC picks SIMD8 for the chunked Winograd kernel,
  // which fits SIMD16 without a spill: tools/gpu/compile_matrix.py); 0 = the compiler's choice.
  unsigned sub_group;
};

// Every built-in profile, in the order `dvanet_cl --list-profiles` prints them.
const std::vector<DeviceProfile>& device_profiles();

// The profile of that name; InputError naming `what` and the known names when there is none.
const DeviceProfile& find_device_profile(const std::string& name, const std::string& what);

// Plan as `p` would on a device that reports `real`: the type and local-memory kind from the
// profile, every size the smaller of the two.
void apply_device_profile(const DeviceProfile& p, DeviceLimits& real);

}  // namespace dvanet::rt
