// dvanet_eval: the paper's evaluation (EPE, n-pixel errors, D1, WRDE) of one disparity map or of a
// dataset, for the model, OpenCV's StereoSGBM or precomputed estimates. This file parses the
// arguments and runs the loop over the pairs; the readers are src/eval/datasets.hpp, the baseline
// src/eval/sgbm.hpp, the report (text, JSON, plot) src/eval/report.hpp.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "cli_util.hpp"
#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"
#include "dvanet/metrics.hpp"
#include "eval/datasets.hpp"
#include "eval/report.hpp"
#include "eval/sgbm.hpp"

namespace fs = std::filesystem;
namespace dm = dvanet::metrics;
namespace ev = dvanet::eval;
using dvanet::cli::parse_double;
using dvanet::cli::parse_int;
using dvanet::cli::UsageError;
using ev::fmt;
using ev::MethodSpec;
using ev::MethodState;
using ev::Run;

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
    "  --maxdisp N              model disparity range, multiple of 64 (default: rsrd 64; else the\n"
    "                           model's own from its metadata when it runs, else 192)\n"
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

struct Help {};

// ------------------------------------------------------------------------------------------------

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
    if (i + n >= argc) throw UsageError(std::string(argv[i]) + " expects " + (n == 1 ? "a value" : "two values"));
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
        else throw UsageError("--method expects model or sgbm, got '" + m + "'");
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
      if (o.methods.empty()) throw UsageError("--label names the previous --method or --est-dir; none given before it");
      o.methods.back().label = l;
    } else if (a == "--subset") {
      const std::string s = val();
      if (s == "noc") o.noc = true;
      else if (s != "all") throw UsageError("--subset expects all or noc, got '" + s + "'");
    } else if (a == "--final-pass") o.final_pass = true;
    else if (a == "--filter") o.filter = val();
    else if (a == "--limit") o.limit = parse_int(a, val());
    else if (a == "--crop") {
      const std::string c = val();
      if (std::sscanf(c.c_str(), "%dx%d+%d+%d", &o.crop_w, &o.crop_h, &o.crop_x, &o.crop_y) != 4 || o.crop_w <= 0 ||
          o.crop_h <= 0 || o.crop_x < 0 || o.crop_y < 0)
        throw UsageError("--crop expects WxH+X+Y (e.g. 128x96+300+200), got '" + c + "'");
      o.crop = true;
    } else if (a == "--weights") o.weights = val();
    else if (a == "--maxdisp") o.maxdisp = parse_int(a, val());
    else if (a == "--device") o.device = parse_int(a, val());
    else if (a == "--sgbm-ndisp") o.sgbm_ndisp = parse_int(a, val());
    else if (a == "--sgbm-block") o.sgbm_block = parse_int(a, val());
    else if (a == "--max-disp-gt") o.max_disp_gt = parse_double(a, val());
    else if (a == "--focal") o.focal = parse_double(a, val());
    else if (a == "--baseline") o.baseline = parse_double(a, val());
    else if (a == "--doffs") o.doffs = parse_double(a, val());
    else if (a == "--zmin") o.zmin = parse_double(a, val());
    else if (a == "--zmax") o.zmax = parse_double(a, val());
    else if (a == "--res") o.res = parse_double(a, val());
    else if (a == "--min-images") o.min_images = parse_int(a, val());
    else if (a == "--min-pixels") o.min_pixels = parse_int(a, val());
    else if (a == "--unit") o.unit = val();
    else if (a == "--json") o.json = val();
    else if (a == "--plot") o.plot = val();
    else if (a == "--curve") o.curve = true;
    else if (a == "--quiet") o.quiet = true;
    else throw UsageError("unknown option '" + a + "' (see --help)");
  }
  const bool pair = !o.est.empty() || !o.gt.empty();
  if (pair && !o.dataset.empty()) throw UsageError("give either --est/--gt (one pair) or --dataset, not both");
  if (!pair && o.dataset.empty()) throw UsageError("nothing to evaluate: give --est FILE --gt FILE or --dataset NAME ROOT");
  if (pair && (o.est.empty() || o.gt.empty())) throw UsageError("one pair needs both --est and --gt");
  if (pair && !o.methods.empty()) throw UsageError("--method and --est-dir apply to --dataset; one pair takes --est");
  if (!pair && !o.mask.empty()) throw UsageError("--mask applies to one pair (datasets use --subset noc)");
  if (!pair && !o.calib.empty()) throw UsageError("--calib applies to one pair (datasets read their calibration)");
  if (!o.calib.empty() && (std::isfinite(o.focal) || std::isfinite(o.baseline)))
    throw UsageError("give either --calib or --focal/--baseline");
  if (std::isfinite(o.focal) != std::isfinite(o.baseline)) throw UsageError("--focal and --baseline go together");
  const int nz = std::isfinite(o.zmin) + std::isfinite(o.zmax) + std::isfinite(o.res);
  if (nz != 0 && nz != 3) throw UsageError("--zmin, --zmax and --res go together");
  if (o.min_images < 1) throw UsageError("--min-images must be >= 1");
  if (o.min_pixels < 0) throw UsageError("--min-pixels must be >= 0");
  if (o.sgbm_block < 1 || o.sgbm_block % 2 == 0 || o.sgbm_block > 31) throw UsageError("--sgbm-block must be odd, 1..31");
  if (o.sgbm_ndisp < 0 || o.sgbm_ndisp > 1024) throw UsageError("--sgbm-ndisp must be 0..1024");
  if (o.limit < 0) throw UsageError("--limit must be >= 0");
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

