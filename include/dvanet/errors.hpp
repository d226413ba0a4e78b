// Typed errors of dvanet-cl. Every error names what failed: the file, key, option, layer, shape or
// device limit concerned. Two families: InputError (bad user input: files, weights, sizes, options;
// the CLI exits with 2) and DeviceError (OpenCL failures and device limits; the CLI exits with 3).
#pragma once
#include <stdexcept>
#include <string>

#include "dvanet/export.hpp"

namespace dvanet {

class DVANET_API Error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Bad input: a missing or corrupt file, an image of the wrong size, an invalid option.
class DVANET_API InputError : public Error {
 public:
  using Error::Error;
};

// A weights file that cannot be used: corrupt, refused by the restricted reader, wrong keys.
class DVANET_API WeightsError : public InputError {
 public:
  using InputError::InputError;
};

// The OpenCL runtime or the device failed, or a device limit would be exceeded.
class DVANET_API DeviceError : public Error {
 public:
  using Error::Error;
};

// A failing OpenCL call: `call` is the API function, `status` its return code, `where` the layer
// and shapes concerned. what() = "<call> failed with <CL_STATUS_NAME> (<status>) in <where>".
class DVANET_API ClError : public DeviceError {
 public:
  ClError(std::string call, int status, std::string where);
  const std::string& call() const noexcept { return call_; }
  int status() const noexcept { return status_; }
  const std::string& where() const noexcept { return where_; }

 private:
  std::string call_;
  int status_;
  std::string where_;
};

// A kernel program that failed to build; log() is the device compiler's full build log.
class DVANET_API BuildError : public DeviceError {
 public:
  BuildError(const std::string& program, const std::string& options, const std::string& log);
  const std::string& log() const noexcept { return log_; }

 private:
  std::string log_;
};

// A request that exceeds a device limit (buffer size, total memory, work-group size).
class DVANET_API DeviceLimitError : public DeviceError {
 public:
  using DeviceError::DeviceError;
};

// The name of an OpenCL status code ("CL_OUT_OF_RESOURCES"), or "UNKNOWN_CL_ERROR".
DVANET_API const char* cl_status_name(int status) noexcept;

}  // namespace dvanet
