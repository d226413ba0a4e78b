// dvanet_cl's parts (apps/dvanet_cl.cpp is the entry point): the command line (args.cpp), one pair
// from its files to its outputs (pair.cpp), folder mode (dirs.cpp). A new feature of the tool adds its
// options to Args and, where it needs more than a few lines, a file of its own here.
#pragma once
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"

namespace dvanet::cl_app {

namespace fs = std::filesystem;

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
  std::vector<std::string> rectify;  // --rectify FILE (repeatable): OpenCV stereo calibration files
  std::string video, video_left, video_right;  // --video FILE | --video-left L --video-right R
  bool frames = false;                         // --frames: per-frame disparity PFMs of a video
  int every = 1;                               // --every N: every N-th video frame
};

Args parse_args(int argc, char** argv);

// Metric outputs (depth, point cloud) from --calib / --focal / --baseline / --doffs.
struct Metric {
  bool on = false;
  double focal = 0, baseline = 0, doffs = 0;
  bool has_pp = false;
  double cx = 0, cy = 0;
  int calib_w = 0, calib_h = 0;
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

// --left-dir / --right-dir: every pair matched by file name. Returns the exit code.
int dir_mode(const Options& o, const std::string& weights);

// --video / --video-left + --video-right (video.cpp). Returns the exit code.
bool video_requested(const Args& a);
int video_mode(const Options& o, const std::string& weights);

}  // namespace dvanet::cl_app
