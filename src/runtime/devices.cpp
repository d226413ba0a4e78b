// Device enumeration (all_devices, describe) and the public list_devices() / version().
#include "runtime/devices.hpp"

#include <CL/cl_ext.h>

namespace dvanet::rt {

namespace {
// A string property of an OpenCL object through its clGet*Info call (size query, then the value,
// trailing NULs dropped); "" when the call fails.
template <class Object, class Param>
std::string info_str(cl_int (*get)(Object, Param, size_t, void*, size_t*), Object o, Param what) {
  size_t n = 0;
  if (get(o, what, 0, nullptr, &n) != CL_SUCCESS || n == 0) return "";
  std::string s(n, '\0');
  get(o, what, n, s.data(), nullptr);
  while (!s.empty() && s.back() == '\0') s.pop_back();
  return s;
}
}  // namespace

std::string device_str(cl_device_id d, cl_device_info what) { return info_str(clGetDeviceInfo, d, what); }

std::string platform_str(cl_platform_id p, cl_platform_info what) { return info_str(clGetPlatformInfo, p, what); }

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
