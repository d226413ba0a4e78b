// dvanet-cl public API: DVANet stereo matching through OpenCL.
//
//   auto devices = dvanet::list_devices();
//   dvanet::Model model({/*device*/ 0, "models/dvanet_synth.safetensors", /*maxdisp*/ 192});
//   dvanet::Outputs out = model.run(left, right);   // 8-bit RGB images of the same size
//   // out.disparity: H x W floats (pixels, left view); out.depth_norm: H x W
//
// Thread safety: a Model is not thread-safe; use one Model per thread (several Models may share a
// device, and may be constructed and run concurrently; they share the on-disk program cache
// safely). list_devices() may be called from any thread. Results are deterministic: the same
// input gives bit-identical outputs across runs and across Model instances on the same device
// (tests/test_threads.cpp, also run under ThreadSanitizer).
#pragma once
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "dvanet/errors.hpp"
#include "dvanet/export.hpp"

namespace dvanet {

// The library's version, "MAJOR.MINOR.PATCH" (the package's; MAJOR is the SONAME's number).
DVANET_API const char* version() noexcept;

struct DeviceInfo {
  int index = 0;            // flat index over all platforms
  std::string platform;     // CL_PLATFORM_NAME
  std::string name;         // CL_DEVICE_NAME
  std::string vendor;       // CL_DEVICE_VENDOR
  std::string type;         // "CPU", "GPU", "ACCELERATOR", "OTHER"
  std::string version;      // CL_DEVICE_VERSION
  std::string driver;       // CL_DRIVER_VERSION
  uint64_t global_mem = 0;  // bytes
  uint64_t max_alloc = 0;   // bytes
  unsigned compute_units = 0;
};

// Every OpenCL device of every platform. Throws DeviceError when no platform is installed (with a
// hint to install pocl-opencl-icd or a GPU driver).
DVANET_API std::vector<DeviceInfo> list_devices();

// An 8-bit RGB image (not BGR), rows top to bottom, 3 bytes a pixel, no row padding.
struct ImageRGB8 {
  int width = 0;
  int height = 0;
  std::vector<uint8_t> data;  // width * height * 3
};

// Which kernels run the 3x3x3 (and 1x1x1) 3D convolutions. Auto: per layer, the device's tuning table
// (dvanet_tune; else the built-in table of its device type), and for a layer in neither: Winograd
// F(m^3, 3^3) for the 3x3x3 stride-1 layers with at least 16 output channels where the device's local
// memory holds a work-group's block, the register-tiled direct kernel for the others. Direct / Winograd force a
// kernel (Winograd: every 3x3x3 stride-1 layer; the others stay direct); CLBlast: im2col + SGEMM.
enum class Conv3dPath { Auto, Direct, Winograd, CLBlast };
// Which kernels run the 2D convolutions: Auto (default) = per layer, the device's tuning table (else the
// built-in table of its device type; direct for a layer in neither), or forced everywhere: the direct
// kernels or im2col + CLBlast SGEMM (depthwise layers stay direct).
enum class Conv2dPath { Direct, CLBlast, Auto };
// Storage precision of the 3D part (the cost volumes and every 3D layer's weights). FP32: float32
// everywhere (the default). FP16: the volumes and the 3D weights are stored as IEEE half and converted
// to float at every load, all arithmetic in float: about half the device memory of the volumes, a
// small disparity difference (README "Precision"). Not with Conv3dPath::CLBlast (InputError). The
// 2D feature extraction stays float32 in both.
enum class Precision { FP32, FP16 };

// Model settings. Every field after `profiling` but `scale` and `max_device_memory` can also be set by
// an environment variable, which then overrides the field (README, section "Settings", has the table
// of all variables).
struct ModelOptions {
  int device = 0;
  std::string weights;      // .ckpt of the original code or .safetensors
  int maxdisp = 0;          // multiple of 64; 0 = the model's own (its metadata, else 192)
  bool profiling = false;   // per-layer kernel times in Outputs::layer_ms
  // On-disk cache of compiled OpenCL programs: "" = $XDG_CACHE_HOME/dvanet-cl (else
  // ~/.cache/dvanet-cl), "off" = none, else this directory. (DVANET_CL_CACHE_DIR)
  std::string cache_dir;
  // Kernel parameters: "" = the device's file written by dvanet_tune into the cache directory (the
  // built-in defaults when there is none), "off" = the built-in defaults, else this file. (DVANET_TUNING)
  std::string tuning_file;
  Conv3dPath conv3d_path = Conv3dPath::Auto;  // (DVANET_CONV3D)
  // Winograd tile m of F(m^3, 3^3): 2, or 4 (about 1.1x faster end to end on PoCL, larger rounding;
  // falls back to 2 where the F(4) block does not fit the local memory). (DVANET_WINOGRAD_M)
  int winograd_m = 2;
  Conv2dPath conv2d_path = Conv2dPath::Auto;  // (DVANET_CONV2D)
  // Speed/memory trade-off (no environment variable), 0 < scale <= 1: the network runs on both views
  // area-down-sampled to round(scale * size) (at least 32 a side) with maxdisp ceil(maxdisp * scale / 64) * 64
  // (network_maxdisp()); disparity, confidence and depth_norm come back at the input size
  // (bilinear), the disparity divided by the scale in effect (scaled width / input width), so
  // maxdisp and every output stay in full-resolution pixels. docs/stereo_options.md, "Scale".
  double scale = 1.0;
  // Storage of the 3D part: FP32, or FP16 (half volumes and 3D weights, float arithmetic; README
  // "Precision"). Last, so that the earlier fields keep their offsets. (DVANET_PRECISION=fp32|fp16)
  Precision precision = Precision::FP32;
  // Device memory budget in bytes (no environment variable). 0 = the device's own limits: a pair that
  // does not fit is refused with DeviceLimitError, as before. > 0: a pair whose planned memory
  // (weights included, memory_needed()) exceeds min(budget, the device's memory), or one of whose
  // buffers exceeds CL_DEVICE_MAX_MEM_ALLOC_SIZE, runs as overlapping tiles, each planned within the
  // budget, blended in the overlaps (README "Tiles"; tile_plan() says how); DeviceLimitError only when
  // even the smallest tile does not fit. Last, so that the earlier fields keep their offsets.
  uint64_t max_device_memory = 0;
};

struct RunOptions {
  bool channel_attention = false;  // fill Outputs::channel_attention
  bool probability = false;        // fill Outputs::probability (maxdisp x H x W; large; scale 1 only)
  // Fill Outputs::confidence: per pixel, the softmax probability mass of the integer disparities
  // within +-2 px of the regressed one (computed in the regression kernel), in [0, 1].
  bool confidence = false;
  // In [0, 1]; pixels whose confidence is below it are invalid (computes the confidence; 0 = off).
  float min_confidence = 0.0f;
  // Left-right consistency threshold in pixels (> 0; 0 = off). Runs the network a second time, on the
  // horizontally flipped, swapped pair, for the right view's disparity (Outputs::disparity_right;
  // about twice the time); a left pixel x with disparity d is invalid when its match x - d (rounded)
  // falls outside the right view or |d - disparity_right(x - d)| > lr_check.
  float lr_check = 0.0f;
};

// Invalid pixels (min_confidence, lr_check) hold +infinity in Outputs::disparity (Middlebury's
// convention for "no value") and 0 in Outputs::valid; confidence, disparity_right and depth_norm are
// never marked.

// Cost of one layer, for the roofline table (include/dvanet/roofline.hpp, dvanet_bench --profile);
// the counting rules are in docs/design.md, "Roofline".
struct LayerCost {
  std::string kind;         // layer class, e.g. "Winograd 3x3x3", "deconvolution", "32->1 heads"
  double flops = 0;         // nominal: 2 x multiply-adds of the direct formula (other ops: their arithmetic)
  double gemm_flops = 0;    // Winograd layers: 2 x the multiply-adds of the batched GEMM it runs; else 0
  double bytes_read = 0;    // input(s), weights (as stored on the device), bias, residual, scale
  double bytes_written = 0; // output(s)
};

struct Outputs {
  int width = 0, height = 0;         // the input's size
  std::vector<float> disparity;      // height x width, pixels; +infinity where invalid (see above)
  std::vector<float> confidence;     // height x width in [0,1], with confidence or min_confidence
  std::vector<uint8_t> valid;        // height x width, 1 valid, 0 invalid; when a criterion is on
  std::vector<float> disparity_right;  // height x width, the right view's disparity, with lr_check
  std::vector<float> depth_norm;     // height x width, the depth branch's normalized depth map
  std::vector<float> channel_attention;  // 32 x (Hp/4) x (Wp/4) of the padded input, on request
  int att_height = 0, att_width = 0;
  std::vector<float> probability;    // maxdisp x height x width, on request
  std::map<std::string, double> stage_ms;  // feature extraction, volume, aggregation, regression
  std::map<std::string, double> layer_ms;  // per layer, only with ModelOptions::profiling
  std::map<std::string, double> layer_macs;  // multiply-accumulates per layer (convs and attention)
  std::map<std::string, LayerCost> layer_cost;  // per layer (both views summed), only with profiling
  double total_ms = 0;
};

// How a pair runs under ModelOptions::max_device_memory (Model::tile_plan). Sizes are the network's:
// the input after ModelOptions::scale, padded to a multiple of 32. Tiles overlap; each one's network
// input is its output region widened by `context` pixels on every inner side and by maxdisp more on
// the left (the whole disparity search range of its right view), and neighbours blend their
// outputs with linear weights across the overlap of the regions they keep (README "Tiles").
struct TilePlan {
  int tiles_x = 1, tiles_y = 1;         // 1 x 1: the pair runs whole
  int tile_width = 0, tile_height = 0;  // one tile's network input (all tiles have this size)
  int net_width = 0, net_height = 0;    // the whole padded pair at the network's size
  int context = 0;                      // pixels of context kept beyond each inner edge of a tile's output
  uint64_t budget = 0;                  // the budget in effect: min(max_device_memory, device memory); 0 = none
  uint64_t tile_bytes = 0;              // planned device memory of one tile's run, weights included
  uint64_t untiled_bytes = 0;           // planned device memory of the pair run whole (memory_needed)
  bool tiled() const { return tiles_x * tiles_y > 1; }
};

// One kernel launch of a planned run (Model::plan), in the order the library enqueues them.
struct PlannedLaunch {
  std::string layer;    // the layer (weights' name, or the op's) it belongs to, as Outputs::layer_ms names it
  std::string program;  // cl/<program>.cl; "clblast" for CLBlast's routines
  std::string kernel;   // the kernel's name (CLBlast: the routine, "Gemm")
  std::string options;  // the program's build options exactly as the driver gets them (CLBlast: "M=.. N=.. K=..")
  std::string where;    // the launcher's description: layer, shapes, variant
  std::vector<size_t> global, local;  // as enqueued (global rounded up to local); local empty: the driver's choice
};

// What a run would do on a device, decided by the same code that runs it, with nothing built,
// allocated or enqueued (Model::plan).
struct RunPlan {
  DeviceInfo device;           // the device planned for (a profile's: index -1, platform "device profile NAME")
  std::string profile;         // the device profile planned with ("" = the device's own limits)
  std::string device_class;    // the record of its defaults: "gpu", "intel-gpu", "cpu" or "intel-cpu" (README "Plan")
  int width = 0, height = 0;   // the pair's size
  int maxdisp = 0;             // the network's disparity range
  TilePlan tiles;              // under ModelOptions::max_device_memory
  uint64_t device_bytes = 0;   // the run's peak device memory as planned, weights included
  std::vector<PlannedLaunch> launches;
  std::map<std::string, LayerCost> layer_cost;  // per layer, as Outputs::layer_cost
};

struct PlanOptions {
  // A name of list_device_profiles(): plan for that device instead of ModelOptions::device, with its
  // limits as the profile states them and without any OpenCL device present. "" = ModelOptions::device
  // (DVANET_DEVICE_PROFILE then applies as in a run: the profile's limits capped by the device's).
  std::string device_profile;
  // A folder: write each distinct program of the plan as the exact source its driver would get
  // (FOLDER/<program>-<hash>.cl) and FOLDER/plan.json (README "Plan"); "" = none.
  std::string dump_programs;
};

// The built-in device profiles: name and description, in a fixed order.
DVANET_API std::vector<std::pair<std::string, std::string>> list_device_profiles();

class DVANET_API Model {
 public:
  explicit Model(const ModelOptions& options);
  ~Model();
  Model(Model&&) noexcept;
  Model& operator=(Model&&) noexcept;

