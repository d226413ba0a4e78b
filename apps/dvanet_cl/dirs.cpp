// dvanet_cl, folder mode: pairs matched by file name, a progress bar, decoding overlapped with the
// device, a summary.
#include <signal.h>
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

// The temporary files a killed run left in `out_dir`: io::StagedFiles writes each output to
// ".NAME.tmp-PID-N" next to it and renames it into place, so a run killed before its renames leaves
// such files behind (and never a half-written NAME). Removed here when NAME is an output of this
// run and process PID no longer exists (a live process may still be writing it). Returns the count.
size_t remove_stale_temporaries(const fs::path& out_dir, const std::set<std::string>& outputs) {
  size_t removed = 0;
  std::error_code ec;
  if (!fs::is_directory(out_dir, ec)) return 0;
  for (fs::directory_iterator it(out_dir, ec), end; !ec && it != end; it.increment(ec)) {
    const std::string n = it->path().filename().string();
    const size_t t = n.rfind(".tmp-");
    if (n.size() < 2 || n[0] != '.' || t == std::string::npos || !outputs.count(n.substr(1, t - 1))) continue;
    const std::string rest = n.substr(t + 5);  // PID-N
    const size_t dash = rest.find('-');
    if (dash == 0 || dash == std::string::npos || dash > 9) continue;
    long pid = 0;
    bool digits = true;
    for (size_t i = 0; i < dash; ++i) digits = digits && rest[i] >= '0' && rest[i] <= '9';
    if (!digits) continue;
    pid = std::stol(rest.substr(0, dash));
    if (pid <= 0 || pid == long(::getpid()) || (::kill(pid_t(pid), 0) == 0 || errno != ESRCH)) continue;
    std::error_code e2;
    if (it->is_regular_file(e2) && fs::remove(it->path(), e2)) ++removed;
  }
  return removed;
}

// A pair counts as done when every output this run would write exists as a non-empty regular file:
// each output appears only by a rename of a completely written (and fsync'ed) temporary, so one that
// exists is complete; a run killed between the renames of a pair leaves only some, and the pair is
// run again.
bool outputs_complete(const Options& o, const std::string& stem) {
  for (const auto& n : output_names(o, stem)) {
    std::error_code ec;
    const fs::path p = o.out_dir / n;
    if (!fs::is_regular_file(p, ec) || fs::file_size(p, ec) == 0 || ec) return false;
  }
  return true;
}

