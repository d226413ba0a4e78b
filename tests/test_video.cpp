// dvanet_cl --video / --video-left --video-right, run as a separate process on short videos the
// test writes itself (MJPG .avi, which OpenCV can always write): six frames of a textured pair at a
// known disparity that changes from frame to frame. The --frames PFMs must equal what the CLI gives
// on the same decoded frames as images (the test decodes them with VideoCapture), the colour video
// must open with one frame per processed frame, --every 2 halves the count, a run failing half-way
// leaves no video, and every malformed input is refused with one line naming the file.
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>
#include <chrono>
#include <csignal>
#include <thread>

#include "dvanet/rectify.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"
#include "runtime/context.hpp"
#include "test_util.hpp"

#ifndef DVANET_CLI_PATH
#error "DVANET_CLI_PATH must name the built dvanet_cl (tests/CMakeLists.txt sets it)"
#endif

using namespace dvanet;
namespace fs = std::filesystem;

namespace {

constexpr int kW = 128, kH = 96, kFrames = 6;
int disparity_of(int k) { return 8 + 3 * k; }  // frame k shows the pattern at this disparity

std::string bundled() { return std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.safetensors"; }

// Smooth value noise (cells of 2.5 and 6 px, one lattice per colour and frame): an aperiodic
// texture that survives JPEG compression. view(w, h, d, salt) is the right view of
// view(w, h, 0, salt) at disparity d (pixel x shows the texture at x + d).
double lattice(int i, int j, unsigned salt) {
  unsigned h = unsigned(i) * 73856093u ^ unsigned(j) * 19349663u ^ (salt + 1) * 83492791u;
  h = (h ^ (h >> 13)) * 1274126177u;
  return double((h ^ (h >> 16)) & 1023u) / 1023.0;
}
double value_noise(double x, double y, unsigned salt) {
  const double fx = std::floor(x), fy = std::floor(y), tx = x - fx, ty = y - fy;
  const double sx = tx * tx * (3 - 2 * tx), sy = ty * ty * (3 - 2 * ty);
  const int i = int(fx), j = int(fy);
  const double a = lattice(i, j, salt), b = lattice(i + 1, j, salt), c = lattice(i, j + 1, salt), d = lattice(i + 1, j + 1, salt);
  return (a + (b - a) * sx) * (1 - sy) + (c + (d - c) * sx) * sy;
}
ImageRGB8 view(int w, int h, int d, unsigned salt) {
  ImageRGB8 im{w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int c = 0; c < 3; ++c) {
        const unsigned s = salt * 8 + unsigned(c);
        const double v = 0.6 * value_noise((x + d) / 2.5, y / 2.5, s) + 0.4 * value_noise((x + d) / 6.0, y / 6.0, s + 4);
        im.data[(size_t(y) * w + x) * 3 + c] = uint8_t(std::lround(255.0 * v));
      }
  return im;
}

cv::Mat bgr_of(const ImageRGB8& im) {
  cv::Mat bgr;
  cv::cvtColor(cv::Mat(im.height, im.width, CV_8UC3, const_cast<uint8_t*>(im.data.data())), bgr, cv::COLOR_RGB2BGR);
  return bgr;
}

// Writes `n` frames of views w x h; side by side into `sbs`, or into `left` and `right`.
void write_videos(const std::string& sbs, const std::string& left, const std::string& right, int n, int w = kW, int h = kH,
                  int right_w = 0) {
  const int fourcc = cv::VideoWriter::fourcc('M', 'J', 'P', 'G');
  cv::VideoWriter vs, vl, vr;
  if (!sbs.empty()) REQUIRE(vs.open(sbs, cv::CAP_FFMPEG, fourcc, 10.0, cv::Size(2 * w, h)));
  if (!left.empty()) REQUIRE(vl.open(left, cv::CAP_FFMPEG, fourcc, 10.0, cv::Size(w, h)));
  if (!right.empty()) REQUIRE(vr.open(right, cv::CAP_FFMPEG, fourcc, 10.0, cv::Size(right_w ? right_w : w, h)));
  for (int k = 0; k < n; ++k) {
    const cv::Mat l = bgr_of(view(w, h, 0, unsigned(k))), r = bgr_of(view(right_w ? right_w : w, h, disparity_of(k), unsigned(k)));
    if (!sbs.empty()) {
      cv::Mat both;
      cv::hconcat(l, r, both);
      vs.write(both);
    }
    if (!left.empty()) vl.write(l);
    if (!right.empty()) vr.write(r);
  }
}

// STEM_NNNNNN_WHAT.pfm, the name of a --frames file
std::string frame_pfm_name(const std::string& stem, int k, const char* what) {
  char b[80];
  std::snprintf(b, sizeof b, "%s_%06d_%s.pfm", stem.c_str(), k, what);
  return b;
}

// A raw MJPEG stream (JPEG frames back to back, FFmpeg's "mjpeg" format): a video whose container
// states no frame count (VideoCapture reports none) and whose frames may have any size, odd widths
// included (OpenCV's writers round the width down to even).
void write_mjpeg(const std::string& path, const std::vector<cv::Mat>& frames) {
  std::vector<uint8_t> all, one;
  for (const auto& f : frames) {
    REQUIRE(cv::imencode(".jpg", f, one, {cv::IMWRITE_JPEG_QUALITY, 95}));
    all.insert(all.end(), one.begin(), one.end());
  }
  dvt::write_bytes(path, all);
}

// Depth PFMs of --frames against f*b/(d + doffs) of the same frame's disparity PFM, 1e-5 relative.
void check_frame_depth(const std::string& out, const std::string& stem, int k, double fb, double doffs) {
  const auto d = io::read_pfm(out + "/" + frame_pfm_name(stem, k, "disp")).data;
  const auto z = io::read_pfm(out + "/" + frame_pfm_name(stem, k, "depth")).data;
  REQUIRE(z.size() == d.size());
  size_t bad = 0;
  for (size_t i = 0; i < d.size(); ++i) {
    const double want = d[i] + doffs > 0 ? fb / (d[i] + doffs) : INFINITY;
    if (!(std::isinf(want) ? std::isinf(z[i]) : std::fabs(z[i] - want) <= 1e-5 * want)) ++bad;
  }
  CAPTURE(k);
  CHECK(bad == 0);
}

std::string frame_pfm(const std::string& stem, int k) { return frame_pfm_name(stem, k, "disp"); }

// Frames and size of a video as VideoCapture decodes it.
struct VideoInfo {
  int frames = 0, w = 0, h = 0;
  double fps = 0;  // as the container states it
  std::vector<cv::Mat> images;
};
VideoInfo read_video(const std::string& path) {
  VideoInfo v;
  cv::VideoCapture cap(path, cv::CAP_FFMPEG);
  REQUIRE_MESSAGE(cap.isOpened(), path);
  v.fps = cap.get(cv::CAP_PROP_FPS);
  cv::Mat m;
  while (cap.read(m) && !m.empty()) {
    ++v.frames;
    v.w = m.cols;
    v.h = m.rows;
    v.images.push_back(m.clone());
  }
  return v;
}

double median_interior(const std::vector<float>& d) {
  std::vector<float> v;
  for (int y = 8; y < kH - 8; ++y)
    for (int x = 40; x < kW - 8; ++x) v.push_back(d[size_t(y) * kW + x]);
  std::nth_element(v.begin(), v.begin() + long(v.size() / 2), v.end());
  return v[v.size() / 2];
}

struct Fixture {
  dvt::TempDir dir{"dvanet_video"};
  std::string sbs = dir / "sbs.avi", left = dir / "left.avi", right = dir / "right.avi";
  Fixture() { write_videos(sbs, left, right, kFrames); }
  std::vector<std::string> base(const std::string& out) const {
    return {"-w", bundled(), "-d", dvt::test_device_arg(), "--maxdisp", "64", "-o", out};
  }
  dvt::ProcessResult run(const std::string& out, const std::vector<std::string>& more, const std::string& env = "") const {
    std::vector<std::string> a = base(out);
    a.insert(a.end(), more.begin(), more.end());
    return dvt::run_process(DVANET_CLI_PATH, a, dir.path.string(), env);
  }
};

Fixture& fx() {
  static Fixture f;
  return f;
}

}  // namespace

TEST_CASE("dvanet_cl --video: the colour video, --frames PFMs equal to the CLI's run on the decoded frames, --every 2") {
  auto& f = fx();
  const std::string out = f.dir / "out";
  const auto r = f.run(out, {"--video", f.sbs, "--frames"});
  INFO("stdout: " << r.out);
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  CHECK(r.out.find("sbs.avi: 6 frames (every frame, 128x96, maxdisp 64)") != std::string::npos);
  CHECK(r.out.find("frames/s") != std::string::npos);
  CHECK(r.out.find("sbs_disp_color.mp4 (mp4v)") != std::string::npos);
  CHECK(r.err.find("[6/6] frame 5") != std::string::npos);  // the progress lines (stderr is no TTY)
  std::vector<std::string> want = {"sbs_disp_color.mp4"};
  for (int k = 0; k < kFrames; ++k) want.push_back(frame_pfm("sbs", k));
  std::sort(want.begin(), want.end());
  CHECK(dvt::files_in(out) == want);  // and no temporary left behind

  // The same frames, decoded here and written as PNG pairs, through the folder mode.
  fs::create_directories(f.dir / "L");
  fs::create_directories(f.dir / "R");
  const VideoInfo src = read_video(f.sbs);
  REQUIRE(src.frames == kFrames);
  for (int k = 0; k < kFrames; ++k) {
    cv::Mat rgb;
    cv::cvtColor(src.images[size_t(k)], rgb, cv::COLOR_BGR2RGB);
    ImageRGB8 pair{rgb.cols, rgb.rows, std::vector<uint8_t>(rgb.data, rgb.data + rgb.total() * 3)}, l, rr;
    io::split_side_by_side(pair, "frame", &l, &rr);
    char name[32];
    std::snprintf(name, sizeof name, "f%06d.png", k);
    dvt::write_bytes((f.dir.path / "L" / name).string(), io::encode_rgb_png(l));
    dvt::write_bytes((f.dir.path / "R" / name).string(), io::encode_rgb_png(rr));
  }
  const std::string out_img = f.dir / "out_img";
  const auto ri = f.run(out_img, {"-q", "--no-color", "--left-dir", f.dir / "L", "--right-dir", f.dir / "R"});
  INFO("stderr (images): " << ri.err);
  REQUIRE(ri.rc == 0);
  std::vector<std::vector<float>> disp;
  for (int k = 0; k < kFrames; ++k) {
    CAPTURE(k);
    char img_pfm[32];
    std::snprintf(img_pfm, sizeof img_pfm, "f%06d_disp.pfm", k);
    const std::string from_images = dvt::slurp(out_img + "/" + img_pfm);
    REQUIRE(from_images.size() == 15 + size_t(kW) * kH * 4);
    CHECK(dvt::slurp(out + "/" + frame_pfm("sbs", k)) == from_images);
    disp.push_back(io::read_pfm(out + "/" + frame_pfm("sbs", k)).data);
    // the known answer: the pattern's disparity (the bundled model, 2026-12-18: medians within
    // 0.58 px of it; MJPG artefacts and a model trained on other scenes)
    const double med = median_interior(disp.back());
    MESSAGE("frame " << k << ": median disparity " << med << " (pattern at " << disparity_of(k) << ")");
    CHECK(std::fabs(med - disparity_of(k)) < 1.2);
  }

  // The colour video: one frame per processed frame, the views' size, and frame k shows the colours
  // of frame k's disparity (turbo over [0, maxdisp]; mp4v is lossy: closest to its own frame).
  const VideoInfo v = read_video(out + "/sbs_disp_color.mp4");
  CHECK(v.frames == kFrames);
  CHECK(v.fps == doctest::Approx(10.0));  // the input's rate (write_videos: 10 frames/s)
  CHECK(v.w == kW);
  CHECK(v.h == kH);
  for (int k = 0; k < std::min(v.frames, kFrames); ++k) {
    std::vector<double> diff;
    for (int j = 0; j < kFrames; ++j) {
      cv::Mat g(kH, kW, CV_8UC1), c;
      for (int i = 0; i < kW * kH; ++i) g.data[i] = cv::saturate_cast<uint8_t>(disp[size_t(j)][size_t(i)] / 64.0 * 255.0);
      cv::applyColorMap(g, c, cv::COLORMAP_TURBO);
      cv::Mat d;
      cv::absdiff(c, v.images[size_t(k)], d);
      diff.push_back(cv::mean(d.reshape(1))[0]);
    }
    CAPTURE(k);
    CHECK(std::min_element(diff.begin(), diff.end()) - diff.begin() == k);
    CHECK(diff[size_t(k)] < 5.0);  // 2026-12-18: mean |difference| of the mp4v frame to its colours 1.7 to 2.4 levels
    MESSAGE("colour frame " << k << ": mean |diff| " << diff[size_t(k)]);
  }

  // --every 2: frames 0, 2, 4, the same PFMs
  const std::string out2 = f.dir / "out_every2";
  const auto r2 = f.run(out2, {"--video", f.sbs, "--frames", "--every", "2"});
  INFO("stderr (--every 2): " << r2.err);
  REQUIRE(r2.rc == 0);
  CHECK(r2.out.find("3 frames (--every 2, 128x96") != std::string::npos);
  CHECK(dvt::files_in(out2) == std::vector<std::string>{"sbs_000000_disp.pfm", "sbs_000002_disp.pfm", "sbs_000004_disp.pfm", "sbs_disp_color.mp4"});
  for (int k : {0, 2, 4}) CHECK(dvt::slurp(out2 + "/" + frame_pfm("sbs", k)) == dvt::slurp(out + "/" + frame_pfm("sbs", k)));
  const VideoInfo v2 = read_video(out2 + "/sbs_disp_color.mp4");
  CHECK(v2.frames == 3);
  CHECK(v2.fps == doctest::Approx(5.0));  // the input's 10 frames/s / N
}

TEST_CASE("dvanet_cl --video-left/--video-right: two videos, --no-color writes the PFMs only") {
  auto& f = fx();
  const std::string out = f.dir / "out_two";
  const auto r = f.run(out, {"--video-left", f.left, "--video-right", f.right, "--frames", "--no-color", "-q"});
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  CHECK(r.out.empty());
  std::vector<std::string> want;
  for (int k = 0; k < kFrames; ++k) want.push_back(frame_pfm("left", k));
  CHECK(dvt::files_in(out) == want);
  for (int k = 0; k < kFrames; ++k) {
    const double med = median_interior(io::read_pfm(out + "/" + frame_pfm("left", k)).data);
    CAPTURE(k);
    CHECK(std::fabs(med - disparity_of(k)) < 1.2);
  }
}

TEST_CASE("dvanet_cl --video --rectify --frames: per-frame depth from the rectified camera") {
  auto& f = fx();
  // a rig of two identical cameras 0.1 apart, the right one turned by 0.3 degrees about y
  StereoCalibration cal;
  cal.K1 = cal.K2 = {100, 0, 63.5, 0, 100, 47.5, 0, 0, 1};
  cal.D1 = cal.D2 = {0, 0, 0, 0, 0};
  cv::Matx33d R;
  cv::Rodrigues(cv::Vec3d(0, 0.005, 0), R);
  for (int i = 0; i < 9; ++i) cal.R[size_t(i)] = R.val[i];
  const cv::Vec3d T = -(R * cv::Vec3d(0.1, 0, 0));
  cal.T = {T[0], T[1], T[2]};
  const std::string yml = f.dir / "rig.yml";
  {
    cv::FileStorage fs(yml, cv::FileStorage::WRITE);
    fs << "K1" << cv::Mat(3, 3, CV_64F, cal.K1.data()) << "D1" << cv::Mat(cal.D1) << "K2" << cv::Mat(3, 3, CV_64F, cal.K2.data())
       << "D2" << cv::Mat(cal.D2) << "R" << cv::Mat(3, 3, CV_64F, cal.R.data()) << "T" << cv::Mat(3, 1, CV_64F, cal.T.data());
  }
  const Rectifier rect(cal, kW, kH);
  const std::string out = f.dir / "out_rect";
  const auto r = f.run(out, {"--video", f.sbs, "--rectify", yml, "--frames", "--every", "3", "--no-color"});
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  CHECK(dvt::files_in(out) == std::vector<std::string>{"sbs_000000_depth.pfm", "sbs_000000_disp.pfm", "sbs_000003_depth.pfm", "sbs_000003_disp.pfm"});
  for (int k : {0, 3}) {
    const auto d = io::read_pfm(out + "/" + frame_pfm("sbs", k)).data;
    check_frame_depth(out, "sbs", k, rect.focal() * rect.baseline(), 0.0);
    CAPTURE(k);
    // (the frames are a shifted pattern, not a rendered scene: the small turn the calibration
    // claims moves the rectified disparity by about 0.5 px, inside this bar)
    CHECK(std::fabs(median_interior(d) - disparity_of(k)) < 1.2);
  }
}

TEST_CASE("dvanet_cl --video: a run failing half-way leaves no video under its final name (nor a temporary)") {
  auto& f = fx();
  // check() calls of a Model's construction and of one run at this size (the programs cached)
  const ModelOptions mo{dvt::test_device_index(), bundled(), 64, false};
  const ImageRGB8 l = dvt::textured(kW, kH, 0), r = dvt::textured(kW, kH, 8);
  Model(mo).run(l, r);
  const long c0 = rt::checked_calls();
  Model m(mo);
  const long c1 = rt::checked_calls();
  m.run(l, r);
  const long per_run = rt::checked_calls() - c1;
  const long n = (c1 - c0) + per_run * 2 + per_run / 2;  // inside the third frame
  const std::string out = f.dir / "out_fail";
  const auto res = f.run(out, {"--video", f.sbs, "--frames"}, "DVANET_FAULT_INJECT=" + std::to_string(n) + ":CL_OUT_OF_RESOURCES");
  INFO("stderr: " << res.err);
  CHECK(res.rc == 3);
  CHECK(res.err.find("CL_OUT_OF_RESOURCES") != std::string::npos);
  // the two frames done have their PFMs; no video, no temporary
  CHECK(dvt::files_in(out) == std::vector<std::string>{"sbs_000000_disp.pfm", "sbs_000001_disp.pfm"});
}

TEST_CASE("dvanet_cl --video: a run killed with SIGKILL leaves no video under its final name") {
  auto& f = fx();
  const std::string out = f.dir / "out_killed";
  std::vector<std::string> argv = {DVANET_CLI_PATH};
  for (const auto& a : f.base(out)) argv.push_back(a);
  for (const char* a : {"--video", "", "--frames"}) argv.push_back(a);
  argv[argv.size() - 2] = f.sbs;
  const std::string log = f.dir / "killed.log";
  const pid_t pid = dvt::spawn(argv, log);
  // killed as soon as the first frame's PFM is there (the video is open by then: it is opened
  // before the first frame's files are written)
  const std::string first = out + "/" + frame_pfm("sbs", 0);
  const auto t0 = std::chrono::steady_clock::now();
  bool seen = false;
  while (!seen && std::chrono::steady_clock::now() - t0 < std::chrono::seconds(300)) {
    seen = fs::exists(first);
    if (!seen) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  ::kill(pid, SIGKILL);
  CHECK(dvt::wait_exit(pid) == 128 + SIGKILL);
  INFO("log: " << dvt::slurp(log));
  REQUIRE_MESSAGE(seen, "the run wrote no frame in 300 s");
  const auto files = dvt::files_in(out);
  REQUIRE_MESSAGE(!fs::exists(out + "/" + frame_pfm("sbs", kFrames - 1)), "the run finished before the kill");
  CHECK(std::find(files.begin(), files.end(), "sbs_disp_color.mp4") == files.end());
  CHECK(std::find(files.begin(), files.end(), "sbs_disp_color.avi") == files.end());
  for (const auto& n : files)  // the PFMs written, each complete
    if (n.size() > 4 && n.substr(n.size() - 4) == ".pfm") CHECK(io::read_pfm(out + "/" + n).data.size() == size_t(kW) * kH);
}

TEST_CASE("dvanet_cl --video-left/--video-right: a right video ending early (no frame count) stops the run with a warning, keeping what it wrote") {
  auto& f = fx();
  // the right views of frames 0..3 as a raw MJPEG stream, which states no frame count
  std::vector<cv::Mat> right;
  for (int k = 0; k < 4; ++k) right.push_back(bgr_of(view(kW, kH, disparity_of(k), unsigned(k))));
  const std::string r4 = f.dir / "right4.mjpeg";
  write_mjpeg(r4, right);
  const std::string out = f.dir / "out_early";
  // --every 2: frames 0 and 2 run; frame 4 is not in the right video
  const auto r = f.run(out, {"--video-left", f.left, "--video-right", r4, "--frames", "--every", "2"});
  INFO("stdout: " << r.out);
  INFO("stderr: " << r.err);
  CHECK(r.rc == 0);
  CHECK(r.err.find("warning: " + r4 + " ended at frame 4, before " + f.left + "; stopped there") != std::string::npos);
  CHECK(dvt::files_in(out) == std::vector<std::string>{"left_000000_disp.pfm", "left_000002_disp.pfm", "left_disp_color.mp4"});
  CHECK(read_video(out + "/left_disp_color.mp4").frames == 2);
  for (int k : {0, 2}) {
    CAPTURE(k);
    CHECK(std::fabs(median_interior(io::read_pfm(out + "/" + frame_pfm("left", k)).data) - disparity_of(k)) < 1.2);
  }
}

TEST_CASE("dvanet_cl --video: where MP4 cannot be written, MJPG .avi; per-frame depth from --focal/--baseline/--doffs") {
  auto& f = fx();
  const std::string out = f.dir / "out_avi";
  fs::create_directories(out);
  // The MP4 writer's temporary, .STEM_disp_color.tmp-PID.mp4, is taken by a directory before the
  // run starts: a shell makes it for its own PID ($$) and execs dvanet_cl, which keeps that PID.
  std::vector<std::string> args = {"-c", "mkdir \"$0/.sbs_disp_color.tmp-$$.mp4\" && exec \"$@\"", out, DVANET_CLI_PATH};
  for (const auto& a : f.base(out)) args.push_back(a);
  for (const std::string& a : std::vector<std::string>{"--video", f.sbs, "--frames", "--every", "3", "--focal", "100", "--baseline", "0.1", "--doffs", "0.5"})
    args.push_back(a);
  const auto r = dvt::run_process("/bin/sh", args, f.dir.path.string());
  INFO("stdout: " << r.out);
  INFO("stderr: " << r.err);
  REQUIRE(r.rc == 0);
  CHECK(r.out.find("sbs_disp_color.avi (MJPG .avi: this OpenCV cannot write MP4)") != std::string::npos);
  CHECK(dvt::files_in(out) == std::vector<std::string>{"sbs_000000_depth.pfm", "sbs_000000_disp.pfm", "sbs_000003_depth.pfm",
                                                      "sbs_000003_disp.pfm", "sbs_disp_color.avi"});
  const VideoInfo v = read_video(out + "/sbs_disp_color.avi");
  CHECK(v.frames == 2);
  CHECK(v.w == kW);
  CHECK(v.fps == doctest::Approx(10.0 / 3).epsilon(1e-3));  // the input 10 / N; the AVI states 3.333 (measured)
  // depth Z = f b / (d + doffs) of each processed frame
  for (int k : {0, 3}) check_frame_depth(out, "sbs", k, 100 * 0.1, 0.5);
}

TEST_CASE("dvanet_cl --help names the video and rectification options") {
  const auto r = dvt::run_process(DVANET_CLI_PATH, {"--help"}, fx().dir.path.string());
  CHECK(r.rc == 0);
  for (const char* o : {"--video FILE", "--video-left L --video-right R", "--frames", "--every N", "--rectify FILE", "STEM_disp_color.mp4",
                        "STEM_rect_left.png"})
    CHECK_MESSAGE(r.out.find(o) != std::string::npos, o);
}

TEST_CASE("dvanet_cl --video: malformed videos and options that do not combine exit 2 with one line") {
  auto& f = fx();
  const fs::path d = f.dir.path;
  dvt::write_file((d / "text.avi").string(), "this is not a video at all");
  {  // a video file without frames
    cv::VideoWriter w;
    REQUIRE(w.open((d / "zero.avi").string(), cv::CAP_FFMPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), 10.0, cv::Size(2 * kW, kH)));
  }
  write_videos("", (d / "l4.avi").string(), (d / "r_narrow.avi").string(), 4, kW, kH, 96);
  write_videos("", "", (d / "r4.avi").string(), 4);
  write_videos((d / "tiny.avi").string(), "", "", 2, 24, 24);
  write_mjpeg((d / "odd.mjpeg").string(), {bgr_of(dvt::textured(65, 48, 0)), bgr_of(dvt::textured(65, 48, 1))});
  const std::string png = d / "im.png";
  dvt::write_bytes(png, io::encode_rgb_png(dvt::textured(64, 64, 0)));
  struct Case {
    std::vector<std::string> args;
    std::string needle;
  } cases[] = {
      {{"--video", (d / "missing.avi").string()}, "missing.avi: cannot open: no such file"},
      {{"--video", (d / "text.avi").string()}, "text.avi: not a video OpenCV can read"},
      {{"--video", (d / "zero.avi").string()}, "zero.avi: no frames"},
      {{"--video", d.string()}, ": is a directory, not a video"},
      {{"--video-left", f.left, "--video-right", (d / "r_narrow.avi").string()}, "is 128x96 but " + (d / "r_narrow.avi").string() + " is 96x96"},
      {{"--video-left", f.left, "--video-right", (d / "r4.avi").string()}, "left.avi has 6 frames but " + (d / "r4.avi").string() + " has 4"},
      {{"--video", (d / "tiny.avi").string()}, "tiny.avi: each view is 24x24, below the minimum of 32x32"},
      {{"--video", (d / "odd.mjpeg").string()}, "odd.mjpeg: side-by-side video has odd width 65"},
      {{"--video", f.sbs, png}, "--video takes no input images"},
      {{"--video", f.sbs, "--left-dir", d.string(), "--right-dir", d.string()}, "--video cannot be combined with --left-dir"},
      {{"--video-left", f.left}, "--video-left and --video-right go together"},
      {{"--video", f.sbs, "--video-left", f.left, "--video-right", f.right}, "give either --video FILE"},
      {{"--video", f.sbs, "--every", "0"}, "--every 0: must be 1 or more"},
      {{"--video", f.sbs, "--ply", "--focal", "100", "--baseline", "1"}, "--ply is not available with --video"},
      {{"--video", f.sbs, "--no-color"}, "--no-color with --video leaves nothing to write"},
      {{png, "--frames"}, "--frames goes with --video"},
      {{png, "--every", "2"}, "--every goes with --video"},
  };
  for (const auto& c : cases) {
    const std::string out = f.dir / "out_err";
    std::error_code ec;
    fs::remove_all(out, ec);
    const auto r = f.run(out, c.args);
    CAPTURE(c.needle);
    INFO("stderr: " << r.err);
    CHECK(r.rc == 2);
    CHECK(r.err.find(c.needle) != std::string::npos);
    CHECK(r.err.rfind("dvanet_cl: ", 0) == 0);
    CHECK(std::count(r.err.begin(), r.err.end(), '\n') == 1);
    CHECK(dvt::files_in(out).empty());
  }
}
