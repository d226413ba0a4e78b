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
#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"
#include "io/calib.hpp"
#include "io/image.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"

namespace fs = std::filesystem;
using namespace dvanet;
using cli::median;
using cli::one_line;
using cli::parse_double;
using cli::parse_int;
using cli::UsageError;

namespace {

const char* kUsage =
    R"(usage: dvanet_cl [options] PAIR                 one side-by-side image: left view in the left half
       dvanet_cl [options] LEFT RIGHT           two images of the same size
       dvanet_cl [options] --left-dir DIR --right-dir DIR
                                                every pair matched by file name
       dvanet_cl --list-devices                 the OpenCL devices ("*" marks the default)
       dvanet_cl --info [-w FILE]               what a weights file says about itself (metadata)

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
      --no-color        do not write STEM_disp_color.png
      --profile         print per-stage and per-layer times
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

exit codes: 0 ok, 2 usage or input error, 3 device or runtime error.
)";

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
};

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
    else throw UsageError("unknown option " + opt);
  }
  return a;
}

// --------------------------------------------------------------------------- metric outputs

struct Metric {
  bool on = false;
  double focal = 0, baseline = 0, doffs = 0;
  bool has_pp = false;
  double cx = 0, cy = 0;
  int calib_w = 0, calib_h = 0;
  std::string calib_path;
};

Metric make_metric(const Args& a) {
  Metric m;
  if (!a.calib.empty()) {
    const io::Calib c = io::read_calib(a.calib);
    m.on = true;
    m.focal = c.focal;
    m.baseline = c.baseline;
    m.doffs = c.doffs;
    m.has_pp = c.has_principal_point;
    m.cx = c.cx;
    m.cy = c.cy;
    m.calib_w = c.width;
    m.calib_h = c.height;
    m.calib_path = a.calib;
  }
  if (a.focal) m.focal = *a.focal;
  if (a.baseline) m.baseline = *a.baseline;
  if (a.doffs) m.doffs = *a.doffs;
  if (a.calib.empty()) {
    if (a.focal.has_value() != a.baseline.has_value())
      throw UsageError(std::string(a.focal ? "--focal" : "--baseline") + " needs " + (a.focal ? "--baseline" : "--focal") +
                       " too (or --calib FILE)");
    if (a.doffs && !a.focal) throw UsageError("--doffs needs --focal and --baseline (or --calib FILE)");
    m.on = a.focal.has_value();
  }
  if (a.ply && !m.on) throw UsageError("--ply needs calibration: --calib FILE, or --focal F --baseline B");
  return m;
}

// --------------------------------------------------------------------------- one pair

// Checked up front; created only when the first outputs are written (a failing run leaves nothing).
fs::path check_out_dir(const std::string& dir) {
  std::error_code ec;
  const fs::path p(dir.empty() ? "." : dir);
  if (fs::exists(p, ec) && !fs::is_directory(p, ec)) throw UsageError("--out " + dir + ": exists and is not a directory");
  return p;
}

void ensure_out_dir(const fs::path& p) {
  std::error_code ec;
  if (fs::is_directory(p, ec)) return;
  fs::create_directories(p, ec);
  if (ec) throw InputError("--out " + p.string() + ": cannot create the directory: " + ec.message());
}

struct Pair {
  std::string stem;
  std::string left, right;  // right empty: `left` is a side-by-side image
  std::string label() const { return right.empty() ? left : left + " + " + right; }
};

struct Loaded {
  ImageRGB8 left, right;
};

void check_size(const ImageRGB8& im, const std::string& path, const char* what) {
  if (im.width < 32 || im.height < 32)
    throw InputError(path + ": " + what + " is " + std::to_string(im.width) + "x" + std::to_string(im.height) +
                     ", below the minimum of 32x32");
}

Loaded load_pair(const Pair& p) {
  Loaded l;
  if (p.right.empty()) {
    const ImageRGB8 pair = io::load_image_rgb8(p.left);
    io::split_side_by_side(pair, p.left, &l.left, &l.right);
    check_size(l.left, p.left, "each view of the side-by-side image");
  } else {
    l.left = io::load_image_rgb8(p.left);
    l.right = io::load_image_rgb8(p.right);
    if (l.left.width != l.right.width || l.left.height != l.right.height)
      throw InputError(p.left + " is " + std::to_string(l.left.width) + "x" + std::to_string(l.left.height) + " but " + p.right +
                       " is " + std::to_string(l.right.width) + "x" + std::to_string(l.right.height) +
                       ": the left and right images must have the same size");
    check_size(l.left, p.left, "the image");
  }
  return l;
}

