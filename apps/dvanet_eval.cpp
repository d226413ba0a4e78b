// dvanet_eval: the paper's evaluation (EPE, n-pixel errors, D1, WRDE) of one disparity map or of a
// dataset, for the model, OpenCV's StereoSGBM or precomputed estimates.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <memory>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"
#include "dvanet/metrics.hpp"
#include "eval/datasets.hpp"
#include "eval/plot.hpp"
#include "io/outputs.hpp"

namespace fs = std::filesystem;
namespace dm = dvanet::metrics;
namespace ev = dvanet::eval;

namespace {

const char* kUsage =
    "usage: dvanet_eval --est FILE --gt FILE [--mask FILE] [--calib FILE | --focal F --baseline B [--doffs D]]\n"
    "                   [--zmin Z --zmax Z --res R] [options]\n"
    "       dvanet_eval --dataset kitti2015|kitti2012|middlebury|rsrd|sceneflow ROOT\n"
    "                   [--method model|sgbm]... [--est-dir DIR]... [options]\n"
    "\n"
    "Evaluates disparity maps as the DVANet paper does: EPE, >1/>2/>3/>4 px (Middlebury bad-2.0 and\n"
    "bad-4.0 are the >2 and >4 px figures), KITTI D1 (> 3 px and > 5 %) over the pixels with\n"
    "0.1 < gt < --max-disp-gt, and the weighted relative depth error WRDE with its near / medium / far\n"
    "means and per-bin curve. Disparity files: .pfm, 16-bit KITTI .png (value / 256, 0 = invalid), .npy.\n"
    "\n"
    "One pair:\n"
    "  --est FILE, --gt FILE    estimate and ground truth (same size)\n"
    "  --mask FILE              extra validity: 255 = use (Middlebury mask0nocc.png), or a 0/1 mask\n"
    "  --calib FILE             Middlebury calib.txt: f = cam0[0][0], doffs, baseline (mm); also gives\n"
    "                           the default depth range (as for --dataset middlebury)\n"
    "  --focal F --baseline B   camera (depth is in the baseline's unit); --doffs D (default 0)\n"
    "\n"
    "A dataset (layouts: src/eval/datasets.hpp):\n"
    "  --dataset NAME ROOT      kitti2015, kitti2012 (image_2/3 or colored_0/1, disp_occ[_0] or\n"
    "                           disp_noc[_0], calib files), middlebury (scene folders: im0.png, im1.png,\n"
    "                           disp0.pfm, calib.txt, mask0nocc.png), rsrd (dense subset, *_half\n"
    "                           folders; the paper's crop of the top 28 rows), sceneflow (disparity/ and\n"
    "                           frames_cleanpass/)\n"
    "  --method model|sgbm      run the model (dvanet::Model) or OpenCV StereoSGBM on every pair;\n"
    "                           repeatable, or comma-separated. Default when neither --method nor\n"
    "                           --est-dir is given: model,sgbm (the model is skipped, with a note, when\n"
    "                           no weights are given or bundled)\n"
    "  --est-dir DIR            precomputed estimates: <scene>.pfm (Middlebury), <image stem>.png/.pfm\n"
    "                           (KITTI, RSRD, Scene Flow; Scene Flow also <relative path>.pfm); .npy\n"
    "                           too. Repeatable: one method (curve) per folder, named after it\n"
    "  --label NAME             name of the previous --method or --est-dir in the table and plot\n"
    "  --subset all|noc         all pixels with a ground truth (default), or non-occluded only\n"
    "                           (KITTI disp_noc*, Middlebury mask0nocc.png == 255)\n"
    "  --final-pass             Scene Flow: frames_finalpass instead of frames_cleanpass\n"
    "  --filter TEXT            only pairs whose relative path contains TEXT\n"
    "  --limit N                only the first N pairs\n"
    "  --crop WxH+X+Y           evaluate this crop of every pair (estimates may be full size)\n"
    "\n"
    "Model and StereoSGBM:\n"
    "  --weights FILE           .ckpt or .safetensors (default: the bundled model when installed)\n"
    "  --maxdisp N              model disparity range, multiple of 64 (default 192; rsrd 64)\n"
    "  --device N               OpenCL device (default 0)\n"
    "  --sgbm-ndisp N           StereoSGBM numDisparities (default: Middlebury ndisp, else --maxdisp;\n"
    "                           rounded up to a multiple of 16)\n"
    "  --sgbm-block N           StereoSGBM blockSize, odd (default 5). The other parameters: P1 = 8*3*b^2,\n"
    "                           P2 = 32*3*b^2, uniquenessRatio 10, speckleWindowSize 100,\n"
    "                           speckleRange 2, disp12MaxDiff 1, preFilterCap 63, MODE_SGBM_3WAY;\n"
    "                           unmatched pixels are filled from their row (the smaller of the nearest\n"
    "                           valid disparities left and right, as the KITTI devkit interpolates)\n"
    "\n"
    "Metrics:\n"
    "  --max-disp-gt D          upper bound of valid ground truth (default --maxdisp; <= 0: none)\n"
    "  --zmin Z --zmax Z --res R  WRDE depth range and bin width, in the baseline's unit. Defaults:\n"
    "                           kitti 7..50 m, 0.15 m bins (the evaluation code; the paper's text says\n"
    "                           0.40 m), f 719 px, b 0.537 m unless calib files give them; rsrd 2..8 m,\n"
    "                           0.15 m, f 1001.46 px, b 0.1188 m; middlebury from calib.txt in mm:\n"
    "                           f*b/(vmax+doffs) .. f*b/(vmin+doffs) rounded to 100 mm, the bin width the\n"
    "                           smallest of 10/20/25/50/100/... mm giving at most 60 bins (Motorcycle:\n"
    "                           2100..5100 mm, 50 mm); sceneflow: no WRDE unless given\n"
    "  --min-images N           a depth bin is kept when at least N images have more than 10 pixels in\n"
    "                           it (default 10, the paper's; use 1 for a single pair)\n"
    "  --min-pixels N           an image counts in a bin with more than N pixels there (default 10)\n"
    "  --unit TEXT              depth unit for labels (default: m, mm for Middlebury)\n"
    "\n"
    "Output:\n"
    "  --json FILE              every figure: epe, bad1..bad4, d1 (fractions), wrde, wrde_near,\n"
    "                           wrde_medium, wrde_far (percent), curve [{z, rel_err, images}], pairs,\n"
    "                           valid_pixels, for the first method at the top level and for each method\n"
    "                           under \"methods\"\n"
    "  --plot FILE.png          relative depth error (%) against depth, one curve per method, the three\n"
    "                           segments shaded\n"
    "  --curve                  print the per-bin curve too\n"
    "  --quiet                  no progress bar\n"
    "  -h, --help               show this help\n"
    "\n"
    "Exit status: 0 on success, 2 on bad arguments or input files, 3 on OpenCL/device errors.\n";

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string one_line(std::string s) {
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  return s;
}

struct Usage : std::runtime_error {
  using std::runtime_error::runtime_error;
};
struct Help {};

double to_double(const std::string& opt, const std::string& v) {
  char* end = nullptr;
  const double d = std::strtod(v.c_str(), &end);
  if (v.empty() || *end != '\0' || !std::isfinite(d)) throw Usage(opt + " expects a number, got '" + v + "'");
  return d;
}
int to_int(const std::string& opt, const std::string& v) {
  char* end = nullptr;
  const long d = std::strtol(v.c_str(), &end, 10);
  if (v.empty() || *end != '\0' || d < -1000000000L || d > 1000000000L)
    throw Usage(opt + " expects an integer, got '" + v + "'");
  return int(d);
}

// ------------------------------------------------------------------------------------------------

struct MethodSpec {
  enum Kind { Model, Sgbm, EstDir } kind;
  std::string dir;
  std::string label;
};

struct Options {
  // pair mode
  std::string est, gt, mask, calib;
  // dataset mode
  std::string dataset, root;
  std::vector<MethodSpec> methods;
  bool noc = false, final_pass = false;
  std::string filter;
  int limit = 0;
  bool crop = false;
  int crop_x = 0, crop_y = 0, crop_w = 0, crop_h = 0;
  // model / sgbm
  std::string weights;
  int maxdisp = 0, device = 0, sgbm_ndisp = 0, sgbm_block = 5;
  // metrics
  double max_disp_gt = kNaN;
  double focal = kNaN, baseline = kNaN, doffs = kNaN;
  double zmin = kNaN, zmax = kNaN, res = kNaN;
  int min_images = 10, min_pixels = 10;
  std::string unit;
  // output
  std::string json, plot;
  bool curve = false, quiet = false;
  bool default_methods = false;  // neither --method nor --est-dir: model (when weights exist) and sgbm
};

Options parse(int argc, char** argv) {
  Options o;
  auto need = [&](int& i, int n) {
    if (i + n >= argc) throw Usage(std::string(argv[i]) + " expects " + (n == 1 ? "a value" : "two values"));
  };
  bool default_methods = true;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "-h" || a == "--help") throw Help{};
    auto val = [&]() {
      need(i, 1);
      return std::string(argv[++i]);
    };
    if (a == "--est") o.est = val();
    else if (a == "--gt") o.gt = val();
    else if (a == "--mask") o.mask = val();
    else if (a == "--calib") o.calib = val();
    else if (a == "--dataset") {
      need(i, 2);
      o.dataset = argv[++i];
      o.root = argv[++i];
    } else if (a == "--method") {
      std::stringstream ss(val());
      std::string m;
      while (std::getline(ss, m, ',')) {
        if (m == "model") o.methods.push_back({MethodSpec::Model, "", "model"});
        else if (m == "sgbm") o.methods.push_back({MethodSpec::Sgbm, "", "sgbm"});
        else throw Usage("--method expects model or sgbm, got '" + m + "'");
      }
      default_methods = false;
    } else if (a == "--est-dir") {
      const std::string d = val();
      std::string label = fs::path(d).lexically_normal().filename().string();
      if (label.empty() || label == ".") label = fs::path(d).lexically_normal().parent_path().filename().string();
      if (label.empty()) label = d;
      o.methods.push_back({MethodSpec::EstDir, d, label});
      default_methods = false;
    } else if (a == "--label") {
      const std::string l = val();
      if (o.methods.empty()) throw Usage("--label names the previous --method or --est-dir; none given before it");
      o.methods.back().label = l;
    } else if (a == "--subset") {
      const std::string s = val();
      if (s == "noc") o.noc = true;
      else if (s != "all") throw Usage("--subset expects all or noc, got '" + s + "'");
    } else if (a == "--final-pass") o.final_pass = true;
    else if (a == "--filter") o.filter = val();
    else if (a == "--limit") o.limit = to_int(a, val());
    else if (a == "--crop") {
      const std::string c = val();
      if (std::sscanf(c.c_str(), "%dx%d+%d+%d", &o.crop_w, &o.crop_h, &o.crop_x, &o.crop_y) != 4 || o.crop_w <= 0 ||
          o.crop_h <= 0 || o.crop_x < 0 || o.crop_y < 0)
        throw Usage("--crop expects WxH+X+Y (e.g. 128x96+300+200), got '" + c + "'");
      o.crop = true;
    } else if (a == "--weights") o.weights = val();
    else if (a == "--maxdisp") o.maxdisp = to_int(a, val());
    else if (a == "--device") o.device = to_int(a, val());
    else if (a == "--sgbm-ndisp") o.sgbm_ndisp = to_int(a, val());
    else if (a == "--sgbm-block") o.sgbm_block = to_int(a, val());
    else if (a == "--max-disp-gt") o.max_disp_gt = to_double(a, val());
    else if (a == "--focal") o.focal = to_double(a, val());
    else if (a == "--baseline") o.baseline = to_double(a, val());
    else if (a == "--doffs") o.doffs = to_double(a, val());
    else if (a == "--zmin") o.zmin = to_double(a, val());
    else if (a == "--zmax") o.zmax = to_double(a, val());
    else if (a == "--res") o.res = to_double(a, val());
    else if (a == "--min-images") o.min_images = to_int(a, val());
    else if (a == "--min-pixels") o.min_pixels = to_int(a, val());
    else if (a == "--unit") o.unit = val();
    else if (a == "--json") o.json = val();
    else if (a == "--plot") o.plot = val();
    else if (a == "--curve") o.curve = true;
    else if (a == "--quiet") o.quiet = true;
    else throw Usage("unknown option '" + a + "' (see --help)");
  }
  const bool pair = !o.est.empty() || !o.gt.empty();
  if (pair && !o.dataset.empty()) throw Usage("give either --est/--gt (one pair) or --dataset, not both");
  if (!pair && o.dataset.empty()) throw Usage("nothing to evaluate: give --est FILE --gt FILE or --dataset NAME ROOT");
  if (pair && (o.est.empty() || o.gt.empty())) throw Usage("one pair needs both --est and --gt");
  if (pair && !o.methods.empty()) throw Usage("--method and --est-dir apply to --dataset; one pair takes --est");
  if (!pair && !o.mask.empty()) throw Usage("--mask applies to one pair (datasets use --subset noc)");
  if (!pair && !o.calib.empty()) throw Usage("--calib applies to one pair (datasets read their calibration)");
  if (!o.calib.empty() && (std::isfinite(o.focal) || std::isfinite(o.baseline)))
    throw Usage("give either --calib or --focal/--baseline");
  if (std::isfinite(o.focal) != std::isfinite(o.baseline)) throw Usage("--focal and --baseline go together");
  const int nz = std::isfinite(o.zmin) + std::isfinite(o.zmax) + std::isfinite(o.res);
  if (nz != 0 && nz != 3) throw Usage("--zmin, --zmax and --res go together");
  if (o.min_images < 1) throw Usage("--min-images must be >= 1");
  if (o.min_pixels < 0) throw Usage("--min-pixels must be >= 0");
  if (o.sgbm_block < 1 || o.sgbm_block % 2 == 0 || o.sgbm_block > 31) throw Usage("--sgbm-block must be odd, 1..31");
  if (o.sgbm_ndisp < 0 || o.sgbm_ndisp > 1024) throw Usage("--sgbm-ndisp must be 0..1024");
  if (o.limit < 0) throw Usage("--limit must be >= 0");
  o.default_methods = !pair && default_methods;
  if (o.default_methods) {
    o.methods.push_back({MethodSpec::Model, "", "model"});
    o.methods.push_back({MethodSpec::Sgbm, "", "sgbm"});
  }
  for (size_t i = 0; i < o.methods.size(); ++i)  // unique labels
    for (size_t j = 0; j < i; ++j)
      if (o.methods[i].label == o.methods[j].label) {
        o.methods[i].label += "-" + std::to_string(i + 1);
        break;
      }
  return o;
}

