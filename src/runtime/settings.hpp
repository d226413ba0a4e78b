// The library's settings: one value, made once from the ModelOptions fields and the documented
// DVANET_* environment overrides (settings_for(), the only code of the library that reads the
// environment), handed to the Context, and read by the launchers from it (ctx.settings()).
//
// The README's section "Settings" has the one table of every variable (values, default, effect, the
// ModelOptions field); settings_for() in settings.cpp is its code. An empty value is the same as an
// unset variable (except DVANET_CL_CACHE_DIR, where "" means off, as before). An invalid value throws
// InputError naming the variable and the accepted values.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"

namespace dvanet::rt {

using dvanet::Conv2dPath;  // include/dvanet/dvanet.hpp
using dvanet::Conv3dPath;
using dvanet::Precision;

// A choice the device class (device_class.hpp) makes unless a setting forces it one way.
enum class Toggle { Auto, Off, On };
// Auto -> the device's default, else the forced value.
constexpr bool resolve(Toggle t, bool device_default) { return t == Toggle::Auto ? device_default : t == Toggle::On; }

// Mapping of the direct conv3d kernel (cl/conv3d_rows.cl, cl/conv3d_interleaved.cl): Auto = the
// device's default (rows on CPUs, interleaved on GPUs); Rows = global {x tiles, channel blocks, rows};
// Linear = (row, x tile) in one dimension, branch-free borders, work-group from the kernel's preferred
// multiple (conv3d_rows.cl with LINEAR=1); Interleaved = a work-group of LW x LC work-items owns LW*XB
// positions of one row, work-item l the positions l + xx*LW, so neighbouring work-items touch
// neighbouring addresses (cl/conv3d_interleaved.cl).
enum class Conv3dMap { Auto, Rows, Linear, Interleaved };
// Variant of the dense conv2d kernel (cl/conv2d_dense.cl): Auto = the device's default (channels on
// CPUs unless a (VW, XV) is set or tuned, pixels on GPUs); Pixels = VW x XV pixels x 8 channels, the
// weights broadcast; Channels = -DCHV=1: 8 channels in a vector x 8 pixels, the inputs broadcast.
// Both give the same numbers up to rounding.
enum class DenseMap { Auto, Pixels, Channels };
// Work-item layout of the whole-block Winograd kernel: Auto = the device's default; Cpu = channel-lane
// transforms (cl/conv3d_winograd.cl CH_OUT / IN4); Gpu = one channel per work-item in the transforms.
// Both give the same numbers.
enum class WinogradLayout { Auto, Cpu, Gpu };

// What the op launchers read at every call (conv paths, register tiles) or at every weight upload
// (tiles and Winograd m define the weight layouts; the CLBlast conv3d path its extra copy).
// Context::set_op_settings() changes them for later calls; weights keep the layout they were
// uploaded with (a launch with another tile is refused, naming the layer).
struct OpSettings {
  Conv2dPath conv2d_path = Conv2dPath::Auto;  // Auto: the tuning's per-layer table, else direct
  int conv2d_vw = 0, conv2d_xv = 0;  // 0, 0: the device's default or tuned tile; else VW 1|4|8, XV 1..8
  DenseMap conv2d_dense_map = DenseMap::Auto;
  Conv3dPath conv3d_path = Conv3dPath::Auto;
  int conv3d_cob = 0, conv3d_xb = 0;  // 0, 0: the device's default or tuned tile; else COB 1|4|8|16, XB 1..32
  int winograd_m = 2;                 // 2 or 4
  Conv3dMap conv3d_map = Conv3dMap::Auto;
  // Interleaved mapping only: the work-group {LW, LC} (LW work-items along x, LC channel blocks;
  // 0, 0 = the launcher's choice; DVANET_CONV3D_LOCAL=<lw>x<lc>) and the local-memory staging of the
  // input rows (Auto = where the device's local memory is CL_LOCAL; DVANET_CONV3D_STAGE).
  int conv3d_lw = 0, conv3d_lc = 0;
  Toggle conv3d_stage = Toggle::Auto;
  // The Cout == 1 layers (the classifier heads): On = the dedicated reduction kernel
  // (cl/conv3d_head.cl), Off = the direct kernel's mapping as above, Auto = the device class's choice
  // (DVANET_CONV3D_HEAD).
  Toggle conv3d_head = Toggle::Auto;
  WinogradLayout winograd_layout = WinogradLayout::Auto;
  // Test aid: the local memory (bytes) the launchers plan with is at most this (0 = the device's
  // CL_DEVICE_LOCAL_MEM_SIZE), so that a CPU device chooses its kernels as a GPU with that much would.
  uint64_t local_mem_limit = 0;
};

struct Settings {
  std::string cache_dir;    // program cache directory, resolved; "" = no disk cache
  std::string tuning_file;  // "" = tune-<device hash>.txt in cache_dir, "off" = built-in defaults, else a file
  // Test aids: caps of the device's reported CL_DEVICE_GLOBAL_MEM_SIZE / CL_DEVICE_MAX_MEM_ALLOC_SIZE
  // in bytes (0 = the device's; only ever lowered; mem_limit_alloc 0 with a global cap = the cap).
  uint64_t mem_limit_global = 0;
  uint64_t mem_limit_alloc = 0;
  // Keep released buffers until the Context is destroyed (oclgrind 21.10's --uninitialized check
  // loses track of a buffer slot that is freed and reused for a larger buffer).
  bool defer_release = false;
  // Buffers of 4 MiB and more in 2 MiB-aligned host memory advised for transparent huge pages
  // (memory.cpp, huge_host_alloc): Auto = on Intel's CPU runtime (where it was measured faster; on
  // PoCL the network ran no faster), On = on every CPU device, Off = never. GPUs never.
  // DVANET_HUGE_PAGES=auto|0|1.
  Toggle huge_pages = Toggle::Auto;
  // Plan as this device would (device_profiles.hpp; DVANET_DEVICE_PROFILE=NAME; "" = the device's own).
  std::string device_profile;
  // Write the programs this Context builds, as the driver got them, and their uses to this folder at
  // destruction (DVANET_DUMP_PROGRAMS=DIR, `dvanet_cl --dump-programs DIR`; "" = off).
  std::string dump_programs;
  // Plan only (Model::plan, `dvanet_cl --plan`): the Context builds, allocates, transfers and
  // enqueues nothing; every launch is recorded (Context::launches) as the launchers decided it. With
  // a device_profile and device index -1 the device is the profile's alone, its limits uncapped, and
  // no OpenCL call is made at all (no OpenCL device is needed); tuning then comes only from an
  // explicit tuning_file.
  bool plan_only = false;
  // When fault_at > 0, the Context's constructor arms set_fault_injection(fault_at, fault_status):
  // the fault_at-th checked OpenCL call from then on (its own calls included) reports fault_status.
  long fault_at = 0;
  int fault_status = -5;  // CL_OUT_OF_RESOURCES
  // Storage of the volumes and the 3D weights (ModelOptions::precision, DVANET_PRECISION): read when the
  // weights are uploaded and the workspace is planned; fixed for the Context's lifetime.
  Precision precision = Precision::FP32;
  OpSettings ops;
};

// The settings of a Model made with `o`: its fields, then the DVANET_* environment overrides (the
// table above). Throws InputError for an invalid field or variable value.
Settings settings_for(const ModelOptions& o);

// One environment variable: its README row (Variable, Values, Default, What it does, ModelOptions
// field) and how it sets the Settings (`cache` collects DVANET_CL_CACHE_DIR; InputError naming the
// variable and the accepted values); apply is null for a variable read outside the library.
struct EnvSetting {
  const char* name;
  const char* values;
  const char* default_value;
  const char* doc;
  const char* field;
  void (*apply)(const std::string& value, Settings& s, std::string& cache);
};
// Every variable, in the README table's order: the one declaration of each (settings.cpp).
const std::vector<EnvSetting>& env_settings();
// The README "Settings" table (header, separator, one row a variable), generated from env_settings().
std::string settings_markdown();

// Throws InputError naming the field when a value is out of range (Context calls it).
void validate(const OpSettings& ops);

// Parsers shared by the environment overrides and the command-line tools; `what` names the
// variable or option in the error message.
Conv3dPath parse_conv3d_path(const std::string& value, const std::string& what);
Conv2dPath parse_conv2d_path(const std::string& value, const std::string& what);
Precision parse_precision(const std::string& value, const std::string& what);
const char* to_string(Precision p);
const char* to_string(Conv3dPath p);
const char* to_string(Conv2dPath p);

}  // namespace dvanet::rt
