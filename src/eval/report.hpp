// dvanet_eval's results: the per-method accumulators of one evaluation (one pair or a dataset), and
// its report: the text on stdout (settings, the table of figures, the per-bin curves, notes), the
// --json file and the --plot figure.
#pragma once
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "dvanet/metrics.hpp"
#include "eval/datasets.hpp"

namespace dvanet::eval {

// One method of an evaluation: the model, OpenCV StereoSGBM, or precomputed estimates in a folder.
struct MethodSpec {
  enum Kind { Model, Sgbm, EstDir } kind;
  std::string dir;    // EstDir: the folder
  std::string label;  // its name in the table, the JSON and the plot
};

// The accumulated results of one method.
struct MethodState {
  MethodSpec spec;
  metrics::DisparityAccumulator disp;
  std::unique_ptr<metrics::WrdeAccumulator> wrde;  // when the run computes WRDE
  int pairs = 0;
  double ms = 0;                    // time spent computing the estimates
  uint64_t pixels = 0, filled = 0;  // estimated pixels; of those, filled by StereoSGBM's hole filling
  int sgbm_ndisp = 0;   // numDisparities StereoSGBM used (the largest over the pairs)
  std::string skipped;  // why the method did not run ("" = it ran)
};

// One evaluation.
struct Run {
  std::string what;  // "middlebury at ROOT: 1 pair" / "one pair: EST against GT"
  std::string dataset;
  std::string unit;  // depth unit of the labels
  bool wrde = false;
  metrics::WrdeConfig wcfg;
  std::string camera_note;  // where the camera came from, or why there is no WRDE
  double max_disp_gt = 0;   // upper bound of valid ground truth (<= 0: none)
  std::vector<MethodState> methods;
  std::vector<std::string> notes;  // printed after the table and written to the JSON
};

// printf of `v` with format `f` ("%.3f"); "-" for NaN, "inf" / "-inf" for infinities.
std::string fmt(const char* f, double v);

// Turns WRDE on for the run: run->wcfg from the camera, the depth range and the bin rules, validated
// (metrics::WrdeConfig::validate throws InputError naming a bad field).
void enable_wrde(Run* run, const Camera& cam, const DepthRange& range, int min_images, int min_pixels);

// Adds one pair's estimate to a method: the disparity figures over the pixels with a ground truth in
// (0.1, max_disp_gt) (max_disp_gt <= 0: no upper bound) where `extra` (1 = use; empty = all) allows,
// and, when the method accumulates WRDE, its depth errors (the original's rule: every ground-truth
// pixel > 0.1 that `extra` allows) with camera `cam` (null: the run's).
void add_pair(MethodState& m, double max_disp_gt, const std::vector<float>& est, const std::vector<float>& gt,
              const std::vector<uint8_t>& extra, int w, int h, const metrics::DepthCamera* cam);

// The --json document: the first method that ran at the top level (epe, bad1..bad4, d1 as fractions;
// wrde, wrde_near, wrde_medium, wrde_far in percent; curve, pairs, valid_pixels, ...), then
// max_disp_gt, wrde_config, notes, and every method under "methods". Non-finite numbers are null.
std::string run_json(const Run& run);

struct ReportOptions {
  bool noc = false;    // the non-occluded subset was evaluated (said in the header)
  bool curve = false;  // print the per-bin curves
  std::string json;    // write run_json() here ("" = no)
  std::string plot;    // write the WRDE figure (PNG) here ("" = no)
};

// The WRDE notes finish_report() adds (no bin kept, estimates behind the camera), for callers that
// build the JSON themselves (the Python module's wrde()).
void add_wrde_notes(Run* run);

// Adds the WRDE notes (no bin kept, estimates behind the camera), prints the report to stdout and
// writes the JSON and the plot (atomically; io::OutputError when a file cannot be written).
void finish_report(Run& run, const ReportOptions& options);

}  // namespace dvanet::eval