ev::ReportOptions report_options(const Options& o) {
  ev::ReportOptions r;
  r.noc = o.noc;
  r.curve = o.curve;
  r.json = o.json;
  r.plot = o.plot;
  return r;
}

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
    ev::enable_wrde(&run, cam, range, o.min_images, o.min_pixels);
    m.wrde = std::make_unique<dm::WrdeAccumulator>(run.wcfg);
    char b[160];
    std::snprintf(b, sizeof b, " (f %g px, b %g %s, doffs %g px)", cam.focal, cam.baseline, run.unit.c_str(), cam.doffs);
    run.camera_note += b;
  } else if (!cam.known()) {
    run.camera_note = "needs --calib or --focal/--baseline";
  } else {
    run.camera_note = "needs --zmin/--zmax/--res";
  }
  ev::add_pair(m, run.max_disp_gt, est.data, gt.data, extra, gt.width, gt.height, nullptr);
  m.pixels = gt.data.size();
  run.methods.push_back(std::move(m));
  ev::finish_report(run, report_options(o));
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
  // default: 64 for RSRD (the paper's evaluation), else the model's own range (its metadata) when
  // the model is one of the methods, else the paper's 192
  int maxdisp = o.maxdisp > 0 ? o.maxdisp : (kind == ev::DatasetKind::Rsrd ? 64 : dvanet::kPaperMaxdisp);
  const bool runs_model = std::any_of(o.methods.begin(), o.methods.end(),
                                      [](const MethodSpec& m) { return m.kind == MethodSpec::Model; });
  const std::string weights = runs_model ? dvanet::cli::resolve_weights(o.weights) : std::string();
  std::unique_ptr<dvanet::Model> model;  // loaded once: ModelOptions::maxdisp 0 lets it pick its own
  if (!weights.empty()) {
    const bool own = o.maxdisp <= 0 && kind != ev::DatasetKind::Rsrd;
    model = std::make_unique<dvanet::Model>(dvanet::ModelOptions{o.device, weights, own ? 0 : maxdisp, false});
    maxdisp = model->maxdisp();
    if (!o.quiet)
      std::fprintf(stderr, "dvanet_eval: loaded %s (maxdisp %d, device %d)\n", weights.c_str(), maxdisp, o.device);
  }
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
    ev::enable_wrde(&run, cam0, range, o.min_images, o.min_pixels);
  } else if (!cam0.known()) {
    run.camera_note = "no camera: give --focal/--baseline";
  } else {
    run.camera_note = std::string("no depth range for ") + run.dataset + ": give --zmin/--zmax/--res";
  }

  // methods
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
      if (!o.default_methods)
        throw dvanet::InputError("--method model needs --weights FILE (" + dvanet::cli::bundled_model_not_found() + ")");
      m.skipped = std::string("no --weights given and no bundled ") + dvanet::io::kBundledWeightsName + " found";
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
        est = ev::run_sgbm(s.left, s.right, sgbm_ndisp, o.sgbm_block, &m.filled, &m.sgbm_ndisp);
      } else {
        est = model->run(s.left, s.right).disparity;
      }
      m.ms += std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      m.pixels += est.size();
      ev::add_pair(m, run.max_disp_gt, est, s.gt.data, s.mask, w, h, &pc);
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
  ev::finish_report(run, report_options(o));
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
  } catch (const UsageError& e) {
    std::fprintf(stderr, "dvanet_eval: %s\n", dvanet::cli::one_line(e.what()).c_str());
    return 2;
  }
  try {
    return o.dataset.empty() ? eval_pair(o) : eval_dataset(o);
  } catch (const dvanet::DeviceError& e) {
    std::fprintf(stderr, "dvanet_eval: %s\n", dvanet::cli::one_line(e.what()).c_str());
    return 3;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "dvanet_eval: %s\n", dvanet::cli::one_line(e.what()).c_str());
    return 2;
  }
}
