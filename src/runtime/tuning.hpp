// Per-device kernel parameters chosen by the autotuner (apps/dvanet_tune), cached on disk next to the
// program cache: <cache dir>/tune-<hash of platform, device, driver, version>.txt. A Context loads
// the file of its device at construction; a missing file means the built-in defaults (chosen per
// device type in the op launchers), an unreadable or invalid one is ignored with a warning on stderr
// (the cache is an optimisation, never a reason to fail), and Settings::tuning_file = "off"
// (DVANET_TUNING=off) disables loading.
//
// File format (text, one setting per line, '#' comments):
//   dvanet-cl tuning 1
//   conv3d_tile COB XB          direct conv3d / deconv3d tile for layers with >= 16 output channels
//   conv2d_dense VW XV          dense conv2d (k > 1): pixels per vector, vectors per work-item
//   conv2d_pointwise VW XV      1x1 conv2d
//   winograd_lws N              work-group size of the Winograd conv3d kernel
//   clblast_xgemm KEY=V ...     CLBlast Xgemm parameters (installed with clblast::OverrideParameters)
// Every value is range-checked; 0 / absent means "default".
#pragma once
#include <cstddef>
#include <string>
#include <unordered_map>

namespace dvanet::rt {

struct Tuning {
  int conv3d_cob = 0, conv3d_xb = 0;
  int conv2d_dense_vw = 0, conv2d_dense_xv = 0;
  int conv2d_pw_vw = 0, conv2d_pw_xv = 0;
  int winograd_lws = 0;
  std::unordered_map<std::string, size_t> clblast_xgemm;
  std::string source = "defaults";  // the file it was read from
};

// Parses a tuning file's text; throws InputError naming `path`, the line number and the problem.
Tuning parse_tuning(const std::string& text, const std::string& path);
std::string format_tuning(const Tuning& t, const std::string& comment);

// The parameters of the fastest result in a clblast_tuner_xgemm JSON file's text: its "results"
// list holds {"kernel": .., "time": T, "parameters": {"KEY": V, ...}} entries; PRECISION is dropped.
// Throws InputError naming `path` when no valid entry is found (or the text is over 16 MB).
std::unordered_map<std::string, size_t> clblast_tuner_best(const std::string& text, const std::string& path);

}  // namespace dvanet::rt
