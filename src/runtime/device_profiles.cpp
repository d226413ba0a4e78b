// The built-in device profiles (device_profiles.hpp) and how a Context applies one.
#include "runtime/device_profiles.hpp"

#include <algorithm>

#include "dvanet/errors.hpp"
#include "runtime/context.hpp"

namespace dvanet::rt {

namespace {
constexpr uint64_t KiB = 1024, MiB = KiB * 1024, GiB = MiB * 1024;
}  // namespace

const std::vector<DeviceProfile>& device_profiles() {
  // name, description, vendor, cpu, intel cpu, local mem, local is CL_LOCAL, max work-group,
  // max work-item sizes, preferred multiple, compute units, global mem, max alloc, fp16, sub-group
  static const std::vector<DeviceProfile> table = {
      {"nvidia-h100", "NVIDIA H100 SXM 80 GB (Hopper, sm_90), NVIDIA's OpenCL driver", "NVIDIA Corporation", false,
       false, 48 * KiB, true, 1024, {1024, 1024, 64}, 32, 132, 79 * GiB, 79 * GiB / 4, false, 0},
      {"nvidia-rtx4090", "NVIDIA GeForce RTX 4090 24 GB (Ada, sm_89), NVIDIA's OpenCL driver", "NVIDIA Corporation",
       false, false, 48 * KiB, true, 1024, {1024, 1024, 64}, 32, 128, 23 * GiB + 600 * MiB, (23 * GiB + 600 * MiB) / 4,
       false, 0},
      {"amd-mi250", "AMD Instinct MI250, one GCD (CDNA2, gfx90a, wave64), ROCm OpenCL", "Advanced Micro Devices, Inc.",
       false, false, 64 * KiB, true, 256, {1024, 1024, 1024}, 64, 104, 64 * GiB, 54 * GiB, true, 0},
      {"amd-rx7900", "AMD Radeon RX 7900 XTX 24 GB (RDNA3, gfx1100, wave32), ROCm OpenCL", "Advanced Micro Devices, Inc.",
       false, false, 64 * KiB, true, 256, {1024, 1024, 1024}, 32, 48, 24 * GiB - 16 * MiB, 20 * GiB, true, 0},
      {"intel-arc-a770", "Intel Arc A770 16 GB (Xe-HPG, DG2-512), Intel's compute runtime", "Intel(R) Corporation",
       false, false, 64 * KiB, true, 1024, {1024, 1024, 1024}, 16, 512, 15 * GiB, 4 * GiB - 8 * KiB, true, 16},
      {"arm-mali-g710", "Arm Mali-G710 MC10 (Valhall, 8 GB shared), Arm's OpenCL driver; local memory in main memory",
       "ARM", false, false, 32 * KiB, false, 1024, {1024, 1024, 1024}, 16, 10, 8 * GiB, 2 * GiB, true, 0},
      {"pocl-cpu", "PoCL 3.1 on a 2-core x86-64 CPU (the CI machines; clinfo)", "GenuineIntel", true, false,
       2 * MiB, false, 4096, {4096, 4096, 4096}, 8, 2, 21 * GiB, 8 * GiB, false, 0},
  };
  return table;
}

const DeviceProfile& find_device_profile(const std::string& name, const std::string& what) {
  for (const auto& p : device_profiles())
    if (name == p.name) return p;
  std::string known;
  for (const auto& p : device_profiles()) known += std::string(known.empty() ? "" : ", ") + p.name;
  throw InputError(what + "='" + name + "': unknown device profile (known: " + known + ")");
}

void apply_device_profile(const DeviceProfile& p, DeviceLimits& l) {
  l.profile = p.name;
  l.is_cpu = p.is_cpu;
  l.intel_cpu = p.intel_cpu;
  l.sub_group = p.sub_group;
  l.preferred_multiple = p.preferred_multiple;
  l.local_mem_dedicated = p.local_mem_dedicated;
  l.local_mem = std::min<uint64_t>(l.local_mem, p.local_mem);
  l.global_mem = std::min<uint64_t>(l.global_mem, p.global_mem);
  l.max_alloc = std::min<uint64_t>(l.max_alloc, std::min(p.max_alloc, l.global_mem));
  l.max_work_group = l.max_work_group ? std::min(l.max_work_group, p.max_work_group) : p.max_work_group;
  for (size_t i = 0; i < l.max_work_item_sizes.size() && i < 3; ++i)
    l.max_work_item_sizes[i] = std::min(l.max_work_item_sizes[i], p.max_work_item[i]);
  l.compute_units = std::min<cl_uint>(l.compute_units, p.compute_units);
}

}  // namespace dvanet::rt
