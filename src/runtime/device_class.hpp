// Device-class defaults: what every op launcher takes where no setting, tuning file or per-layer
// table decides, as one record per device class (the last level of the fallback chain settings ->
// tuning file's per-layer table -> its global entries -> built-in per-layer table -> this), resolved
// once from the device's limits by class_defaults(). The launchers read these fields; they hold no
// device-type branch of their own (`grep is_cpu src/ops` finds none), so adding a class (a vendor or
// an architecture with other measured defaults) is a new record here and a line in the resolver.
//
// Each field says what it decides; the measurements behind the CPU values are summarised in the
// table's comments (device_class.cpp). The GPU values are not measured on a GPU yet: they follow the
// GPU compilers' verdicts (docs/gpu.md) and the usual coalescing rules.
#pragma once
#include <cstddef>

namespace dvanet::rt {

struct DeviceLimits;

struct ClassTile {
  int min_cout, cob, xb, xb_k3s1;  // a layer with cout >= min_cout: cob channels x xb positions (xb_k3s1 at 3x3x3 stride 1)
};

struct ClassDefaults {
  const char* name;  // "gpu", "intel-gpu", "cpu" (PoCL and other CPU runtimes), "intel-cpu" (Intel's OpenCL CPU runtime)
  // The built-in per-layer table of tuning.cpp this class uses (its CPU or its GPU table).
  bool cpu_layer_table;
  // Work-groups: a fixed small shape per launch (PoCL compiles one work-group function per local
  // size, so a shape chosen per layer would recompile) or, false, the driver's choice / a shape
  // fitted to the device with the x axis first (coalesced).
  bool fixed_local;

  // Direct conv3d: the register tile (the first rule whose min_cout <= cout), the rows mapping's
  // fixed work-group (0 = a shape per layer), the interleaved mapping by default and its work-group
  // (lw work-items along x; all channel blocks in one group, or one), the Cout == 1 head kernel and
  // its work-group (lw along x, lc input-channel slices).
  ClassTile conv3d_tiles[3];
  size_t conv3d_rows_local[3];
  bool conv3d_interleaved;
  int interleaved_lw;
  bool interleaved_all_blocks;
  bool conv3d_head;
  int head_lw, head_lc;
  // deconv3d: its own tile (channels >= 8 / below) instead of conv3d's rules; cob 0 = conv3d's.
  ClassTile deconv3d_tiles[2];

  // Winograd: the work-group, the channel block of the packed weights (cout >= wino_cob_wide: that
  // many, else 4) and the whole-block kernel's CPU layout (channel-lane transforms) for F(2) / F(4).
  int wino_lws;
  int wino_cob_wide;
  bool wino_cpu_layout_f2, wino_cpu_layout_f4;

  // conv2d: pixels per vector (VW) and vectors per work-item (XV) of depthwise, pointwise and dense
  // layers, and the dense kernel's channel-vector variant (-DCHV=1) unless a tile is set.
  int dw_vw, dw_xv, pw_vw, pw_xv, dense_vw, dense_xv;
  bool conv2d_dense_channels;

  // Squeeze-excitation means: work-items per channel and the summation (cl/se.cl CONTIG: 0 strided,
  // 2 contiguous float8 chunks).
  int se_lanes, se_contig;
  // softmax_d multiply: pixels per work-item as vector lanes and channels per work-item.
  int softmax_xv, softmax_cg;
  // disparity regression: pixels per work-item as vector lanes (1: one pixel, planes streamed).
  int regression_xv;
  // attention: the window in local memory (with barriers) or not.
  bool attention_local;
  // difference volume: x positions per work-item as one vector (1: one position per work-item).
  int volume_vx;
};

// The record of the device these limits describe (its own, or a device profile's).
const ClassDefaults& class_defaults(const DeviceLimits& limits);

}  // namespace dvanet::rt