// ------------------------------------------------------------------------------------------------
// StereoSGBM
// ------------------------------------------------------------------------------------------------

// Fills invalid pixels (< 0) of each row with the smaller of the nearest valid values on the left
// and the right (one side at the borders); a row without any valid pixel takes the image's smallest
// valid disparity. Returns the number of filled pixels.
uint64_t fill_holes(std::vector<float>* d, int w, int h) {
  uint64_t filled = 0;
  float global_min = INFINITY;
  for (float v : *d)
    if (v >= 0) global_min = std::min(global_min, v);
  if (!std::isfinite(global_min)) global_min = 0;
  std::vector<float> right(static_cast<size_t>(w));
  for (int y = 0; y < h; ++y) {
    float* r = d->data() + size_t(y) * w;
    float next = -1;
    for (int x = w - 1; x >= 0; --x) {
      if (r[x] >= 0) next = r[x];
      right[size_t(x)] = next;
    }
    float prev = -1;
    for (int x = 0; x < w; ++x) {
      if (r[x] >= 0) {
        prev = r[x];
        continue;
      }
      const float a = prev, b = right[size_t(x)];
      r[x] = (a >= 0 && b >= 0) ? std::min(a, b) : (a >= 0 ? a : (b >= 0 ? b : global_min));
      ++filled;
    }
  }
  return filled;
}