  // Runs the network on one pair of the same size (at least 32 x 32). The input is padded to a
  // multiple of 32 at the top and right with -1 (normalized domain) and the outputs are cropped back.
  Outputs run(const ImageRGB8& left, const ImageRGB8& right, const RunOptions& options = {});

  // Device bytes (weights and buffers) a pair of this size needs (checked before any kernel runs).
  uint64_t memory_needed(int width, int height) const;
  // How run() will run a pair of this size with these options under ModelOptions::max_device_memory
  // (untiled when it fits or when there is no budget). Throws DeviceLimitError, naming the budget and
  // the smallest tile's need, when even the smallest tile does not fit the budget.
  TilePlan tile_plan(int width, int height, const RunOptions& options = {}) const;
  int maxdisp() const;  // the disparity range in use (ModelOptions::maxdisp or the model's own)
  int network_maxdisp() const;  // the range the network runs at: maxdisp() when scale is 1
  double scale() const;         // ModelOptions::scale
  // The weights file's metadata (safetensors "__metadata__"; empty for a .ckpt).
  const std::map<std::string, std::string>& metadata() const;
  const DeviceInfo& device() const;
  uint64_t peak_device_bytes() const;

  // The plan of a width x height pair with these options: every kernel launch (program, build
  // options, work sizes), the layers' costs and the peak device memory, as run() would do it, with
  // nothing built, allocated or run (PlanOptions: for which device, and the program dump). Throws as
  // run() and the constructor would (InputError, DeviceLimitError).
  static RunPlan plan(const ModelOptions& options, int width, int height, const RunOptions& run = {},
                      const PlanOptions& plan = {});

