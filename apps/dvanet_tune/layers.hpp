// dvanet_tune's per-layer part: times every path of every convolution shape class of the network
// and validates the chosen table on the self-test fixture (apps/dvanet_tune/layers.cpp).
#pragma once
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "runtime/context.hpp"
#include "runtime/tuning.hpp"

namespace dvanet::tune {

// Median wall time (ms) of `fn` (enqueue + finish) over `runs` runs after one warm-up run.
double time_ms(rt::Context& ctx, int runs, const std::function<void()>& fn);

struct LayerOptions {
  int height = 256, width = 512, maxdisp = 192;  // the network input the layer shapes come from
  int runs = 3;
  bool quick = false;  // two direct tiles per layer instead of five (tests)
};

// Measures each available path of each layer shape class (rt::layer_key) of DVANet at the sizes the
// network gives them for `o`'s input, prints one table row per class (each path's ms, the winner) and
// returns the winners. The context's tuning is replaced while measuring and left as `base` after.
std::map<std::string, rt::LayerChoice> tune_layers(rt::Context& ctx, const LayerOptions& o, const rt::Tuning& base);

// Runs the self-test fixture of `weights` (the bundled model) on `device` with the tuning file
// `tuning_path`; true when the disparity is within the self-test's default-path limits (which are
// tighter than issue 3's mean 2e-3 / max 0.1 px). `report` gets one line with the errors.
bool validate_on_fixture(int device, const rt::Settings& settings, const std::string& weights,
                         const std::string& tuning_path, std::string& report);

}  // namespace dvanet::tune