std::vector<float> run_sgbm(const dvanet::ImageRGB8& l, const dvanet::ImageRGB8& r, int ndisp, int block,
                            uint64_t* filled, int* used_ndisp) {
  ndisp = std::max(16, (ndisp + 15) / 16 * 16);
  // OpenCV 4.6's SGBM fails (an assertion in a destructor, which aborts) when numDisparities is not
  // below the width: narrow images get the largest multiple of 16 that fits.
  const int fit = (l.width - block) / 16 * 16;
  if (fit < 16)
    throw dvanet::InputError("StereoSGBM needs images wider than " + std::to_string(16 + block) + " pixels, this one is " +
                             std::to_string(l.width));
  ndisp = std::min(ndisp, fit);
  *used_ndisp = std::max(*used_ndisp, ndisp);
  const int cn = 3;
  auto sgbm = cv::StereoSGBM::create(0, ndisp, block, 8 * cn * block * block, 32 * cn * block * block, 1, 63, 10, 100,
                                     2, cv::StereoSGBM::MODE_SGBM_3WAY);
  cv::Mat ml(l.height, l.width, CV_8UC3, const_cast<uint8_t*>(l.data.data()));
  cv::Mat mr(r.height, r.width, CV_8UC3, const_cast<uint8_t*>(r.data.data()));
  cv::Mat disp16;
  sgbm->compute(ml, mr, disp16);
  std::vector<float> d(size_t(l.width) * l.height);
  for (int y = 0; y < l.height; ++y)
    for (int x = 0; x < l.width; ++x) {
      const int16_t v = disp16.at<int16_t>(y, x);
      d[size_t(y) * l.width + x] = v < 0 ? -1.0f : float(v) / 16.0f;
    }
  *filled += fill_holes(&d, l.width, l.height);
  return d;
}