struct Options {
  Args args;
  Metric metric;
  fs::path out_dir;
};

std::vector<std::string> output_names(const Options& o, const std::string& stem) {
  std::vector<std::string> v = {stem + "_disp.pfm", stem + "_disp.png", stem + "_depthnorm.pfm"};
  if (!o.args.no_color) v.push_back(stem + "_disp_color.png");
  if (o.metric.on) v.push_back(stem + "_depth.pfm");
  if (o.metric.on && o.args.ply) v.push_back(stem + ".ply");
  return v;
}

void print_profile(const Outputs& out, const std::string& stem) {
  std::printf("profile of %s (%dx%d):\n  stages (ms):\n", stem.c_str(), out.width, out.height);
  double sum = 0;
  for (const auto& [name, ms] : out.stage_ms) {
    std::printf("    %-28s %10.3f\n", name.c_str(), ms);
    sum += ms;
  }
  std::printf("    %-28s %10.3f\n", "(sum of stages)", sum);
  std::printf("    %-28s %10.3f\n", "total run", out.total_ms);
  if (out.layer_ms.empty()) {
    std::printf("  no per-layer times (the device reported none)\n");
  } else {
    std::vector<std::pair<std::string, double>> layers(out.layer_ms.begin(), out.layer_ms.end());
    std::sort(layers.begin(), layers.end(), [](const auto& a, const auto& b) { return a.second > b.second; });
    double total = 0;
    for (const auto& l : layers) total += l.second;
    const size_t n = std::min<size_t>(20, layers.size());
    std::printf("  top %zu of %zu layers by kernel time (ms, %% of %.3f ms):\n", n, layers.size(), total);
    for (size_t i = 0; i < n; ++i)
      std::printf("    %-40s %10.3f %6.1f%%\n", layers[i].first.c_str(), layers[i].second,
                  total > 0 ? 100.0 * layers[i].second / total : 0.0);
  }
  std::fflush(stdout);
}

// Runs one pair and writes its outputs (all or none). Returns the network time in ms.
double process_pair(Model& model, const Options& o, const Pair& p, const Loaded& im, std::vector<std::string>* written) {
  const Outputs out = model.run(im.left, im.right);
  const int W = out.width, H = out.height;
  if (out.disparity.size() != size_t(W) * H || out.depth_norm.size() != size_t(W) * H)
    throw DeviceError("the network returned " + std::to_string(out.disparity.size()) + " disparities for a " + std::to_string(W) +
                      "x" + std::to_string(H) + " pair");
  if (o.args.profile) print_profile(out, p.stem);

  ensure_out_dir(o.out_dir);
  io::StagedFiles files;
  auto path = [&](const std::string& suffix) { return (o.out_dir / (p.stem + suffix)).string(); };
  files.add(path("_disp.pfm"), io::encode_pfm(out.disparity, W, H));
  files.add(path("_disp.png"), io::encode_png16(io::disparity_to_u16(out.disparity), W, H));
  if (!o.args.no_color) files.add(path("_disp_color.png"), io::encode_disparity_color_png(out.disparity, W, H));
  files.add(path("_depthnorm.pfm"), io::encode_pfm(out.depth_norm, W, H));
  if (o.metric.on) {
    const Metric& m = o.metric;
    if (!o.args.quiet && m.calib_w > 0 && m.calib_h > 0 && (m.calib_w != W || m.calib_h != H))
      std::fprintf(stderr, "dvanet_cl: warning: %s is for %dx%d images but %s is %dx%d; the metric outputs assume it fits\n",
                   m.calib_path.c_str(), m.calib_w, m.calib_h, p.stem.c_str(), W, H);
    const auto depth = io::metric_depth(out.disparity, m.focal, m.baseline, m.doffs);
    files.add(path("_depth.pfm"), io::encode_pfm(depth, W, H));
    if (o.args.ply) {
      const double cx = m.has_pp ? m.cx : (W - 1) / 2.0, cy = m.has_pp ? m.cy : (H - 1) / 2.0;
      files.add(path(".ply"), io::encode_ply(io::point_cloud(depth, im.left, m.focal, cx, cy)));
    }
  }
  files.commit();
  if (written) *written = files.paths();
  return out.total_ms;
}

