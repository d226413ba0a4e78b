// The device self-test's internals (private to the library and its tests): the fixture file and the
// test-only perturbation hook. The public entry point is dvanet::self_test() (dvanet.hpp).
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"

namespace dvanet::selftest {

// models/<model>.selftest.bin, written by tools/reference/export_bundled_fixture.py (its docstring
// has the layout): magic "DVSELFT1", u32 version 1, width, height, maxdisp, model size, model CRC-32,
// the two RGB views, the float64 disparity, and a CRC-32 of everything before it.
struct Fixture {
  int width = 0, height = 0, maxdisp = 0;
  uint32_t model_bytes = 0, model_crc32 = 0;
  ImageRGB8 left, right;
  std::vector<double> disparity;  // height x width
};

// Parses a fixture's bytes as hostile input: InputError naming `name` for any wrong magic, version,
// size (32..512 a side, maxdisp a multiple of 64 up to 1024), length or CRC.
Fixture parse_fixture(const std::vector<uint8_t>& bytes, const std::string& name);
std::vector<uint8_t> encode_fixture(const Fixture& f);  // the inverse (tests)

// Where the fixture of `weights` is: NAME.selftest.bin for NAME.safetensors (or NAME.ckpt).
std::string fixture_path_for(const std::string& weights);

// The per-path limits (pixels) against the float64 answer; see self_test.cpp for the measurements.
struct Bar {
  double mean, max;
};
// The default path's limits (dvanet_tune checks a tuned per-layer table against them).
Bar default_bar();

// TEST-ONLY hook: called with each path's name and its disparity before it is compared, so a test can
// make a path deliberately wrong. Not reachable from dvanet::self_test() or the CLI.
using Perturb = std::function<void(const std::string& path, std::vector<float>& disparity)>;
SelfTestReport run(const SelfTestOptions& options, const Perturb& perturb);

}  // namespace dvanet::selftest