// ------------------------------------------------------------------------------------------------
// Results
// ------------------------------------------------------------------------------------------------

struct MethodState {
  MethodSpec spec;
  dm::DisparityAccumulator disp;
  std::unique_ptr<dm::WrdeAccumulator> wrde;
  int pairs = 0;
  double ms = 0;
  uint64_t pixels = 0, filled = 0;
  int sgbm_ndisp = 0;   // numDisparities StereoSGBM used (the largest over the pairs)
  std::string skipped;  // why the method did not run
};

struct Run {
  std::string what;  // "middlebury at ROOT" / "one pair"
  std::string dataset;
  std::string unit;
  bool wrde = false;
  dm::WrdeConfig wcfg;
  std::string camera_note;
  double max_disp_gt = 0;
  std::vector<MethodState> methods;
  std::vector<std::string> notes;
};

std::string fmt(const char* f, double v) {
  if (std::isnan(v)) return "-";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

std::string json_num(double v) {
  if (!std::isfinite(v)) return "null";
  char b[64];
  std::snprintf(b, sizeof b, "%.17g", v);
  return b;
}

std::string json_str(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\', o += c;
    else if (static_cast<unsigned char>(c) < 0x20) {
      char b[8];
      std::snprintf(b, sizeof b, "\\u%04x", c);
      o += b;
    } else o += c;
  }
  return o + "\"";
}

using Entries = std::vector<std::pair<std::string, std::string>>;

std::string render(const Entries& e, const std::string& indent) {
  std::string o = "{\n";
  for (size_t i = 0; i < e.size(); ++i)
    o += indent + "  " + json_str(e[i].first) + ": " + e[i].second + (i + 1 < e.size() ? ",\n" : "\n");
  return o + indent + "}";
}

Entries method_entries(const MethodState& m) {
  const dm::DisparityMetrics d = m.disp.mean();
  const dm::DisparityMetrics p = m.disp.pooled();
  dm::WrdeResult w;
  if (m.wrde) w = m.wrde->result();
  Entries e;
  e.push_back({"method", json_str(m.spec.label)});
  if (!m.skipped.empty()) e.push_back({"skipped", json_str(m.skipped)});
  e.push_back({"epe", json_num(d.epe)});
  e.push_back({"bad1", json_num(d.bad1)});
  e.push_back({"bad2", json_num(d.bad2)});
  e.push_back({"bad3", json_num(d.bad3)});
  e.push_back({"bad4", json_num(d.bad4)});
  e.push_back({"d1", json_num(d.d1)});
  e.push_back({"wrde", json_num(w.wrde)});
  e.push_back({"wrde_near", json_num(w.near)});
  e.push_back({"wrde_medium", json_num(w.medium)});
  e.push_back({"wrde_far", json_num(w.far)});
  std::string c = "[";
  bool first = true;
  for (const auto& b : w.bins) {
    if (!b.kept) continue;
    c += std::string(first ? "" : ", ") + "{\"z\": " + json_num(b.z_centre) + ", \"rel_err\": " + json_num(b.rel_err()) +
         ", \"images\": " + std::to_string(b.images) + ", \"segment\": " +
         json_str(b.segment == 0 ? "near" : b.segment == 1 ? "medium" : "far") + ", \"weight\": " + json_num(b.weight) +
         "}";
    first = false;
  }
  e.push_back({"curve", c + "]"});
  e.push_back({"pairs", std::to_string(m.pairs)});
  e.push_back({"valid_pixels", std::to_string(d.valid_pixels)});
  e.push_back({"skipped_pairs", std::to_string(m.disp.skipped())});
  e.push_back({"wrde_images", std::to_string(w.images)});
  e.push_back({"wrde_kept_bins", std::to_string(w.kept_bins)});
  e.push_back({"ms_per_pair", json_num(m.pairs ? m.ms / m.pairs : kNaN)});
  e.push_back({"filled_fraction", json_num(m.pixels ? double(m.filled) / double(m.pixels) : kNaN)});
  e.push_back({"pooled", "{\"epe\": " + json_num(p.epe) + ", \"bad1\": " + json_num(p.bad1) + ", \"bad2\": " +
                             json_num(p.bad2) + ", \"bad3\": " + json_num(p.bad3) + ", \"bad4\": " + json_num(p.bad4) +
                             ", \"d1\": " + json_num(p.d1) + ", \"valid_pixels\": " + std::to_string(p.valid_pixels) +
                             "}"});
  return e;
}

