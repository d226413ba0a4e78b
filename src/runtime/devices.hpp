// Device enumeration and queries shared by the Context and list_devices() (private to the library).
#pragma once
#include "runtime/context.hpp"

namespace dvanet::rt {

struct FlatDevice {
  cl_platform_id platform;
  cl_device_id device;
};

// Every device of every platform, in list_devices() order. Throws DeviceError (with an install hint)
// when there is no platform or no device.
std::vector<FlatDevice> all_devices();
DeviceInfo describe(int index, const FlatDevice& fd);
// String properties ("" when the query fails).
std::string platform_str(cl_platform_id p, cl_platform_info what);
std::string device_str(cl_device_id d, cl_device_info what);

template <class T>
T device_val(cl_device_id d, cl_device_info what) {
  T v{};
  clGetDeviceInfo(d, what, sizeof(T), &v, nullptr);
  return v;
}

}  // namespace dvanet::rt