  struct Impl;  // opaque (pimpl): the class's layout is one pointer, whatever the library version

 private:
  // The library's own ways in (tests and tools: a Model with explicit internal settings) go through
  // ModelAccess (src/model/model_access.hpp), which is not part of the public API.
  friend struct ModelAccess;
  explicit Model(std::unique_ptr<Impl> impl) noexcept;
  std::unique_ptr<Impl> impl_;
};

// ---- Device self-test (dvanet_cl --self-test): does this device compute DVANet correctly?
// Runs a small fixture (a 128x96 crop of the bundled example and its float64 disparity from the
// PyTorch reference, models/dvanet_synth.selftest.bin) through the bundled model on every kernel
// path: the default one first, then each alternative (conv3d direct, Winograd F(2) everywhere,
// Winograd F(4), CLBlast; conv2d CLBlast; fp16 storage), and compares each disparity with the float64 answer.
struct SelfTestOptions {
  int device = 0;
  std::string weights;  // the weights file, required (the bundled model: dvanet_cl finds it; Python ships it)
  std::string fixture;  // "" = next to the weights: NAME.selftest.bin for NAME.safetensors
};
struct SelfTestPath {
  std::string name;                  // e.g. "conv3d direct"
  bool is_default = false;           // the path a plain Model takes (with the DVANET_* overrides)
  bool ran = false;                  // false: the device does not support it (note says why)
  bool pass = false;                 // ran, every value finite, mean and max within the bars
  double mean_abs = 0, max_abs = 0;  // |disparity - float64 answer|, pixels
  double mean_bar = 0, max_bar = 0;  // the limits of this path (README "Checking a new device")
  double seconds = 0;                // model construction and one run
  std::string note;                  // the error, when it did not run or failed with one
};
struct SelfTestReport {
  DeviceInfo device;
  std::string weights, fixture;
  int width = 0, height = 0, maxdisp = 0;
  std::vector<SelfTestPath> paths;  // paths[0] is the default path
  bool default_pass = false;        // the verdict: the default path passed
};
// Throws InputError for a missing or damaged fixture, or one made for another weights file.
DVANET_API SelfTestReport self_test(const SelfTestOptions& options = {});

}  // namespace dvanet