std::string run_json(const Run& run) {
  Entries e;
  e.push_back({"evaluated", json_str(run.what)});
  if (!run.dataset.empty()) e.push_back({"dataset", json_str(run.dataset)});
  // the first method that ran, at the top level
  const MethodState* top = nullptr;
  for (const auto& m : run.methods)
    if (m.skipped.empty()) {
      top = &m;
      break;
    }
  if (!top && !run.methods.empty()) top = &run.methods[0];
  if (top)
    for (auto& kv : method_entries(*top)) e.push_back(kv);
  e.push_back({"max_disp_gt", json_num(run.max_disp_gt > 0 ? run.max_disp_gt : kNaN)});
  if (run.wrde) {
    const auto& c = run.wcfg;
    e.push_back({"wrde_config", "{\"zmin\": " + json_num(c.zmin) + ", \"zmax\": " + json_num(c.zmax) +
                                    ", \"res\": " + json_num(c.res) + ", \"bins\": " + std::to_string(c.bins()) +
                                    ", \"unit\": " + json_str(run.unit) + ", \"min_images\": " +
                                    std::to_string(c.min_images) + ", \"min_pixels\": " + std::to_string(c.min_pixels) +
                                    ", \"border\": " + json_num(c.border) + ", \"camera\": " +
                                    json_str(run.camera_note) + "}"});
  } else {
    e.push_back({"wrde_config", "null"});
  }
  std::string notes = "[";
  for (size_t i = 0; i < run.notes.size(); ++i) notes += (i ? ", " : "") + json_str(run.notes[i]);
  e.push_back({"notes", notes + "]"});
  std::string ms = "[\n";
  for (size_t i = 0; i < run.methods.size(); ++i)
    ms += "    " + render(method_entries(run.methods[i]), "    ") + (i + 1 < run.methods.size() ? ",\n" : "\n");
  e.push_back({"methods", ms + "  ]"});
  return render(e, "") + "\n";
}

void print_table(const Run& run) {
  std::printf("\n%-12s %6s %11s %9s %8s %8s %8s %8s %8s %8s %8s %8s %8s %9s\n", "method", "pairs", "valid px",
              "EPE px", ">1px %", ">2px %", ">3px %", ">4px %", "D1 %", "WRDE %", "near %", "medium %", "far %",
              "ms/pair");
  for (const auto& m : run.methods) {
    if (!m.skipped.empty()) {
      std::printf("%-12s skipped: %s\n", m.spec.label.c_str(), m.skipped.c_str());
      continue;
    }
    const dm::DisparityMetrics d = m.disp.mean();
    dm::WrdeResult w;
    if (m.wrde) w = m.wrde->result();
    std::printf("%-12s %6d %11llu %9s %8s %8s %8s %8s %8s %8s %8s %8s %8s %9s\n", m.spec.label.c_str(), m.pairs,
                static_cast<unsigned long long>(d.valid_pixels), fmt("%.4f", d.epe).c_str(),
                fmt("%.3f", 100 * d.bad1).c_str(), fmt("%.3f", 100 * d.bad2).c_str(), fmt("%.3f", 100 * d.bad3).c_str(),
                fmt("%.3f", 100 * d.bad4).c_str(), fmt("%.3f", 100 * d.d1).c_str(), fmt("%.3f", w.wrde).c_str(),
                fmt("%.3f", w.near).c_str(), fmt("%.3f", w.medium).c_str(), fmt("%.3f", w.far).c_str(),
                fmt("%.1f", m.pairs ? m.ms / m.pairs : kNaN).c_str());
  }
}

void print_curves(const Run& run) {
  for (const auto& m : run.methods) {
    if (!m.wrde || !m.skipped.empty()) continue;
    const dm::WrdeResult w = m.wrde->result();
    std::printf("\ncurve of %s (kept bins):\n  %12s %12s %8s %8s %9s\n", m.spec.label.c_str(),
                ("z " + run.unit).c_str(), "rel err %", "images", "segment", "weight");
    for (const auto& b : w.bins)
      if (b.kept)
        std::printf("  %12.4g %12.4f %8d %8s %9.5f\n", b.z_centre, b.rel_err(), b.images,
                    b.segment == 0 ? "near" : b.segment == 1 ? "medium" : "far", b.weight);
    if (w.kept_bins == 0) std::printf("  (none)\n");
  }
}

void wrde_notes(Run* run) {
  if (!run->wrde) return;
  for (const auto& m : run->methods) {
    if (!m.wrde || !m.skipped.empty()) continue;
    const dm::WrdeResult w = m.wrde->result();
    if (w.kept_bins == 0) {
      int best = 0;
      for (const auto& b : w.bins) best = std::max(best, b.images);
      char b[512];
      std::snprintf(b, sizeof b,
                    "%s: no WRDE: no depth bin was seen in >= %d images (%d evaluated, the best bin in %d); the paper's "
                    "rule keeps bins with >= 10 images: use --min-images %d%s",
                    m.spec.label.c_str(), run->wcfg.min_images, w.images, best, std::max(1, best),
                    w.images == 1 ? " for a single pair" : "");
      run->notes.push_back(b);
    }
    if (m.wrde->nonpositive_estimates() > 0)
      run->notes.push_back(m.spec.label + ": " + std::to_string(m.wrde->nonpositive_estimates()) +
                           " pixels in the WRDE region have an estimate <= -doffs or non-finite (depth infinite or "
                           "negative), which makes their relative error infinite or above 100 %");
  }
}

