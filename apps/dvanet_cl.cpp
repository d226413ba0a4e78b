// dvanet_cl: DVANet stereo matching from the command line.
//
//   dvanet_cl [options] PAIR                 one side-by-side image (left view in the left half)
//   dvanet_cl [options] LEFT RIGHT           two images
//   dvanet_cl [options] --left-dir DIR --right-dir DIR   every pair matched by file name
//   dvanet_cl --list-devices
//
// Exit codes: 0 success; 2 usage and input errors (files, images, weights, options); 3 device and
// runtime errors (OpenCL, device limits, output files that cannot be written). Every error is one
// line on stderr naming the file, option or limit. The outputs of a pair are written atomically:
// all of them appear together, or none.
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <future>
#include <iostream>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <opencv2/core/version.hpp>

#include "cli_util.hpp"
#include "dvanet_cl/dvanet_cl.hpp"
#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"
#include "io/calib.hpp"
#include "io/image.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"

namespace fs = std::filesystem;
using namespace dvanet;
using namespace dvanet::cl_app;
using cli::one_line;
using cli::UsageError;

namespace {

std::string resolve_weights(const Args& a) {
  const std::string w = cli::resolve_weights(a.weights);
  if (w.empty()) throw InputError("no weights: " + cli::bundled_model_not_found() + "; pass --weights FILE (.ckpt or .safetensors)");
  return w;
}

std::string fmt_mem(uint64_t b) {
  char s[32];
  if (b >= (uint64_t(1) << 30))
    std::snprintf(s, sizeof s, "%.1f GiB", double(b) / double(uint64_t(1) << 30));
  else
    std::snprintf(s, sizeof s, "%.0f MiB", double(b) / double(1 << 20));
  return s;
}

int list_devices_cmd(const Args& a) {
  const auto devs = list_devices();
  if (devs.empty()) throw DeviceError("no OpenCL device found: install pocl-opencl-icd (CPU) or a GPU driver");
  std::vector<std::vector<std::string>> rows = {{"", "#", "platform", "device", "type", "memory", "OpenCL"}};
  for (const auto& d : devs)
    rows.push_back({d.index == a.device ? "*" : "", std::to_string(d.index), d.platform, d.name, d.type, fmt_mem(d.global_mem), d.version});
  std::vector<size_t> w(rows[0].size(), 0);
  for (const auto& r : rows)
    for (size_t i = 0; i < r.size(); ++i) w[i] = std::max(w[i], r[i].size());
  for (const auto& r : rows) {
    std::string line;
    for (size_t i = 0; i < r.size(); ++i) {
      std::string cell = r[i];
      if (i + 1 < r.size()) cell.resize(w[i], ' ');
      line += (i ? "  " : "") + cell;
    }
    while (!line.empty() && line.back() == ' ') line.pop_back();
    std::printf("%s\n", line.c_str());
  }
  std::printf("(* = the device used by default or by -d)\n");
  return 0;
}

// --------------------------------------------------------------------------- main

// The settings of a run (calibration, rectification, output folder) and its weights file, each
// checked in this order before anything is loaded.
Options make_options(const Args& a, std::string* weights) {
  Options o;
  o.args = a;
  o.metric = make_metric(a);
  o.rectify = make_rectifier(a);
  *weights = resolve_weights(a);
  o.out_dir = check_out_dir(a.out_dir);
  return o;
}

int run_cli(int argc, char** argv) {
  const Args a = parse_args(argc, argv);
  if (a.help) {
    std::fputs(kUsage, stdout);
    return 0;
  }
  if (a.version) {
    std::printf("dvanet_cl %s (library %s, OpenCV %s)\n", DVANET_VERSION, dvanet::version(), CV_VERSION);
    return 0;
  }
  if (a.list_devices) {
    if (!a.inputs.empty() || !a.left_dir.empty() || !a.right_dir.empty())
      throw UsageError("--list-devices takes no input images");
    return list_devices_cmd(a);
  }
  if (a.self_test) {
    if (!a.inputs.empty() || !a.left_dir.empty() || !a.right_dir.empty()) throw UsageError("--self-test takes no input images");
    return self_test_cmd(a);
  }
  if (a.list_profiles) {
    if (!a.inputs.empty() || a.plan) throw UsageError("--list-profiles takes no arguments");
    return list_profiles_cmd();
  }
  if (a.plan) {
    if (!a.left_dir.empty() || !a.right_dir.empty() || video_requested(a))
      throw UsageError("--plan takes no input images (its argument is a device profile; --size gives the size)");
    return plan_cmd(a, resolve_weights(a));
  }
  if (!a.plan_json.empty() || !a.dump_programs.empty() || a.plan_height != Args{}.plan_height ||
      a.plan_width != Args{}.plan_width)
    throw UsageError("--size, --json and --dump-programs go with --plan");
  if (a.info && (!a.inputs.empty() || !a.left_dir.empty() || !a.right_dir.empty()))
    throw UsageError("--info takes no input images (it describes --weights FILE, default the bundled model)");
  if (a.info) return cli::print_weights_info(resolve_weights(a));
  if (video_requested(a)) {  // apps/dvanet_cl/video.cpp checks what combines with it
    std::string weights;
    const Options o = make_options(a, &weights);
    return video_mode(o, weights);
  }
  const bool dirs = !a.left_dir.empty() || !a.right_dir.empty();
  if (dirs) {
    if (a.left_dir.empty() || a.right_dir.empty()) throw UsageError("--left-dir and --right-dir go together");
    if (!a.inputs.empty()) throw UsageError("give either image files or --left-dir/--right-dir, not both");
  } else if (a.skip_existing || a.fail_fast) {
    throw UsageError(std::string(a.skip_existing ? "--skip-existing" : "--fail-fast") + " is for folder runs (--left-dir/--right-dir)");
  } else if (a.inputs.empty()) {
    throw UsageError("no input: give PAIR, LEFT RIGHT, or --left-dir DIR --right-dir DIR");
  } else if (a.inputs.size() > 2) {
    throw UsageError("too many inputs (" + std::to_string(a.inputs.size()) + "): give PAIR or LEFT RIGHT");
  }

  std::string weights;
  const Options o = make_options(a, &weights);
  if (dirs) return dir_mode(o, weights);

  Pair p;
  p.left = a.inputs[0];
  if (a.inputs.size() == 2) p.right = a.inputs[1];
  p.stem = fs::path(p.left).stem().string();
  if (p.stem.empty()) throw InputError(p.left + ": no file name to name the outputs after");
  const Loaded im = load_pair(p);  // input errors before the (slow) model load
  if (o.rectify) prepare_rectifier(*o.rectify, im.left.width, im.left.height);
  Model model(model_options(a, weights));
  std::vector<std::string> written;
  const double ms = process_pair(model, o, p, im, &written);
  if (!a.quiet) {
    std::printf("%s: %dx%d, maxdisp %d, %.1f ms on %s\n", p.label().c_str(), im.left.width, im.left.height, model.maxdisp(), ms,
                model.device().name.c_str());
    for (const auto& w : written) std::printf("  wrote %s\n", w.c_str());
  }
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  bool quiet = false;
  for (int i = 1; i < argc; ++i)
    if (!std::strcmp(argv[i], "-q") || !std::strcmp(argv[i], "--quiet")) quiet = true;
  try {
    return run_cli(argc, argv);
  } catch (const UsageError& e) {
    std::fprintf(stderr, "dvanet_cl: %s (see dvanet_cl --help)\n", e.what());
    return 2;
  } catch (const InputError& e) {
    std::fprintf(stderr, "dvanet_cl: %s\n", one_line(e.what()).c_str());
    return 2;
  } catch (const BuildError& e) {
    std::fprintf(stderr, "dvanet_cl: %s\n", cli::first_line(e.what()).c_str());
    if (!quiet) std::fprintf(stderr, "build log:\n%s\n", e.log().c_str());
    return 3;
  } catch (const DeviceError& e) {
    std::fprintf(stderr, "dvanet_cl: %s\n", one_line(e.what()).c_str());
    return 3;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "dvanet_cl: out of host memory\n");
    return 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dvanet_cl: %s\n", one_line(e.what()).c_str());
    return 3;
  } catch (...) {
    std::fprintf(stderr, "dvanet_cl: unknown error\n");
    return 3;
  }
}