// --------------------------------------------------------------------------- setup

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

// --------------------------------------------------------------------------- directory mode

bool is_image_name(const fs::path& p) {
  static const std::set<std::string> ext = {".png", ".jpg", ".jpeg", ".jpe", ".bmp", ".dib", ".tif", ".tiff", ".ppm",
                                            ".pgm", ".pbm", ".pnm", ".pxm", ".webp", ".jp2", ".sr",  ".ras", ".exr",
                                            ".hdr", ".pic", ".pfm"};
  std::string e = p.extension().string();
  std::transform(e.begin(), e.end(), e.begin(), [](unsigned char c) { return char(std::tolower(c)); });
  return ext.count(e) > 0;
}

std::vector<std::string> list_images(const std::string& dir, const char* opt) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) throw UsageError(std::string(opt) + " " + dir + ": not a directory");
  std::vector<std::string> names;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    const fs::path name = it->path().filename();
    if (name.string().empty() || name.string()[0] == '.') continue;
    std::error_code e2;
    if (!it->is_regular_file(e2) || !is_image_name(name)) continue;
    names.push_back(name.string());
  }
  if (ec) throw InputError(std::string(opt) + " " + dir + ": cannot list the directory: " + ec.message());
  std::sort(names.begin(), names.end());
  return names;
}

class Progress {
 public:
  Progress(size_t total, bool quiet) : total_(total), quiet_(quiet), tty_(::isatty(2) != 0) {}
  void done(size_t i, const std::string& name, double ms) {
    if (quiet_) return;
    if (tty_) {
      const int width = 30;
      const int filled = int(double(i) / double(std::max<size_t>(total_, 1)) * width);
      std::string bar(size_t(filled), '#');
      bar.resize(width, '.');
      std::fprintf(stderr, "\r\033[K[%s] %zu/%zu  %s  %.0f ms", bar.c_str(), i, total_, name.c_str(), ms);
      drawn_ = true;
    } else {
      std::fprintf(stderr, "[%zu/%zu] %s: %.1f ms\n", i, total_, name.c_str(), ms);
    }
    std::fflush(stderr);
  }
  // An error line: starts on a fresh line when the bar is drawn.
  void error(const std::string& msg) {
    if (tty_ && drawn_) std::fprintf(stderr, "\r\033[K");
    std::fprintf(stderr, "dvanet_cl: %s\n", msg.c_str());
    std::fflush(stderr);
  }
  void finish() {
    if (tty_ && drawn_ && !quiet_) std::fprintf(stderr, "\n");
  }

 private:
  size_t total_;
  bool quiet_, tty_, drawn_ = false;
};