void write_plot(const Run& run, const std::string& path) {
  std::vector<ev::PlotSeries> series;
  ev::PlotOptions po;
  bool seg_set = false;
  for (const auto& m : run.methods) {
    if (!m.wrde || !m.skipped.empty()) continue;
    const dm::WrdeResult w = m.wrde->result();
    ev::PlotSeries s;
    s.label = m.spec.label;
    if (std::isfinite(w.wrde)) {
      char b[64];
      std::snprintf(b, sizeof b, " (WRDE %.2f%%)", w.wrde);
      s.label += b;
    }
    for (const auto& b : w.bins)
      if (b.kept) {
        s.z.push_back(b.z_centre);
        s.value.push_back(b.rel_err());
      }
    if (!seg_set && w.kept_bins > 0) {
      for (int k = 0; k < 3; ++k)
        for (int j = 0; j < 2; ++j) po.segments[k][j] = w.seg_z[k][j];
      seg_set = true;
    }
    series.push_back(std::move(s));
  }
  po.title = "Relative depth error" + (run.dataset.empty() ? std::string() : " - " + run.dataset);
  po.x_label = "Depth (" + run.unit + ")";
  if (!run.wrde) po.message = "no WRDE: no camera or depth range";
  else if (!seg_set) {
    char b[160];
    std::snprintf(b, sizeof b, "no depth bin with >= %d images (see --min-images)", run.wcfg.min_images);
    po.message = b;
  }
  dvanet::io::write_file_atomic(path, ev::encode_plot_png(series, po));
}

void finish(Run& run, const Options& o) {
  wrde_notes(&run);
  std::printf("dvanet_eval: %s\n", run.what.c_str());
  std::printf("valid pixels: finite ground truth with 0.1 < gt%s%s\n",
              run.max_disp_gt > 0 ? (" < " + fmt("%g", run.max_disp_gt)).c_str() : "", o.noc ? ", non-occluded" : "");
  if (run.wrde) {
    const auto& c = run.wcfg;
    const double last = c.zmin + c.bins() * c.res;
    const std::string upto =
        std::fabs(last - c.zmax) > 1e-9 * std::max(1.0, std::fabs(c.zmax)) ? ", the last ending at " + fmt("%g", last) : "";
    std::printf("WRDE: depth %g..%g %s in %g %s bins (%d%s), %s; border %g%%, an image counts in a bin with > %d "
                "pixels, a bin is kept with >= %d images\n",
                c.zmin, c.zmax, run.unit.c_str(), c.res, run.unit.c_str(), c.bins(), upto.c_str(),
                run.camera_note.c_str(), 100 * c.border, c.min_pixels, c.min_images);
  } else {
    std::printf("WRDE: not computed (%s)\n", run.camera_note.c_str());
  }
  print_table(run);
  if (o.curve) print_curves(run);
  for (const auto& n : run.notes) std::printf("note: %s\n", n.c_str());
  if (!o.json.empty()) dvanet::io::write_file_atomic(o.json, [&] {
      const std::string s = run_json(run);
      return std::vector<uint8_t>(s.begin(), s.end());
    }());
  if (!o.plot.empty()) write_plot(run, o.plot);
}

void add_pair(MethodState& m, const Run& run, const std::vector<float>& est, const std::vector<float>& gt,
              const std::vector<uint8_t>& extra, int w, int h, const dm::DepthCamera* cam) {
  const std::vector<uint8_t> valid = dm::valid_mask(gt, run.max_disp_gt, extra.empty() ? nullptr : &extra);
  m.disp.add(dm::disparity_metrics(est, gt, valid));
  if (m.wrde) {
    // WRDE as the original: every ground-truth pixel > 0.1 (the subset mask zeroes the others).
    const std::vector<float>* g = &gt;
    std::vector<float> masked;
    if (!extra.empty()) {
      masked = gt;
      for (size_t i = 0; i < masked.size(); ++i)
        if (!extra[i]) masked[i] = 0;
      g = &masked;
    }
    if (cam) m.wrde->add(est.data(), g->data(), w, h, *cam);
    else m.wrde->add(est.data(), g->data(), w, h);
  }
  ++m.pairs;
}

// ------------------------------------------------------------------------------------------------

