// dvanet_cl's command line: --help text and option parsing.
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


namespace dvanet::cl_app {

const char* const kUsage =
    R"(usage: dvanet_cl [options] PAIR                 one side-by-side image: left view in the left half
       dvanet_cl [options] LEFT RIGHT           two images of the same size
       dvanet_cl [options] --left-dir DIR --right-dir DIR
                                                every pair matched by file name
       dvanet_cl [options] --video FILE         a side-by-side video (left view in the left half)
       dvanet_cl [options] --video-left L --video-right R
                                                two videos of the same size and frame count
       dvanet_cl --list-devices                 the OpenCL devices ("*" marks the default)
       dvanet_cl --info [-w FILE]               what a weights file says about itself (metadata)
       dvanet_cl --self-test [-d N]             does device N compute DVANet correctly? (every
                                                kernel path against a float64 answer; exit 0 = yes)
       dvanet_cl --plan [PROFILE] [--size HxW] [--json FILE] [--dump-programs DIR]
                                                every kernel launch a run would make (program, build
                                                options, global / local sizes), per layer, and the
                                                planned device memory, for device -d N or for a
                                                device PROFILE (no OpenCL device needed); nothing is
                                                built or run (README "Plan")
       dvanet_cl --list-profiles                the device profiles --plan knows

DVANet stereo matching through OpenCL. Images: any format OpenCV reads, 8- or 16-bit (16-bit
samples become 8-bit by round(v/257)), gray, RGB or RGBA (alpha ignored), at least 32x32 and at
most 16384 pixels a side.

options:
  -d, --device N        OpenCL device index from --list-devices (default 0)
  -w, --weights FILE    .ckpt of the original code or .safetensors (default: the bundled
                        models/dvanet_synth.safetensors)
      --maxdisp N       disparity range, a multiple of 64 (default: the model's own; 192 for .ckpt)
  -o, --out DIR         output directory, created if missing (default: current directory)
      --focal F         focal length in pixels      \  metric depth Z = F*B/(d + X),
      --baseline B      baseline (any unit)          > in B's unit; cx, cy default to the
      --doffs X         principal point x offset    /  image centre (default X = 0)
      --calib FILE      Middlebury calib.txt (cam0, baseline, doffs); the options above override it
      --ply             also write a coloured point cloud STEM.ply (needs calibration)
      --rectify FILE    rectify both views first from an OpenCV stereo calibration (FileStorage
                        YAML/XML with K1|M1 D1 K2|M2 D2 R T [image_width image_height]); repeat
                        for split files (intrinsics.yml + extrinsics.yml). Writes
                        STEM_rect_left.png / STEM_rect_right.png; every output is in the rectified
                        left frame, and depth / --ply use the rectified camera (no --focal; not
                        with --calib, --focal, --baseline, --doffs)
      --frames          video: also write STEM_NNNNNN_disp.pfm per processed frame (NNNNNN = the
                        frame's index in the video; + STEM_NNNNNN_depth.pfm with calibration)
      --every N         video: process every N-th frame only (0, N, 2N, ...; default 1)
      --no-color        do not write STEM_disp_color.png
      --profile         print per-stage and per-layer times
      --confidence      also write STEM_conf.pfm (float32 in [0,1]: the softmax probability within
                        +-2 px of the disparity) and STEM_conf.png (8-bit, round(255 c))
      --min-confidence C  pixels of confidence below C (0..1) are invalid
      --lr-check PX     left-right check: also computes the right view's disparity (about twice
                        the time) and invalidates left pixels whose match disagrees by more than PX
                        pixels or falls outside the right view
                        invalid pixels (both options): PFM +inf, PNG16 0, colour black, depth
                        +inf, no PLY point
      --scale S         run the network at S times the size (0 < S <= 1; faster, less memory) and
                        return the disparity at full size; --maxdisp stays in full-size pixels
      --precision P     fp32 (default) or fp16: store the cost volumes and 3D weights as half
                        (about half the device memory, float arithmetic; README "Precision")
      --max-memory SIZE device memory budget (bytes, or K/M/G/T, powers of 1024: 512M, 1.5G): a
                        pair whose plan exceeds it runs as overlapping tiles, blended, each within
                        it (README "Tiles"); refused only when the smallest tile does not fit
      --size HxW        --plan: the pair's size (default 384x1248)
      --json FILE       --plan: also write the plan as JSON (README "Plan")
      --dump-programs DIR  --plan: write each distinct program, as the exact source its driver gets,
                        and DIR/plan.json (options, kernels, layers per program file)
      --skip-existing   folder mode: skip pairs whose outputs all exist (resume a killed run)
      --fail-fast       folder mode: stop at the first failing pair (default: go on, exit 3)
  -q, --quiet           print errors only
  -h, --help            this help
      --version         print the version

outputs, for STEM = the file stem of PAIR or LEFT:
  STEM_disp.pfm         float32 disparity of the left view in pixels (PFM, rows bottom to top)
  STEM_disp.png         16-bit PNG, round(256 d) clamped to [1, 65535]; 0 = invalid (KITTI)
  STEM_disp_color.png   8-bit turbo colour visualisation (unless --no-color)
  STEM_depthnorm.pfm    the network's normalized depth map (float32 PFM)
  STEM_depth.pfm        metric depth (with calibration; inf where unknown)
  STEM.ply              binary little-endian PLY, x y z + RGB (with --ply and calibration)
  STEM_rect_left.png, STEM_rect_right.png   the rectified views (with --rectify)
  STEM_disp_color.mp4   video: turbo colours over [0, maxdisp] (mp4v; STEM_disp_color.avi, MJPG,
                        where OpenCV cannot write MP4); STEM = the stem of FILE or L

exit codes: 0 ok, 2 usage or input error, 3 device or runtime error; folder mode: 3 when any
pair failed (the summary line counts processed / skipped / failed pairs).
)";

Args parse_args(int argc, char** argv) {
  Args a;
  bool only_positional = false;
  for (int i = 1; i < argc; ++i) {
    std::string arg = argv[i];
    if (only_positional || arg.empty() || arg[0] != '-' || arg == "-") {
      a.inputs.push_back(arg);
      continue;
    }
    if (arg == "--") {
      only_positional = true;
      continue;
    }
    std::string opt = arg, inline_value;
    bool has_inline = false;
    if (arg.rfind("--", 0) == 0) {
      const size_t eq = arg.find('=');
      if (eq != std::string::npos) {
        opt = arg.substr(0, eq);
        inline_value = arg.substr(eq + 1);
        has_inline = true;
      }
    }
    auto value = [&]() -> std::string {
      if (has_inline) return inline_value;
      if (i + 1 >= argc) throw UsageError("option " + opt + " needs a value");
      return argv[++i];
    };
    auto flag = [&](bool& b) {
      if (has_inline) throw UsageError("option " + opt + " takes no value");
      b = true;
    };
    if (opt == "-h" || opt == "--help") flag(a.help);
    else if (opt == "--version") flag(a.version);
    else if (opt == "--list-devices") flag(a.list_devices);
    else if (opt == "--info") flag(a.info);
    else if (opt == "-q" || opt == "--quiet") flag(a.quiet);
    else if (opt == "--ply") flag(a.ply);
    else if (opt == "--no-color" || opt == "--no-colour") flag(a.no_color);
    else if (opt == "--profile") flag(a.profile);
    else if (opt == "--self-test") flag(a.self_test);
    else if (opt == "--skip-existing") flag(a.skip_existing);
    else if (opt == "--fail-fast") flag(a.fail_fast);
    else if (opt == "-d" || opt == "--device") {
      a.device = parse_int(opt, value());
      if (a.device < 0) throw UsageError(opt + " " + std::to_string(a.device) + ": the device index must be 0 or more (see --list-devices)");
    } else if (opt == "-w" || opt == "--weights") a.weights = value();
    else if (opt == "--maxdisp") {
      const std::string v = value();
      a.maxdisp = parse_int(opt, v);
      if (a.maxdisp <= 0 || a.maxdisp % 64 != 0 || a.maxdisp > 1024)
        throw UsageError("--maxdisp " + v + ": must be a positive multiple of 64 (64, 128, 192, ... at most 1024)");
    } else if (opt == "-o" || opt == "--out") a.out_dir = value();
    else if (opt == "--focal") {
      a.focal = parse_double(opt, value());
      if (!(*a.focal > 0)) throw UsageError("--focal must be positive");
    } else if (opt == "--baseline") {
      a.baseline = parse_double(opt, value());
      if (!(*a.baseline > 0)) throw UsageError("--baseline must be positive");
    } else if (opt == "--doffs") a.doffs = parse_double(opt, value());
    else if (opt == "--calib") a.calib = value();
    else if (opt == "--left-dir") a.left_dir = value();
    else if (opt == "--right-dir") a.right_dir = value();
    else if (opt == "--rectify") a.rectify.push_back(value());
    else if (opt == "--video") a.video = value();
    else if (opt == "--video-left") a.video_left = value();
    else if (opt == "--video-right") a.video_right = value();
    else if (opt == "--frames") flag(a.frames);
    else if (opt == "--every") {
      const std::string v = value();
      a.every = parse_int(opt, v);
      if (a.every < 1) throw UsageError("--every " + v + ": must be 1 or more");
    }
    else if (parse_stereo_option(a, opt, value, flag)) continue;
    else if (parse_precision_option(a, opt, value)) continue;
    else if (parse_tiles_option(a, opt, value)) continue;
    else if (parse_plan_option(a, opt, value, flag)) continue;
    else throw UsageError("unknown option " + opt);
  }
  return a;
}

}  // namespace dvanet::cl_app