int dir_mode(const Options& o, const std::string& weights) {
  const Args& a = o.args;
  const auto lefts = list_images(a.left_dir, "--left-dir");
  const auto rights = list_images(a.right_dir, "--right-dir");
  if (lefts.empty()) throw InputError("--left-dir " + a.left_dir + ": no image files");
  const std::set<std::string> right_set(rights.begin(), rights.end()), left_set(lefts.begin(), lefts.end());

  Progress progress(lefts.size(), a.quiet);
  int failed = 0, worst = 0;
  auto fail = [&](const std::string& msg, int code) {
    progress.error(msg);
    ++failed;
    worst = std::max(worst, code);
  };
  for (const auto& r : rights)
    if (!left_set.count(r) && !a.quiet)
      progress.error("warning: " + (fs::path(a.right_dir) / r).string() + " has no partner in " + a.left_dir + "; ignored");

  // Pairs, in name order; a stem seen twice (a.png, a.jpg) would overwrite outputs.
  std::vector<Pair> pairs;
  std::map<std::string, std::string> stems;
  for (const auto& l : lefts) {
    const std::string lp = (fs::path(a.left_dir) / l).string();
    if (!right_set.count(l)) {
      fail(lp + ": no partner " + (fs::path(a.right_dir) / l).string(), 2);
      continue;
    }
    const std::string stem = fs::path(l).stem().string();
    if (auto it = stems.find(stem); it != stems.end()) {
      fail(lp + ": its outputs " + stem + "_* would overwrite those of " + it->second + "; rename one", 2);
      continue;
    }
    stems[stem] = lp;
    pairs.push_back({stem, lp, (fs::path(a.right_dir) / l).string()});
  }

  std::unique_ptr<Model> model;
  if (!pairs.empty()) model = std::make_unique<Model>(ModelOptions{a.device, weights, a.maxdisp, a.profile});

  std::vector<double> pair_ms, net_ms;
  size_t index = size_t(failed);
  // Host I/O overlapped with the device: the next pair is read and decoded on a second thread while
  // the current one runs (its errors surface, per pair, from get()).
  auto start_load = [&pairs](size_t k) {
    return std::async(std::launch::async, [&pairs, k] { return load_pair(pairs[k]); });
  };
  std::future<Loaded> cur;
  if (!pairs.empty()) cur = start_load(0);
  for (size_t k = 0; k < pairs.size(); ++k) {
    const auto& p = pairs[k];
    ++index;
    const auto t0 = std::chrono::steady_clock::now();
    std::future<Loaded> next;
    if (k + 1 < pairs.size()) next = start_load(k + 1);
    try {
      const Loaded im = cur.get();
      const double ms = process_pair(*model, o, p, im, nullptr);
      const double total = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      pair_ms.push_back(total);
      net_ms.push_back(ms);
      progress.done(index, fs::path(p.left).filename().string(), total);
    } catch (const InputError& e) {
      fail(one_line(e.what()), 2);
    } catch (const BuildError& e) {
      fail(cli::first_line(e.what()), 3);
    } catch (const std::bad_alloc&) {
      fail(p.label() + ": out of host memory", 3);
    } catch (const std::exception& e) {
      fail(p.label() + ": " + one_line(e.what()), 3);
    }
    cur = std::move(next);
  }
  progress.finish();
  if (!a.quiet) {
    std::printf("%zu pairs: %zu ok, %d failed; per pair: mean %.1f ms, median %.1f ms (network mean %.1f ms, median %.1f ms)\n",
                lefts.size(), pair_ms.size(), failed, cli::mean(pair_ms), median(pair_ms), cli::mean(net_ms),
                median(net_ms));
    if (!pair_ms.empty()) std::printf("outputs in %s\n", o.out_dir.string().c_str());
  }
  return failed ? std::max(worst, 2) : 0;
}

// --------------------------------------------------------------------------- main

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
  if (a.info && (!a.inputs.empty() || !a.left_dir.empty() || !a.right_dir.empty()))
    throw UsageError("--info takes no input images (it describes --weights FILE, default the bundled model)");
  if (a.info) return cli::print_weights_info(resolve_weights(a));
  const bool dirs = !a.left_dir.empty() || !a.right_dir.empty();
  if (dirs) {
    if (a.left_dir.empty() || a.right_dir.empty()) throw UsageError("--left-dir and --right-dir go together");
    if (!a.inputs.empty()) throw UsageError("give either image files or --left-dir/--right-dir, not both");
  } else if (a.inputs.empty()) {
    throw UsageError("no input: give PAIR, LEFT RIGHT, or --left-dir DIR --right-dir DIR");
  } else if (a.inputs.size() > 2) {
    throw UsageError("too many inputs (" + std::to_string(a.inputs.size()) + "): give PAIR or LEFT RIGHT");
  }

  Options o;
  o.args = a;
  o.metric = make_metric(a);
  const std::string weights = resolve_weights(a);
  o.out_dir = check_out_dir(a.out_dir);
  if (dirs) return dir_mode(o, weights);

  Pair p;
  p.left = a.inputs[0];
  if (a.inputs.size() == 2) p.right = a.inputs[1];
  p.stem = fs::path(p.left).stem().string();
  if (p.stem.empty()) throw InputError(p.left + ": no file name to name the outputs after");
  const Loaded im = load_pair(p);  // input errors before the (slow) model load
  Model model(ModelOptions{a.device, weights, a.maxdisp, a.profile});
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
