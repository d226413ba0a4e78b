// Per-layer roofline table of one profiled run (docs/design.md, "Roofline"): for each layer its FLOPs,
// bytes, kernel time, achieved rate and share of an SGEMM ceiling, and totals per layer class.
//
//   dvanet::ModelOptions o; o.weights = "w.ckpt"; o.profiling = true;
//   dvanet::Model m(o);
//   auto out = m.run(left, right);
//   auto t = dvanet::roofline(out.layer_ms, out.layer_cost, 250.0 /* SGEMM GFLOP/s */);
#pragma once

#include <map>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"

namespace dvanet {

struct RooflineRow {
  std::string name;  // layer name (or, in RooflineTable::groups, the layer class)
  std::string kind;  // layer class
  int layers = 1;    // layers in the row (groups: how many)
  double ms = 0, flops = 0, gemm_flops = 0, bytes_read = 0, bytes_written = 0;
  double gflops = 0;       // flops / time
  double gemm_gflops = 0;  // gemm_flops / time (Winograd layers; else 0)
  // Share of the ceiling: the rate of the arithmetic the layer really runs, i.e. gemm_gflops for the
  // Winograd layers and gflops for the others; 0 when no ceiling was given.
  double pct_ceiling = 0;
  double intensity = 0;  // flops per byte moved (read + written)
};

struct RooflineTable {
  double ceiling_gflops = 0;
  std::vector<RooflineRow> layers;  // slowest first; layers without a cost entry have zero FLOPs/bytes
  std::vector<RooflineRow> groups;  // one per layer class, slowest first
  RooflineRow total;
};

// Joins per-layer times (Outputs::layer_ms) with the per-layer costs (Outputs::layer_cost).
// ceiling_gflops <= 0: no percentages. Layers whose time is missing are left out.
DVANET_API RooflineTable roofline(const std::map<std::string, double>& layer_ms,
                                  const std::map<std::string, LayerCost>& layer_cost, double ceiling_gflops);

// The table as aligned text (one line per layer, then the classes, then the total).
DVANET_API std::string roofline_text(const RooflineTable& t);

// The table as a JSON object {"ceiling_gflops": .., "layers": [..], "groups": [..], "total": {..}}.
DVANET_API std::string roofline_json(const RooflineTable& t);

}  // namespace dvanet
