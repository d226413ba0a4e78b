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

// A row judged against both ceilings, the SGEMM rate (GFLOP/s) and a measured memory bandwidth (GB/s,
// e.g. dvanet_bench's STREAM triad through the same device): the bytes it moves per second, their
// share of the bandwidth, and the ceiling that bounds it at its arithmetic intensity (the executed
// FLOPs, i.e. the GEMM's for Winograd, per byte read and written): memory-bound where intensity x
// bandwidth < the SGEMM ceiling; pct_roof = the executed rate / min(ceiling, intensity x bandwidth).
// A zero bandwidth gives only gbs; a zero SGEMM ceiling leaves the bound unknown (memory_bound false,
// pct_roof 0).
struct RooflineBound {
  double gbs = 0;            // (bytes_read + bytes_written) / time, GB/s (1e9 bytes)
  double pct_bandwidth = 0;  // gbs / bandwidth, %
  bool memory_bound = false;
  double pct_roof = 0;       // the executed rate's share of the attainable one, %
};
DVANET_API RooflineBound roofline_bound(const RooflineRow& r, double ceiling_gflops, double bandwidth_gbs);

// As above, with the columns GB/s, %bw, bound (mem / flop; "-" unknown) and %roof of roofline_bound (the JSON rows
// gain "gbs", "pct_bandwidth", "memory_bound", "pct_roof"; the object "bandwidth_gbs").
// bandwidth_gbs <= 0: the same as the one-argument forms.
DVANET_API std::string roofline_text(const RooflineTable& t, double bandwidth_gbs);
DVANET_API std::string roofline_json(const RooflineTable& t, double bandwidth_gbs);

}  // namespace dvanet