int dir_mode(const Options& o, const std::string& weights) {
  const Args& a = o.args;
  const auto lefts = list_images(a.left_dir, "--left-dir");
  const auto rights = list_images(a.right_dir, "--right-dir");
  if (lefts.empty()) throw InputError("--left-dir " + a.left_dir + ": no image files");
  const std::set<std::string> right_set(rights.begin(), rights.end()), left_set(lefts.begin(), lefts.end());

  Progress progress(lefts.size(), a.quiet);
  for (const auto& r : rights)
    if (!left_set.count(r) && !a.quiet)
      progress.error("warning: " + (fs::path(a.right_dir) / r).string() + " has no partner in " + a.left_dir + "; ignored");

  // The jobs, in name order: a pair to run, one to skip, or one that fails before it runs (no partner;
  // a stem seen twice, as a.png and a.jpg, would overwrite outputs).
  struct Job {
    Pair pair;
    std::string error;  // fails with this message (exit 2 class) without running
    bool skip = false;  // --skip-existing and its outputs are complete
  };
  std::vector<Job> jobs;
  std::map<std::string, std::string> stems;
  std::set<std::string> outputs;
  for (const auto& l : lefts) {
    Job j;
    const std::string lp = (fs::path(a.left_dir) / l).string();
    const std::string stem = fs::path(l).stem().string();
    if (!right_set.count(l)) {
      j.error = lp + ": no partner " + (fs::path(a.right_dir) / l).string();
    } else if (auto it = stems.find(stem); it != stems.end()) {
      j.error = lp + ": its outputs " + stem + "_* would overwrite those of " + it->second + "; rename one";
    } else {
      stems[stem] = lp;
      j.pair = {stem, lp, (fs::path(a.right_dir) / l).string()};
      for (const auto& n : output_names(o, stem)) outputs.insert(n);
    }
    jobs.push_back(std::move(j));
  }
  const size_t stale = remove_stale_temporaries(o.out_dir, outputs);
  if (stale && !a.quiet)
    progress.error("note: removed " + std::to_string(stale) + " temporary file(s) of an earlier, interrupted run in " +
                   o.out_dir.string());
  std::vector<size_t> to_run;  // indices of the jobs that run, for the loader
  for (size_t k = 0; k < jobs.size(); ++k) {
    if (!jobs[k].error.empty()) continue;
    if (a.skip_existing && outputs_complete(o, jobs[k].pair.stem))
      jobs[k].skip = true;
    else
      to_run.push_back(k);
  }

  std::unique_ptr<Model> model;
  std::vector<double> pair_ms, net_ms;
  size_t processed = 0, skipped = 0, failed = 0, not_run = 0;
  bool stop = false;
  auto fail = [&](const std::string& msg) {
    progress.error(msg);
    ++failed;
    stop = a.fail_fast;
  };
  // Host I/O overlapped with the device: the next pair to run is read and decoded on a second thread
  // while the current one runs (its errors surface, per pair, from get()).
  auto start_load = [&](size_t r) {
    const Pair* p = &jobs[to_run[r]].pair;
    return std::async(std::launch::async, [p] { return load_pair(*p); });
  };
  std::future<Loaded> cur;
  size_t next_run = 0;  // position in to_run of the job `cur` loads
  if (!to_run.empty()) cur = start_load(0);
  for (size_t k = 0; k < jobs.size(); ++k) {
    const Job& j = jobs[k];
    if (stop) {
      ++not_run;
      continue;
    }
    if (!j.error.empty()) {
      fail(j.error);
      continue;
    }
    const std::string name = fs::path(j.pair.left).filename().string();
    if (j.skip) {
      ++skipped;
      progress.skipped(k + 1, name);
      continue;
    }
    const Pair& p = j.pair;
    const auto t0 = std::chrono::steady_clock::now();
    std::future<Loaded> next;
    if (next_run + 1 < to_run.size()) next = start_load(next_run + 1);
    ++next_run;
    // The model is made before the first pair runs; its errors (weights, device) end the run.
    if (!model) model = std::make_unique<Model>(model_options(a, weights));
    try {
      const Loaded im = cur.get();
      const double ms = process_pair(*model, o, p, im, nullptr);
      const double total = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
      pair_ms.push_back(total);
      net_ms.push_back(ms);
      ++processed;
      progress.done(k + 1, name, total);
    } catch (const InputError& e) {
      fail(one_line(e.what()));
    } catch (const BuildError& e) {
      fail(cli::first_line(e.what()));
    } catch (const std::bad_alloc&) {
      fail(p.label() + ": out of host memory");
    } catch (const std::exception& e) {
      fail(p.label() + ": " + one_line(e.what()));
    }
    cur = std::move(next);
  }
  if (stop && cur.valid()) cur.wait();  // the loader thread of a pair that will not run
  progress.finish();
  if (!a.quiet) {
    std::printf("%zu pairs: %zu processed, %zu skipped, %zu failed", jobs.size(), processed, skipped, failed);
    if (not_run) std::printf(", %zu not run (--fail-fast)", not_run);
    std::printf("; per pair: mean %.1f ms, median %.1f ms (network mean %.1f ms, median %.1f ms)\n", cli::mean(pair_ms),
                median(pair_ms), cli::mean(net_ms), median(net_ms));
    if (!pair_ms.empty()) std::printf("outputs in %s\n", o.out_dir.string().c_str());
  }
  return failed ? 3 : 0;
}

}  // namespace dvanet::cl_app
