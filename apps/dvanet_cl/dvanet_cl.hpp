// dvanet_cl's parts (apps/dvanet_cl.cpp is the entry point): the command line (args.cpp), one pair
// from its files to its outputs (pair.cpp), folder mode (dirs.cpp). A new feature of the tool adds its
// options to Args and, where it needs more than a few lines, a file of its own here.
#pragma once
#include <filesystem>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "cli_util.hpp"
#include "dvanet/dvanet.hpp"
#include "io/calib.hpp"
#include "io/outputs.hpp"

namespace dvanet::cl_app {

namespace fs = std::filesystem;
// The shared command-line helpers (apps/cli_util.hpp) every part of dvanet_cl uses.
using cli::median;
using cli::one_line;
using cli::parse_double;
using cli::parse_int;
using cli::UsageError;

extern const char* const kUsage;

struct Args {
  std::vector<std::string> inputs;
  std::string left_dir, right_dir;
  int device = 0;
  std::string weights;
  int maxdisp = 0;  // 0: the model's own (ModelOptions::maxdisp)
  std::string out_dir = ".";
  std::optional<double> focal, baseline, doffs;
  std::string calib;
  bool ply = false, no_color = false, profile = false, quiet = false;
  bool list_devices = false, help = false, version = false, info = false;
  // stereo.cpp: --confidence, --min-confidence C, --lr-check PX, --scale S
  bool confidence = false;
  double min_confidence = 0, lr_check = 0, scale = 1;
  // Folder mode (dirs.cpp): skip pairs whose outputs are all present; stop at the first failure.
  bool skip_existing = false, fail_fast = false;
  bool self_test = false;  // --self-test (self_test.cpp)
  std::vector<std::string> rectify;  // --rectify FILE (repeatable): OpenCV stereo calibration files
  std::string video, video_left, video_right;  // --video FILE | --video-left L --video-right R
  bool frames = false;                         // --frames: per-frame disparity PFMs of a video
  int every = 1;                               // --every N: every N-th video frame
  Precision precision = Precision::FP32;       // --precision fp32|fp16 (precision.cpp)
  uint64_t max_memory = 0;                     // --max-memory SIZE, bytes (tiles.cpp); 0 = none
  // plan.cpp: --plan [PROFILE], --list-profiles, --size HxW, --json FILE, --dump-programs DIR
  bool plan = false, list_profiles = false;
  int plan_height = 384, plan_width = 1248;
  std::string plan_json, dump_programs;
};

Args parse_args(int argc, char** argv);

// Metric outputs (depth, point cloud) from --calib / --focal / --baseline / --doffs.
// The camera of metric depth: a calibration (focal, baseline, doffs, the principal point where
// has_principal_point, the calibrated image size where width and height are set) and where it came
// from; `on` where there is one.
struct Metric : io::Calib {
  bool on = false;
  std::string calib_path;
};

Metric make_metric(const Args& a);

// Checked up front; created only when the first outputs are written (a failing run leaves nothing).
fs::path check_out_dir(const std::string& dir);
void ensure_out_dir(const fs::path& p);

struct Pair {
  std::string stem;
  std::string left, right;  // right empty: `left` is a side-by-side image
  std::string label() const { return right.empty() ? left : left + " + " + right; }
};

struct Loaded {
  ImageRGB8 left, right;
};

// Reads and checks a pair (sizes equal, at least 32x32); InputError names the file.
Loaded load_pair(const Pair& p);

// --rectify (rectify.cpp): the calibration and one dvanet::Rectifier per image size, made on first use.
class PairRectifier;
// Null without --rectify; InputError naming the file for a bad calibration.
std::shared_ptr<PairRectifier> make_rectifier(const Args& a);
// The metric outputs with --rectify: on, their camera taken per pair from the rectification;
// --calib / --focal / --baseline / --doffs are refused with it (UsageError).
Metric rectified_metric(const Args& a);
// `im` rectified; *metric gets the rectified camera (focal and cx, cy of P1, baseline of P2, doffs 0).
Loaded rectify_pair(const PairRectifier& r, const Loaded& im, Metric* metric);
// Makes the rectifier for w x h now (its errors before the slow model load).
void prepare_rectifier(const PairRectifier& r, int w, int h);

struct Options {
  Args args;
  Metric metric;
  fs::path out_dir;
  std::shared_ptr<PairRectifier> rectify;  // with --rectify
};

// The files a pair's run writes.
std::vector<std::string> output_names(const Options& o, const std::string& stem);
void print_profile(const Outputs& out, const std::string& stem);
// Runs one pair and writes its outputs (all or none). Returns the network time in ms.
double process_pair(Model& model, const Options& o, const Pair& p, const Loaded& im, std::vector<std::string>* written);

// stereo.cpp. Parses the option when it is one of them (returns false otherwise).
bool parse_stereo_option(Args& a, const std::string& opt, const std::function<std::string()>& value,
                         const std::function<void(bool&)>& flag);
ModelOptions model_options(const Args& a, const std::string& weights);  // device, weights, maxdisp, profile, scale
RunOptions run_options(const Args& a);
// tiles.cpp: --max-memory SIZE (returns false for another option); the line saying how a pair of this
// size runs under it ("" without a budget).
bool parse_tiles_option(Args& a, const std::string& opt, const std::function<std::string()>& value);
std::string tile_plan_line(const Model& model, int width, int height, const RunOptions& ro);
// precision.cpp: --precision (returns false for another option).
bool parse_precision_option(Args& a, const std::string& opt, const std::function<std::string()>& value);
std::vector<std::string> stereo_output_names(const Args& a, const std::string& stem);
// STEM_conf.pfm and STEM_conf.png (8-bit, round(255 c)) with --confidence.
void add_stereo_outputs(const Args& a, const Outputs& out, const std::function<std::string(const std::string&)>& path,
                        io::StagedFiles& files);
// "LABEL: N of M pixels invalid (...)" when a criterion is on (unless --quiet).
void print_validity(const Args& a, const Outputs& out, const std::string& label);

// --left-dir / --right-dir: every pair matched by file name. Returns the exit code.
int dir_mode(const Options& o, const std::string& weights);

// plan.cpp: --plan, --list-profiles, --size, --json, --dump-programs (returns false for another
// option); the two commands. Return the exit code.
bool parse_plan_option(Args& a, const std::string& opt, const std::function<std::string()>& value,
                       const std::function<void(bool&)>& flag);
int plan_cmd(const Args& a, const std::string& weights);
int list_profiles_cmd();

// --self-test: dvanet::self_test() on the device, one line per path. Returns the exit code.
int self_test_cmd(const Args& a);
// --video / --video-left + --video-right (video.cpp). Returns the exit code.
bool video_requested(const Args& a);
int video_mode(const Options& o, const std::string& weights);

}  // namespace dvanet::cl_app
