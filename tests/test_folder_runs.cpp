// dvanet_cl folder runs that are interrupted and resumed (issue 19): kill -9 in the middle of a run
// leaves only complete outputs, --skip-existing then runs exactly the pairs that are not done and
// ends with the outputs of an uninterrupted run; stale temporaries of the killed run are removed;
// --fail-fast and the processed / skipped / failed summary. dvanet_cl runs as a child process.
#include <signal.h>
#include <sys/stat.h>

#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>

#include <chrono>
#include <filesystem>
#include <set>
#include <thread>

#include "io/pfm.hpp"
#include "test_util.hpp"

#ifndef DVANET_CLI_PATH
#error "DVANET_CLI_PATH must name the built dvanet_cl (tests/CMakeLists.txt sets it)"
#endif

namespace fs = std::filesystem;

namespace {

const char* kSuffixes[] = {"_disp.pfm", "_disp.png", "_depthnorm.pfm", "_disp_color.png"};

// `n` pairs p00.png .. of w x h textured images (right = left shifted by 3 + k px) in L/ and R/.
void make_pairs(const dvt::TempDir& d, int n, int w, int h) {
  fs::create_directories(d / "L");
  fs::create_directories(d / "R");
  for (int k = 0; k < n; ++k) {
    char name[16];
    std::snprintf(name, sizeof name, "p%02d.png", k);
    const auto l = dvt::textured(w, h, 0, unsigned(k)), r = dvt::textured(w, h, 3 + k % 5, unsigned(k));
    REQUIRE(cv::imwrite(d / ("L/" + std::string(name)), cv::Mat(h, w, CV_8UC3, const_cast<uint8_t*>(l.data.data()))));
    REQUIRE(cv::imwrite(d / ("R/" + std::string(name)), cv::Mat(h, w, CV_8UC3, const_cast<uint8_t*>(r.data.data()))));
  }
}

std::vector<std::string> cli(const dvt::TempDir& d, const std::string& out, std::vector<std::string> more = {}) {
  std::vector<std::string> a = {DVANET_CLI_PATH, "-d", dvt::test_device_arg(), "--maxdisp", "64", "--left-dir", d / "L",
                                "--right-dir", d / "R", "-o", d / out};
  a.insert(a.end(), more.begin(), more.end());
  return a;
}

int run(const std::vector<std::string>& argv, const std::string& log) { return dvt::wait_exit(dvt::spawn(argv, log)); }

// Every output of pair `stem` present?
bool pair_done(const fs::path& dir, const std::string& stem) {
  for (const char* s : kSuffixes)
    if (!fs::exists(dir / (stem + s))) return false;
  return true;
}

// Every visible file in `dir` decodes with the pair's size (a half-written file would not).
void check_readable(const fs::path& dir, int w, int h) {
  for (const auto& e : fs::directory_iterator(dir)) {
    const std::string n = e.path().filename().string();
    if (n[0] == '.') continue;
    CAPTURE(n);
    if (e.path().extension() == ".pfm") {
      const auto p = dvanet::io::read_pfm(e.path().string());
      CHECK((p.width == w && p.height == h));
    } else {
      const cv::Mat m = cv::imread(e.path().string(), cv::IMREAD_UNCHANGED);
      CHECK((m.cols == w && m.rows == h));
    }
  }
}

std::set<std::string> hidden_files(const fs::path& dir) {
  std::set<std::string> s;
  for (const auto& e : fs::directory_iterator(dir))
    if (e.path().filename().string()[0] == '.') s.insert(e.path().filename().string());
  return s;
}

}  // namespace