int eval_pair(const Options& o) {
  Run run;
  run.what = "one pair: " + o.est + " against " + o.gt;
  run.max_disp_gt = std::isfinite(o.max_disp_gt) ? o.max_disp_gt : (o.maxdisp > 0 ? o.maxdisp : 192);
  ev::Disparity gt = ev::read_disparity(o.gt, true);
  ev::Disparity est = ev::read_disparity(o.est, false);
  if (est.width != gt.width || est.height != gt.height)
    throw dvanet::InputError(o.est + ": the estimate is " + std::to_string(est.width) + "x" + std::to_string(est.height) +
                             ", the ground truth " + std::to_string(gt.width) + "x" + std::to_string(gt.height));
  std::vector<uint8_t> extra;
  if (!o.mask.empty()) extra = ev::read_mask(o.mask, gt.width, gt.height);
  ev::DepthRange range;
  ev::Camera cam;
  run.unit = o.unit.empty() ? "m" : o.unit;
  if (!o.calib.empty()) {
    const ev::MiddleburyCalib c = ev::read_middlebury_calib(o.calib);
    cam = c.camera;
    range = ev::middlebury_depth_range({c});
    if (o.unit.empty()) run.unit = "mm";
    run.camera_note = "camera from " + o.calib;
  } else if (std::isfinite(o.focal)) {
    cam = {o.focal, o.baseline, std::isfinite(o.doffs) ? o.doffs : 0.0};
    run.camera_note = "camera from --focal/--baseline";
  }
  if (std::isfinite(o.doffs)) cam.doffs = o.doffs;
  if (std::isfinite(o.zmin)) range = {o.zmin, o.zmax, o.res};
  MethodState m;
  m.spec = {MethodSpec::EstDir, "", fs::path(o.est).stem().string()};
  if (cam.known() && range.known()) {
    run.wrde = true;
    run.wcfg.focal = cam.focal;
    run.wcfg.baseline = cam.baseline;
    run.wcfg.doffs = cam.doffs;
    run.wcfg.zmin = range.zmin;
    run.wcfg.zmax = range.zmax;
    run.wcfg.res = range.res;
    run.wcfg.min_images = o.min_images;
    run.wcfg.min_pixels = o.min_pixels;
    m.wrde = std::make_unique<dm::WrdeAccumulator>(run.wcfg);
    char b[160];
    std::snprintf(b, sizeof b, " (f %g px, b %g %s, doffs %g px)", cam.focal, cam.baseline, run.unit.c_str(), cam.doffs);
    run.camera_note += b;
  } else if (!cam.known()) {
    run.camera_note = "needs --calib or --focal/--baseline";
  } else {
    run.camera_note = "needs --zmin/--zmax/--res";
  }
  add_pair(m, run, est.data, gt.data, extra, gt.width, gt.height, nullptr);
  m.pixels = gt.data.size();
  run.methods.push_back(std::move(m));
  finish(run, o);
  return 0;
}

std::string bar(int done, int total) {
  const int n = 30, k = total ? done * n / total : n;
  return "[" + std::string(size_t(k), '#') + std::string(size_t(n - k), '.') + "]";
}

