// dvanet_cl --plan [PROFILE] and --list-profiles (README "Plan"): Model::plan, printed per layer, and
// as JSON (--json FILE) and program files (--dump-programs DIR).
#include <cstdio>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "cli_util.hpp"
#include "dvanet_cl/dvanet_cl.hpp"
#include "io/outputs.hpp"
#include "runtime/json_text.hpp"

namespace dvanet::cl_app {

bool parse_plan_option(Args& a, const std::string& opt, const std::function<std::string()>& value,
                       const std::function<void(bool&)>& flag) {
  if (opt == "--plan") {
    flag(a.plan);
  } else if (opt == "--list-profiles") {
    flag(a.list_profiles);
  } else if (opt == "--json") {
    a.plan_json = value();
    if (a.plan_json.empty()) throw cli::UsageError("--json needs a file name");
  } else if (opt == "--dump-programs") {
    a.dump_programs = value();
    if (a.dump_programs.empty()) throw cli::UsageError("--dump-programs needs a folder");
  } else if (opt == "--size") {
    const std::string v = value();
    const size_t x = v.find('x');
    if (x == std::string::npos) throw cli::UsageError("--size " + v + ": expected HxW, e.g. 384x1248");
    a.plan_height = cli::parse_int(opt, v.substr(0, x));
    a.plan_width = cli::parse_int(opt, v.substr(x + 1));
    if (a.plan_height < 32 || a.plan_width < 32 || a.plan_height > 16384 || a.plan_width > 16384)
      throw cli::UsageError("--size " + v + ": each side must be 32 to 16384 pixels");
  } else {
    return false;
  }
  return true;
}

int list_profiles_cmd() {
  for (const auto& [name, desc] : list_device_profiles()) std::printf("%-16s %s\n", name.c_str(), desc.c_str());
  return 0;
}

namespace {

std::string dims(const std::vector<size_t>& v) {
  if (v.empty()) return "-";
  std::string s;
  for (size_t i = 0; i < v.size(); ++i) s += (i ? "x" : "") + std::to_string(v[i]);
  return s;
}

std::string jstr(const std::string& s) { return rt::json_string(s); }

std::string jdims(const std::vector<size_t>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + std::to_string(v[i]);
  return s + "]";
}

std::string jnum(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.17g", v);
  return b;
}

// The layers in the order of their first launch.
std::vector<std::string> layer_order(const RunPlan& p) {
  std::vector<std::string> order;
  std::set<std::string> seen;
  for (const auto& l : p.launches)
    if (seen.insert(l.layer).second) order.push_back(l.layer);
  return order;
}

std::string plan_json(const RunPlan& p) {
  std::string j = "{\n  \"device\": " + jstr(p.device.name) + ",\n  \"platform\": " + jstr(p.device.platform) +
                  ",\n  \"profile\": " + jstr(p.profile) + ",\n  \"device_class\": " + jstr(p.device_class) +
                  ",\n  \"width\": " + std::to_string(p.width) +
                  ",\n  \"height\": " + std::to_string(p.height) + ",\n  \"maxdisp\": " + std::to_string(p.maxdisp) +
                  ",\n  \"device_bytes\": " + std::to_string(p.device_bytes) + ",\n  \"tiles\": {\"x\": " +
                  std::to_string(p.tiles.tiles_x) + ", \"y\": " + std::to_string(p.tiles.tiles_y) +
                  ", \"width\": " + std::to_string(p.tiles.tile_width) + ", \"height\": " +
                  std::to_string(p.tiles.tile_height) + "},\n  \"layers\": [";
  bool first = true;
  for (const auto& name : layer_order(p)) {
    j += std::string(first ? "" : ",") + "\n    {\"name\": " + jstr(name);
    first = false;
    const auto c = p.layer_cost.find(name);
    if (c != p.layer_cost.end())
      j += ", \"cost\": {\"kind\": " + jstr(c->second.kind) + ", \"flops\": " + jnum(c->second.flops) +
           ", \"gemm_flops\": " + jnum(c->second.gemm_flops) + ", \"bytes_read\": " + jnum(c->second.bytes_read) +
           ", \"bytes_written\": " + jnum(c->second.bytes_written) + "}";
    j += ", \"launches\": [";
    bool lf = true;
    for (const auto& l : p.launches) {
      if (l.layer != name) continue;
      j += std::string(lf ? "" : ",") + "\n      {\"program\": " + jstr(l.program) + ", \"kernel\": " + jstr(l.kernel) +
           ", \"options\": " + jstr(l.options) + ", \"global\": " + jdims(l.global) + ", \"local\": " +
           jdims(l.local) + ", \"where\": " + jstr(l.where) + "}";
      lf = false;
    }
    j += "]}";
  }
  return j + "\n  ]\n}\n";
}

std::string mib(uint64_t b) { return std::to_string((b + (1 << 20) - 1) >> 20) + " MiB"; }

}  // namespace

int plan_cmd(const Args& a, const std::string& weights) {
  if (a.inputs.size() > 1)
    throw cli::UsageError("--plan takes at most one argument, a device profile (see --list-profiles)");
  PlanOptions po;
  if (!a.inputs.empty()) po.device_profile = a.inputs[0];
  po.dump_programs = a.dump_programs;
  const RunPlan p = Model::plan(model_options(a, weights), a.plan_width, a.plan_height, run_options(a), po);
  if (!a.plan_json.empty()) {
    const std::string text = plan_json(p);
    io::write_file_atomic(a.plan_json, std::vector<uint8_t>(text.begin(), text.end()));
  }
  const auto order = layer_order(p);
  std::set<std::string> programs;
  for (const auto& l : p.launches) programs.insert(l.program + "\n" + l.options);
  if (!a.quiet) {
    std::printf("plan of a %dx%d pair (HxW), maxdisp %d, on %s (%sdevice class %s)\n", p.height, p.width, p.maxdisp,
                p.device.name.c_str(), p.profile.empty() ? "" : ("profile " + p.profile + ", ").c_str(),
                p.device_class.c_str());
    std::printf("%zu layers, %zu launches, %zu programs, %s of device memory planned", order.size(), p.launches.size(),
                programs.size(), mib(p.device_bytes).c_str());
    if (p.tiles.tiled())
      std::printf(", in %dx%d tiles of %dx%d", p.tiles.tiles_x, p.tiles.tiles_y, p.tiles.tile_width, p.tiles.tile_height);
    std::printf("\n");
    for (const auto& name : order) {
      std::printf("%s\n", name.c_str());
      // Consecutive identical launches of a layer (the two views' feature extraction) as one line, "x N".
      const PlannedLaunch* prev = nullptr;
      int n = 0;
      auto flush = [&] {
        if (!prev) return;
        std::printf("  %s/%s  global %s  local %s  %s%s\n", prev->program.c_str(), prev->kernel.c_str(),
                    dims(prev->global).c_str(), dims(prev->local).c_str(), prev->options.c_str(),
                    n > 1 ? ("  x " + std::to_string(n)).c_str() : "");
      };
      for (const auto& l : p.launches) {
        if (l.layer != name) continue;
        if (prev && l.program == prev->program && l.kernel == prev->kernel && l.options == prev->options &&
            l.global == prev->global && l.local == prev->local) {
          ++n;
          continue;
        }
        flush();
        prev = &l;
        n = 1;
      }
      flush();
    }
    if (!a.plan_json.empty()) std::printf("wrote %s\n", a.plan_json.c_str());
    if (!a.dump_programs.empty()) std::printf("wrote the programs and plan.json into %s\n", a.dump_programs.c_str());
  }
  return 0;
}

}  // namespace dvanet::cl_app