TEST_CASE("folder run killed with SIGKILL mid-run, resumed with --skip-existing: only the rest runs, outputs equal a clean run's") {
  constexpr int kPairs = 10, W = 96, H = 64;
  dvt::TempDir d("dvanet_folder_kill");
  make_pairs(d, kPairs, W, H);
  REQUIRE(run(cli(d, "clean", {"-q"}), d / "clean.log") == 0);

  // The run to kill: as soon as the first pair's outputs are all there.
  const pid_t pid = dvt::spawn(cli(d, "run"), d / "killed.log");
  const auto t0 = std::chrono::steady_clock::now();
  bool first = false;
  while (!first && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(300)) {
    first = pair_done(d / "run", "p00");
    if (!first) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  ::kill(pid, SIGKILL);
  CHECK(dvt::wait_exit(pid) == 128 + SIGKILL);
  REQUIRE_MESSAGE(first, "the killed run wrote no outputs in 300 s: " << dvt::slurp(d / "killed.log"));
  check_readable(d / "run", W, H);
  std::vector<std::string> done;
  std::map<std::string, ino_t> inodes;
  for (int k = 0; k < kPairs; ++k) {
    char stem[8];
    std::snprintf(stem, sizeof stem, "p%02d", k);
    if (!pair_done(d / "run", stem)) continue;
    done.push_back(stem);
    for (const char* s : kSuffixes) inodes[stem + std::string(s)] = 0;
  }
  MESSAGE(done.size() << " of " << kPairs << " pairs complete when killed");
  REQUIRE_MESSAGE(done.size() < size_t(kPairs), "the run finished before the kill; the test needs more pairs");
  // Inode numbers of the complete pairs' files: a skipped pair's files are not rewritten (a rewrite
  // renames a new file into place, with a new inode).
  for (auto& [name, ino] : inodes) {
    struct stat st{};
    REQUIRE(::stat((d / ("run/" + name)).c_str(), &st) == 0);
    ino = st.st_ino;
  }
  // Stale temporaries as a killed run leaves them (a dead pid), and one that is not ours.
  dvt::write_file(d / "run/.p00_disp.pfm.tmp-999999999-0", "partial");
  dvt::write_file(d / "run/.p09_disp_color.png.tmp-999999999-7", "partial");
  dvt::write_file(d / "run/.notes.txt.tmp-999999999-0", "someone else's");

  const std::string log = d / "resume.log";
  REQUIRE(run(cli(d, "run", {"--skip-existing"}), log) == 0);
  const std::string out = dvt::slurp(log);
  INFO("resume output: " << out);
  const std::string want = std::to_string(kPairs) + " pairs: " + std::to_string(kPairs - done.size()) + " processed, " +
                           std::to_string(done.size()) + " skipped, 0 failed";
  CHECK(out.find(want) != std::string::npos);
  CHECK(out.find("removed") != std::string::npos);
  for (const auto& s : done) CHECK(out.find(s + ".png: skipped") != std::string::npos);
  for (const auto& [name, ino] : inodes) {
    struct stat st{};
    REQUIRE(::stat((d / ("run/" + name)).c_str(), &st) == 0);
    CHECK_MESSAGE(st.st_ino == ino, name << " was rewritten although its pair was complete");
  }
  CHECK(hidden_files(d / "run") == std::set<std::string>{".notes.txt.tmp-999999999-0"});
  // Bit-identical to the uninterrupted run (the network is deterministic), file for file.
  std::set<std::string> clean_names, run_names;
  for (const auto& e : fs::directory_iterator(d / "clean")) clean_names.insert(e.path().filename().string());
  for (const auto& e : fs::directory_iterator(d / "run"))
    if (e.path().filename().string()[0] != '.') run_names.insert(e.path().filename().string());
  CHECK(run_names == clean_names);
  CHECK(clean_names.size() == size_t(kPairs) * 4);
  for (const auto& n : clean_names) {
    CAPTURE(n);
    CHECK(dvt::slurp(d / ("run/" + n)) == dvt::slurp(d / ("clean/" + n)));
  }
}

TEST_CASE("folder run: a failing pair, the summary, --fail-fast, --skip-existing of a finished run, exit codes") {
  dvt::TempDir d("dvanet_folder_fail");
  make_pairs(d, 3, 64, 64);
  dvt::write_file(d / "L/p01.png", "not a PNG");  // p01 fails to decode
  auto outputs_of = [&](const std::string& dir, const std::string& stem) { return pair_done(d / dir, stem); };

  // Default: go on after the failure, exit 3, the summary counts it.
  REQUIRE(run(cli(d, "all"), d / "all.log") == 3);
  std::string out = dvt::slurp(d / "all.log");
  INFO("output: " << out);
  CHECK(out.find("p01.png") != std::string::npos);
  CHECK(out.find("3 pairs: 2 processed, 0 skipped, 1 failed;") != std::string::npos);
  CHECK(outputs_of("all", "p00"));
  CHECK(outputs_of("all", "p02"));
  CHECK_FALSE(fs::exists(d / "all/p01_disp.pfm"));

  // --fail-fast: stops at p01; p02 is not run.
  REQUIRE(run(cli(d, "ff", {"--fail-fast"}), d / "ff.log") == 3);
  out = dvt::slurp(d / "ff.log");
  CHECK(out.find("3 pairs: 1 processed, 0 skipped, 1 failed, 1 not run (--fail-fast)") != std::string::npos);
  CHECK(outputs_of("ff", "p00"));
  CHECK_FALSE(fs::exists(d / "ff/p02_disp.pfm"));

  // --skip-existing over the first run: nothing left to run but the failing pair.
  REQUIRE(run(cli(d, "all", {"--skip-existing"}), d / "again.log") == 3);
  out = dvt::slurp(d / "again.log");
  CHECK(out.find("3 pairs: 0 processed, 2 skipped, 1 failed;") != std::string::npos);
  // A pair with only some of its outputs (killed between two renames) is not done: it runs again.
  fs::remove(d / "all/p02_disp_color.png");
  REQUIRE(run(cli(d, "all", {"--skip-existing"}), d / "partial.log") == 3);
  out = dvt::slurp(d / "partial.log");
  CHECK(out.find("3 pairs: 1 processed, 1 skipped, 1 failed;") != std::string::npos);
  CHECK(outputs_of("all", "p02"));
  // With the broken file repaired, all pairs succeed: exit 0.
  fs::copy_file(d / "L/p00.png", d / "L/p01.png", fs::copy_options::overwrite_existing);
  CHECK(run(cli(d, "all", {"--skip-existing", "-q"}), d / "fixed.log") == 0);
  CHECK(outputs_of("all", "p01"));

  // The options belong to folder mode.
  const std::string l = d / "L/p00.png", r = d / "R/p00.png";
  CHECK(run({DVANET_CLI_PATH, "--skip-existing", l, r}, d / "usage.log") == 2);
  CHECK(dvt::slurp(d / "usage.log").find("--skip-existing is for folder runs") != std::string::npos);
}

TEST_CASE("folder soak: 45 pairs of three alternating sizes in one run, each output equal to the first of its size") {
  constexpr int kPairs = 45;
  const int sizes[3][2] = {{64, 64}, {96, 64}, {64, 128}};
  dvt::TempDir d("dvanet_folder_soak");
  fs::create_directories(d / "L");
  fs::create_directories(d / "R");
  for (int k = 0; k < kPairs; ++k) {
    const int w = sizes[k % 3][0], h = sizes[k % 3][1];
    const auto l = dvt::textured(w, h, 0, unsigned(k % 3)), r = dvt::textured(w, h, 4, unsigned(k % 3));
    char name[16];
    std::snprintf(name, sizeof name, "s%02d.png", k);
    REQUIRE(cv::imwrite(d / ("L/" + std::string(name)), cv::Mat(h, w, CV_8UC3, const_cast<uint8_t*>(l.data.data()))));
    REQUIRE(cv::imwrite(d / ("R/" + std::string(name)), cv::Mat(h, w, CV_8UC3, const_cast<uint8_t*>(r.data.data()))));
  }
  REQUIRE(run(cli(d, "out"), d / "soak.log") == 0);
  const std::string out = dvt::slurp(d / "soak.log");
  CHECK(out.find(std::to_string(kPairs) + " pairs: " + std::to_string(kPairs) + " processed, 0 skipped, 0 failed") !=
        std::string::npos);
  size_t differing = 0;
  for (int k = 3; k < kPairs; ++k)
    for (const char* s : kSuffixes) {
      char a[32], b[32];
      std::snprintf(a, sizeof a, "out/s%02d%s", k, s);
      std::snprintf(b, sizeof b, "out/s%02d%s", k % 3, s);
      if (dvt::slurp(d / a).empty() || dvt::slurp(d / a) != dvt::slurp(d / b)) ++differing;
    }
  CHECK(differing == 0);
  CHECK(hidden_files(d / "out").empty());
}

// --skip-existing decides "done" by the outputs this run would write, which the options extend
// (--confidence, calibration, --ply, --rectify): a pair that lacks any one of them must run again,
// or a resumed run would leave it without that file. Each option's files are removed from one pair
// in turn; the rerun must process exactly that pair and bring the file back.
TEST_CASE("folder run --skip-existing with the options that add outputs: a pair missing any one of them runs again") {
  constexpr int W = 64, H = 64;
  dvt::TempDir d("dvanet_folder_skip_opts");
  make_pairs(d, 2, W, H);
  // A Middlebury calib.txt (focal 80 px, baseline 0.3 m) and an OpenCV stereo calibration of the
  // same rig (identity rotation, the right camera 0.3 m to the right).
  dvt::write_file(d / "calib.txt", "cam0=[80 0 32; 0 80 32; 0 0 1]\ncam1=[80 0 32; 0 80 32; 0 0 1]\ndoffs=0\nbaseline=0.3\n");
  {
    cv::FileStorage f(d / "stereo.yml", cv::FileStorage::WRITE);
    REQUIRE(f.isOpened());
    const cv::Mat K = (cv::Mat_<double>(3, 3) << 80, 0, 32, 0, 80, 32, 0, 0, 1), D = cv::Mat::zeros(1, 5, CV_64F);
    f << "K1" << K << "D1" << D << "K2" << K << "D2" << D << "R" << cv::Mat::eye(3, 3, CV_64F)
      << "T" << (cv::Mat_<double>(3, 1) << -0.3, 0, 0);
  }
  struct Config {
    const char* dir;
    std::vector<std::string> options;
    std::vector<std::string> added;  // the files (suffixes) the options add to the four of kSuffixes
  };
  const Config configs[] = {
      {"calib", {"--calib", d / "calib.txt", "--ply", "--confidence"}, {"_depth.pfm", ".ply", "_conf.pfm", "_conf.png"}},
      {"rect", {"--rectify", d / "stereo.yml", "--ply", "--confidence"},
       {"_depth.pfm", ".ply", "_conf.pfm", "_conf.png", "_rect_left.png", "_rect_right.png"}},
  };
  for (const auto& c : configs) {
    CAPTURE(c.dir);
    REQUIRE(run(cli(d, c.dir, c.options), d / (std::string(c.dir) + ".log")) == 0);
    std::set<std::string> want;
    for (const char* stem : {"p00", "p01"}) {
      for (const char* s : kSuffixes) want.insert(stem + std::string(s));
      for (const auto& s : c.added) want.insert(stem + s);
    }
    std::set<std::string> got;
    for (const auto& e : fs::directory_iterator(d / c.dir)) got.insert(e.path().filename().string());
    REQUIRE(got == want);  // the options' files are there, so their absence below is the test
    // Nothing missing: both pairs skipped.
    std::vector<std::string> opts = c.options;
    opts.push_back("--skip-existing");
    REQUIRE(run(cli(d, c.dir, opts), d / "again.log") == 0);
    CHECK(dvt::slurp(d / "again.log").find("2 pairs: 0 processed, 2 skipped, 0 failed") != std::string::npos);
    for (const auto& s : c.added) {
      CAPTURE(s);
      const std::string gone = d / (std::string(c.dir) + "/p01" + s);
      const std::string bytes = dvt::slurp(gone);
      REQUIRE(!bytes.empty());
      fs::remove(gone);
      const std::string log = d / "resume.log";
      fs::remove(log);
      REQUIRE(run(cli(d, c.dir, opts), log) == 0);
      const std::string out = dvt::slurp(log);
      INFO("resume output: " << out);
      CHECK(out.find("2 pairs: 1 processed, 1 skipped, 0 failed") != std::string::npos);
      CHECK(out.find("p00.png: skipped") != std::string::npos);
      CHECK(dvt::slurp(gone) == bytes);  // written again, the same (the network is deterministic)
    }
  }
}

// A folder run removes the temporaries (.NAME.tmp-PID-N) of its outputs that a killed run left, but
// only those of a process that no longer exists: a run still writing into the same folder (here
// played by a live `sleep`, and by this test process) keeps its files.
TEST_CASE("folder run: a live process's temporaries are kept, only a dead process's are removed") {
  dvt::TempDir d("dvanet_folder_live");
  make_pairs(d, 1, 64, 64);
  fs::create_directories(d / "run");
  const pid_t dead = dvt::spawn({"/bin/true"}, d / "true.log");
  REQUIRE(dvt::wait_exit(dead) == 0);  // reaped: its PID names no process now
  REQUIRE(::kill(dead, 0) != 0);
  const pid_t live = dvt::spawn({"/bin/sleep", "600"}, d / "sleep.log");  // ended below, whatever the run does
  const std::string live_tmp = ".p00_disp.pfm.tmp-" + std::to_string(live) + "-0",
                    self_tmp = ".p00_disp_color.png.tmp-" + std::to_string(::getpid()) + "-3",
                    dead_tmp = ".p00_disp.png.tmp-" + std::to_string(dead) + "-1";
  dvt::write_file(d / ("run/" + live_tmp), "being written by a live run");
  dvt::write_file(d / ("run/" + self_tmp), "being written by this test");
  dvt::write_file(d / ("run/" + dead_tmp), "left by a killed run");
  const int rc = run(cli(d, "run"), d / "run.log");
  ::kill(live, SIGKILL);
  dvt::wait_exit(live);
  const std::string out = dvt::slurp(d / "run.log");
  INFO("output: " << out);
  REQUIRE(rc == 0);
  CHECK(out.find("removed 1 temporary file(s)") != std::string::npos);
  CHECK(hidden_files(d / "run") == std::set<std::string>{live_tmp, self_tmp});
  CHECK(dvt::slurp(d / ("run/" + live_tmp)) == "being written by a live run");
  CHECK(dvt::slurp(d / ("run/" + self_tmp)) == "being written by this test");
  CHECK(pair_done(d / "run", "p00"));
}