int eval_dataset(const Options& o) {
  const ev::DatasetKind kind = ev::parse_dataset_kind(o.dataset);
  ev::DatasetOptions dopt;
  dopt.noc = o.noc;
  dopt.final_pass = o.final_pass;
  std::vector<ev::PairSpec> all = ev::list_pairs(kind, o.root, dopt);
  std::vector<ev::PairSpec> pairs;
  for (auto& p : all)
    if (o.filter.empty() || p.key.find(o.filter) != std::string::npos) pairs.push_back(p);
  if (o.limit > 0 && int(pairs.size()) > o.limit) pairs.resize(size_t(o.limit));
  if (pairs.empty())
    throw dvanet::InputError(o.root + ": no pair matches --filter '" + o.filter + "' (" + std::to_string(all.size()) +
                             " pairs in the dataset)");

  Run run;
  run.dataset = ev::dataset_name(kind);
  run.what = run.dataset + " at " + o.root + ": " + std::to_string(pairs.size()) + (pairs.size() == 1 ? " pair" : " pairs") +
             (o.crop ? ", crop " + std::to_string(o.crop_w) + "x" + std::to_string(o.crop_h) + "+" +
                           std::to_string(o.crop_x) + "+" + std::to_string(o.crop_y)
                     : std::string());
  const int maxdisp = o.maxdisp > 0 ? o.maxdisp : (kind == ev::DatasetKind::Rsrd ? 64 : 192);
  run.max_disp_gt = std::isfinite(o.max_disp_gt) ? o.max_disp_gt : maxdisp;
  run.unit = !o.unit.empty() ? o.unit : (kind == ev::DatasetKind::Middlebury ? "mm" : "m");

  // camera and depth range
  const bool cam_opt = std::isfinite(o.focal);
  ev::Camera cam0 = ev::default_camera(kind);
  if (cam_opt) cam0 = {o.focal, o.baseline, std::isfinite(o.doffs) ? o.doffs : 0.0};
  bool per_pair = false;
  if (!cam_opt) {
    int with_calib = 0;
    for (const auto& p : pairs) with_calib += p.camera.known();
    if (with_calib > 0 && (kind == ev::DatasetKind::Middlebury || kind == ev::DatasetKind::Kitti2012 ||
                           kind == ev::DatasetKind::Kitti2015)) {
      per_pair = true;
      if (!cam0.known()) cam0 = pairs[0].camera;
      run.camera_note = "camera from the calibration files (" + std::to_string(with_calib) + " of " +
                        std::to_string(pairs.size()) + " pairs" +
                        (with_calib < int(pairs.size()) ? "; the others: f " + fmt("%g", cam0.focal) + " px, b " +
                                                              fmt("%g", cam0.baseline) + " " + run.unit + ")"
                                                        : std::string(")"));
    } else if (cam0.known()) {
      run.camera_note = "camera f " + fmt("%g", cam0.focal) + " px, b " + fmt("%g", cam0.baseline) + " " + run.unit +
                        (kind == ev::DatasetKind::SceneFlow ? " (Scene Flow's virtual camera, baseline 1 unit)"
                                                            : " (the paper's)");
    }
  } else {
    run.camera_note = "camera from --focal/--baseline: f " + fmt("%g", cam0.focal) + " px, b " +
                      fmt("%g", cam0.baseline) + " " + run.unit + ", doffs " + fmt("%g", cam0.doffs) + " px";
  }
  if (std::isfinite(o.doffs) && !cam_opt) cam0.doffs = o.doffs;
  ev::DepthRange range = std::isfinite(o.zmin) ? ev::DepthRange{o.zmin, o.zmax, o.res} : ev::default_depth_range(kind, pairs);
  if (cam0.known() && range.known()) {
    run.wrde = true;
    run.wcfg.focal = cam0.focal;
    run.wcfg.baseline = cam0.baseline;
    run.wcfg.doffs = cam0.doffs;
    run.wcfg.zmin = range.zmin;
    run.wcfg.zmax = range.zmax;
    run.wcfg.res = range.res;
    run.wcfg.min_images = o.min_images;
    run.wcfg.min_pixels = o.min_pixels;
    run.wcfg.validate();
  } else if (!cam0.known()) {
    run.camera_note = "no camera: give --focal/--baseline";
  } else {
    run.camera_note = std::string("no depth range for ") + run.dataset + ": give --zmin/--zmax/--res";
  }

  // methods
  std::unique_ptr<dvanet::Model> model;
  int sgbm_ndisp = o.sgbm_ndisp;
  if (sgbm_ndisp == 0) {
    sgbm_ndisp = maxdisp;
    if (kind == ev::DatasetKind::Middlebury) {
      int nd = 0;
      for (const auto& p : pairs) nd = std::max(nd, p.ndisp);
      if (nd > 0) sgbm_ndisp = nd;
    }
  }
  for (const auto& spec : o.methods) {
    MethodState m;
    m.spec = spec;
    if (run.wrde) m.wrde = std::make_unique<dm::WrdeAccumulator>(run.wcfg);
    if (spec.kind == MethodSpec::Model && !model) {
      std::string weights = o.weights;
      if (weights.empty()) weights = dvanet::io::find_bundled_weights("/proc/self/exe");
      if (weights.empty()) {
        if (!o.default_methods) throw dvanet::InputError("--method model needs --weights FILE (no bundled weights found)");
        m.skipped = std::string("no --weights given and no bundled ") + dvanet::io::kBundledWeightsName + " found";
      } else {
        if (!o.quiet)
          std::fprintf(stderr, "dvanet_eval: loading %s (maxdisp %d, device %d)\n", weights.c_str(), maxdisp, o.device);
        model = std::make_unique<dvanet::Model>(dvanet::ModelOptions{o.device, weights, maxdisp, false});
      }
    }
    if (spec.kind == MethodSpec::EstDir && !fs::is_directory(spec.dir))
      throw dvanet::InputError(spec.dir + ": no such directory (--est-dir)");
    run.methods.push_back(std::move(m));
  }

  // the loop
  const bool tty = isatty(2);
  int last_decile = -1;
  for (size_t i = 0; i < pairs.size(); ++i) {
    const ev::PairSpec& p = pairs[i];
    ev::Sample s = ev::load_sample(kind, p, dopt);
    if (o.crop) ev::crop_sample(&s, o.crop_x, o.crop_y, o.crop_w, o.crop_h);
    const int w = s.gt.width, h = s.gt.height;
    dm::DepthCamera pc{cam0.focal, cam0.baseline, cam0.doffs};
    if (per_pair && p.camera.known()) pc = {p.camera.focal, p.camera.baseline, p.camera.doffs};
    for (auto& m : run.methods) {
      if (!m.skipped.empty()) continue;
      std::vector<float> est;
      const auto t0 = std::chrono::steady_clock::now();
      if (m.spec.kind == MethodSpec::EstDir) {
        const std::string f = ev::find_estimate(m.spec.dir, p);
        if (f.empty())
          throw dvanet::InputError(m.spec.dir + ": no estimate for pair " + p.key + " (looked for " + p.key +
                                   ".pfm/.png/.npy" + (p.name_unique && p.name != p.key ? " and " + p.name + ".*" : "") + ")");
        est = ev::load_estimate(f, s).data;
      } else if (m.spec.kind == MethodSpec::Sgbm) {
        est = run_sgbm(s.left, s.right, sgbm_ndisp, o.sgbm_block, &m.filled, &m.sgbm_ndisp);
      } else {
        est = model->run(s.left, s.right).disparity;
      }
      m.ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      m.pixels += est.size();
      add_pair(m, run, est, s.gt.data, s.mask, w, h, &pc);
    }
    if (!o.quiet) {
      const int done = int(i + 1), total = int(pairs.size());
      if (tty) {
        std::fprintf(stderr, "\r%s %d/%d %-40.40s", bar(done, total).c_str(), done, total, p.key.c_str());
        if (done == total) std::fputc('\n', stderr);
      } else if (done * 10 / total != last_decile) {
        last_decile = done * 10 / total;
        std::fprintf(stderr, "%s %d/%d %s\n", bar(done, total).c_str(), done, total, p.key.c_str());
      }
    }
  }
  for (const auto& m : run.methods)
    if (m.spec.kind == MethodSpec::Sgbm && m.pixels > 0 && m.filled > 0) {
      char b[256];
      std::snprintf(b, sizeof b,
                    "%s: %.2f %% of the pixels had no StereoSGBM match and were filled from their row (numDisparities "
                    "%d, blockSize %d)",
                    m.spec.label.c_str(), 100.0 * double(m.filled) / double(m.pixels), m.sgbm_ndisp, o.sgbm_block);
      run.notes.push_back(b);
    }
  finish(run, o);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  try {
    o = parse(argc, argv);
  } catch (const Help&) {
    std::fputs(kUsage, stdout);
    return 0;
  } catch (const Usage& e) {
    std::fprintf(stderr, "dvanet_eval: %s\n", one_line(e.what()).c_str());
    return 2;
  }
  try {
    return o.dataset.empty() ? eval_pair(o) : eval_dataset(o);
  } catch (const dvanet::DeviceError& e) {
    std::fprintf(stderr, "dvanet_eval: %s\n", one_line(e.what()).c_str());
    return 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dvanet_eval: %s\n", one_line(e.what()).c_str());
    return 2;
  }
}
