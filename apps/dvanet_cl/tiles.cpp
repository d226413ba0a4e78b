// dvanet_cl --max-memory SIZE (README "Tiles"): ModelOptions::max_device_memory, set in
// model_options() (stereo.cpp), and the log line that says how a pair runs under it.
#include <cstdio>
#include <string>

#include "cli_util.hpp"
#include "dvanet_cl/dvanet_cl.hpp"
#include "runtime/memory_size.hpp"

namespace dvanet::cl_app {

bool parse_tiles_option(Args& a, const std::string& opt, const std::function<std::string()>& value) {
  if (opt != "--max-memory") return false;
  const std::string v = value();
  try {
    a.max_memory = rt::parse_memory_size(v, opt);
  } catch (const InputError& e) {
    throw cli::UsageError(e.what());
  }
  return true;
}

namespace {
std::string mib(uint64_t b) {
  char s[32];
  std::snprintf(s, sizeof s, "%.0f MiB", double(b) / double(1 << 20));
  return s;
}
}  // namespace

std::string tile_plan_line(const Model& model, int width, int height, const RunOptions& ro) {
  const TilePlan t = model.tile_plan(width, height, ro);
  if (t.budget == 0) return "";
  std::string s = "--max-memory " + mib(t.budget) + ": ";
  if (!t.tiled())
    return s + "runs whole (" + mib(t.untiled_bytes) + " planned)";
  return s + std::to_string(t.tiles_x) + "x" + std::to_string(t.tiles_y) + " tiles of " + std::to_string(t.tile_width) +
         "x" + std::to_string(t.tile_height) + " (context " + std::to_string(t.context) + " px), " + mib(t.tile_bytes) +
         " planned each, instead of " + mib(t.untiled_bytes) + " whole" +
         (ro.lr_check > 0 ? " (twice: the left-right check's right view too)" : "");
}

}  // namespace dvanet::cl_app
