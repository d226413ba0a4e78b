// Per-device kernel parameters chosen by the autotuner (apps/dvanet_tune), cached on disk next to the
// program cache: <cache dir>/tune-<hash of platform, device, driver, version>.txt. A Context loads
// the file of its device at construction; a missing file means the built-in defaults (chosen per
// device type in the op launchers), an unreadable or invalid one is ignored with a warning on stderr
// (the cache is an optimisation, never a reason to fail), and Settings::tuning_file = "off"
// (DVANET_TUNING=off) disables loading.
//
// File format (text, one setting per line, '#' comments):
//   dvanet-cl tuning 3          (version 1 files, without `layer` lines, and version 2 files, without
//                               local sizes, are still read; written as 2 when no layer has a local size)
//   conv3d_tile COB XB          direct conv3d / deconv3d tile for layers with >= 16 output channels
//   conv2d_dense VW XV          dense conv2d (k > 1): pixels per vector, vectors per work-item
//   conv2d_pointwise VW XV      1x1 conv2d
//   winograd_lws N              work-group size of the Winograd conv3d kernel
//   clblast_xgemm KEY=V ...     CLBlast Xgemm parameters (installed with clblast::OverrideParameters)
//   layer OP CIN COUT K S PATH [COB XB [LW LC]]
//                               per-layer path of one layer shape class (version 2 only; at most 256):
//                               OP conv3d (K 1|3, S 1|2): PATH winograd2 | winograd4 | winograd2-chunked
//                               (K 3, S 1 only) | direct COB XB (the direct kernel with that tile) | clblast;
//                               conv3d direct may add LW LC (version 3): its work-group, LW 1..256 work-items
//                               along x, LC 1..64 along the channel blocks (DVANET_CONV3D_LOCAL's meaning);
//                               OP deconv3d (K 3, S 2): direct COB XB (its only kernel; XB even);
//                               OP conv2d (dense, K odd 1..15, S 1|2): direct | clblast.
//                               CIN, COUT 1..4096; a key (OP CIN COUT K S) appears at most once.
// Every value is range-checked; 0 / absent means "default".
//
// The per-layer table is keyed by the layer's shape class (op, channels, kernel, stride), not by its
// spatial size: the table measured at one input size applies at every size (docs/architecture.md,
// "Per-layer paths"). A device whose file has no `layer` line (or no file) takes the built-in table of
// its device type (builtin_layers()). The launchers consult the table only where the global path
// setting is Auto (Conv3dPath / Conv2dPath); an explicit global path still forces that path everywhere.
#pragma once
#include <cstddef>
#include <string>
#include <map>
#include <unordered_map>
#include <vector>

namespace dvanet::rt {

// The kernels of one layer shape class (the `layer` lines).
enum class LayerPath { Direct, Winograd2, Winograd4, Winograd2Chunked, CLBlast };
const char* to_string(LayerPath p);  // the file's spelling: direct, winograd2, ...

struct LayerChoice {
  LayerPath path = LayerPath::Direct;
  int cob = 0, xb = 0;  // direct conv3d / deconv3d: the tile (0, 0 = the device's default tile)
  int lw = 0, lc = 0;   // direct conv3d: the work-group {LW, LC} (0, 0 = the launcher's; version 3)
};

// The table's key, e.g. "conv3d 32 64 3 2" (op conv3d | deconv3d | conv2d, cin, cout, k, stride).
std::string layer_key(const char* op, int cin, int cout, int k, int stride);

struct Tuning {
  int conv3d_cob = 0, conv3d_xb = 0;
  int conv2d_dense_vw = 0, conv2d_dense_xv = 0;
  int conv2d_pw_vw = 0, conv2d_pw_xv = 0;
  int winograd_lws = 0;
  std::unordered_map<std::string, size_t> clblast_xgemm;
  std::map<std::string, LayerChoice> layers;  // layer_key() -> choice; empty: the built-in table
  bool use_builtin = true;  // false: an empty `layers` means no table at all (the tuner; not in files)
  std::string source = "defaults";  // the file it was read from
};

// The built-in per-layer table of a device type (tuning.cpp has the measurements it comes from).
const std::map<std::string, LayerChoice>& builtin_layers(bool is_cpu);
// The choice for a layer: `t.layers` when it has any entry, else (t.use_builtin) the built-in
// table of the device type; nullptr when the layer's key is in neither (the launcher's own rule).
const LayerChoice* find_layer(const Tuning& t, bool is_cpu, const std::string& key);

// Parses a tuning file's text; throws InputError naming `path`, the line number and the problem.
Tuning parse_tuning(const std::string& text, const std::string& path);
std::string format_tuning(const Tuning& t, const std::string& comment);

// The parameters of the fastest result in a clblast_tuner_xgemm JSON file's text: its "results"
// list holds {"kernel": .., "time": T, "parameters": {"KEY": V, ...}} entries; PRECISION is dropped.
// Throws InputError naming `path` when no valid entry is found (or the text is over 16 MB).
std::unordered_map<std::string, size_t> clblast_tuner_best(const std::string& text, const std::string& path);

}  // namespace dvanet::rt
