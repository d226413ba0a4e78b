// The library's internal way to build a dvanet::Model with explicit rt::Settings (tests and tools),
// instead of the public Model(options), which takes rt::settings_for(options): the options, then
// the DVANET_* environment overrides. Not part of the public API and not exported from
// libdvanet.so: only code linked against the internal library (dvanet_internal) can call it.
#pragma once
#include "dvanet/dvanet.hpp"
#include "runtime/settings.hpp"

namespace dvanet {

struct ModelAccess {
  // `settings` used as given; device, weights, maxdisp and profiling still come from `options`.
  static Model make(const ModelOptions& options, const rt::Settings& settings);
  // The tiles' context and blend widths (src/model/tiling.hpp) of `model`, for the overlap
  // measurement (bench/tiles_measure.cpp) and the tests that show a narrower overlap is worse.
  static void set_tile_params(Model& model, int context, int blend);
  static void tile_params(const Model& model, int* context, int* blend);
  // tiling::Params::mean_passes (0: every tile its own SE means, as before exact tiles) and
  // means_layout (false: the pre-pass on the tiles' own layout), for bench/tiles_measure --passes
  // and the tests of the iterated means.
  static void set_mean_passes(Model& model, int passes, bool own_layout = true);
  // The SE means' pre-pass of a tiled pair (src/model/tiling.cpp, "Exact tiles"): its tiles along x
  // and y (1 x 1: the whole pair, one exact pass), its passes and planned bytes (weights included);
  // zeros when the pair runs whole. Internal: a field in the public TilePlan would change its layout
  // (and RunPlan's), an ABI break (docs/architecture.md, "Compatibility rule").
  struct MeansPlan {
    int tiles_x = 0, tiles_y = 0, passes = 0;
    uint64_t bytes = 0;
  };
  static MeansPlan means_plan(const Model& model, int width, int height, const RunOptions& run = {});
  // ModelOptions::max_device_memory of a built model (the sweep tries many budgets on one model).
  static void set_max_device_memory(Model& model, uint64_t bytes);
  // Launch records of the model's runs from now on while `on` (rt::Context::record_launches; the
  // records so far are dropped), and the records (the test that the plan equals what runs).
  static void record_launches(Model& model, bool on);
  static std::vector<PlannedLaunch> launches(const Model& model);
  // rt::Context::kernels_narrowed of the model's context.
  static bool kernels_narrowed(const Model& model);
  // Model::plan with explicit settings (plan_only is set here).
  static RunPlan plan(const ModelOptions& options, rt::Settings settings, int width, int height, const RunOptions& run);
};

}  // namespace dvanet
