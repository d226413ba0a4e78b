// dvanet_cl, folder mode: pairs matched by file name, a progress bar, decoding overlapped with the
// device, a summary.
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
#include "dvanet_cl/progress.hpp"
#include "dvanet/dvanet.hpp"
#include "dvanet/errors.hpp"
#include "io/calib.hpp"
#include "io/image.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"


namespace dvanet::cl_app {

using cli::median;
using cli::one_line;
using cli::parse_double;
using cli::parse_int;
using cli::UsageError;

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

}  // namespace dvanet::cl_app
