// dvanet_cl --video FILE (side-by-side) or --video-left L --video-right R: every (or every N-th)
// frame through the network, the disparity written as a colour video, optionally one PFM per frame.
//
// Frames are read with OpenCV's VideoCapture (FFmpeg backend); the next frame is decoded on a second
// thread while the current one runs. The colour video is written under a temporary name in the
// output folder and renamed when complete, so a run that fails or is killed leaves no half video
// under the final name (the per-frame PFMs are each written atomically as their frame completes).
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <future>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>
#include <opencv2/core/utils/logger.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "cli_util.hpp"
#include "dvanet_cl/dvanet_cl.hpp"
#include "dvanet_cl/progress.hpp"
#include "io/image.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"

namespace dvanet::cl_app {

using cli::UsageError;

bool video_requested(const Args& a) {
  const bool v = !a.video.empty() || !a.video_left.empty() || !a.video_right.empty();
  if (!v && (a.frames || a.every != 1)) throw UsageError(std::string(a.frames ? "--frames" : "--every") + " goes with --video or --video-left/--video-right");
  return v;
}

namespace {

void check_video_args(const Args& a) {
  if (!a.video.empty() && (!a.video_left.empty() || !a.video_right.empty()))
    throw UsageError("give either --video FILE (side by side) or --video-left L --video-right R, not both");
  if (a.video.empty() && (a.video_left.empty() || a.video_right.empty()))
    throw UsageError("--video-left and --video-right go together");
  if (!a.inputs.empty()) throw UsageError("--video takes no input images (" + a.inputs[0] + ")");
  if (!a.left_dir.empty() || !a.right_dir.empty()) throw UsageError("--video cannot be combined with --left-dir/--right-dir");
  if (a.ply) throw UsageError("--ply is not available with --video (one point cloud per frame): use --frames for per-frame depth");
  if (a.confidence)
    throw UsageError("--confidence is not available with --video (no per-frame confidence files); --min-confidence and "
                     "--lr-check do apply (invalid pixels black in the video, +inf in the --frames PFMs)");
  if (a.no_color && !a.frames) throw UsageError("--no-color with --video leaves nothing to write: add --frames");
}

// One video file, opened through FFmpeg, its first frame decoded (so that "not a video" and "no
// frames" are told apart from a video that ends later).
struct Capture {
  std::string path;
  cv::VideoCapture cap;
  cv::Mat first;
  long count = 0;  // frames the container declares (0: unknown)
  double fps = 0;

  explicit Capture(const std::string& p) : path(p) {
    std::error_code ec;
    if (!fs::exists(p, ec)) throw InputError(p + ": cannot open: no such file");
    if (fs::is_directory(p, ec)) throw InputError(p + ": is a directory, not a video");
    if (fs::file_size(p, ec) == 0) throw InputError(p + ": empty file, not a video");
    try {
      if (!cap.open(p, cv::CAP_FFMPEG)) throw InputError(p + ": not a video OpenCV can read (FFmpeg cannot open it)");
      if (!cap.read(first) || first.empty()) throw InputError(p + ": no frames: the video holds no frame OpenCV can decode");
    } catch (const cv::Exception& e) {
      throw InputError(p + ": not a video OpenCV can read: " + cli::one_line(e.err.empty() ? e.what() : e.err));
    }
    const double c = cap.get(cv::CAP_PROP_FRAME_COUNT);
    count = std::isfinite(c) && c > 0 && c < 1e9 ? long(c) : 0;
    fps = cap.get(cv::CAP_PROP_FPS);
  }
  bool read(cv::Mat* m) { return cap.read(*m) && !m->empty(); }
  bool grab() { return cap.grab(); }
};

ImageRGB8 to_rgb(const cv::Mat& m) {
  cv::Mat rgb;
  if (m.channels() == 1) cv::cvtColor(m, rgb, cv::COLOR_GRAY2RGB);
  else if (m.channels() == 4) cv::cvtColor(m, rgb, cv::COLOR_BGRA2RGB);
  else cv::cvtColor(m, rgb, cv::COLOR_BGR2RGB);
  if (rgb.depth() != CV_8U) rgb.convertTo(rgb, CV_8U, 1.0 / 257.0);
  ImageRGB8 im;
  im.width = rgb.cols;
  im.height = rgb.rows;
  im.data.resize(size_t(rgb.cols) * rgb.rows * 3);
  for (int y = 0; y < rgb.rows; ++y) std::memcpy(im.data.data() + size_t(y) * rgb.cols * 3, rgb.ptr(y), size_t(rgb.cols) * 3);
  return im;
}

struct Frame {
  long index = 0;
  Loaded views;
};

// The frames of a side-by-side video or of two videos read in step.
class Source {
 public:
  explicit Source(const Args& a) : sbs_(!a.video.empty()) {
    l_.emplace(sbs_ ? a.video : a.video_left);
    if (!sbs_) r_.emplace(a.video_right);
    const cv::Mat& f = l_->first;
    if (sbs_) {
      if (f.cols % 2) throw InputError(l_->path + ": side-by-side video has odd width " + std::to_string(f.cols));
      w_ = f.cols / 2;
      h_ = f.rows;
    } else {
      const cv::Mat& g = r_->first;
      if (f.size() != g.size())
        throw InputError(l_->path + " is " + std::to_string(f.cols) + "x" + std::to_string(f.rows) + " but " + r_->path + " is " +
                         std::to_string(g.cols) + "x" + std::to_string(g.rows) + ": the two videos must have the same size");
      if (l_->count > 0 && r_->count > 0 && l_->count != r_->count)
        throw InputError(l_->path + " has " + std::to_string(l_->count) + " frames but " + r_->path + " has " +
                         std::to_string(r_->count) + ": the two videos must have the same number of frames");
      w_ = f.cols;
      h_ = f.rows;
    }
    if (w_ < 32 || h_ < 32)
      throw InputError(l_->path + ": each view is " + std::to_string(w_) + "x" + std::to_string(h_) + ", below the minimum of 32x32");
  }
  int width() const { return w_; }
  int height() const { return h_; }
  long count() const { return l_->count; }
  double fps() const { return l_->fps; }
  std::string name() const { return sbs_ ? l_->path : l_->path + " + " + r_->path; }
  std::string stem_path() const { return l_->path; }
  // Set when the right video ended before the left one.
  const std::string& early_end() const { return early_; }

  // The next frame to process: the first one, then `every` frames further on (the ones between are
  // grabbed, not decoded). Empty at the end.
  std::optional<Frame> next(int every) {
    cv::Mat l, r;
    if (index_ < 0) {
      index_ = 0;
      l = l_->first;
      if (r_) r = r_->first;
    } else {
      for (int k = 0; k < every - 1; ++k) {
        if (!l_->grab()) return std::nullopt;
        if (r_ && !r_->grab()) return ended_right(index_ + 1 + k);
      }
      index_ += every;
      if (!l_->read(&l)) return std::nullopt;
      if (r_ && !r_->read(&r)) return ended_right(index_);
    }
    Frame f;
    f.index = index_;
    if (l.cols != (sbs_ ? 2 * w_ : w_) || l.rows != h_ || (r_ && r.size() != l.size()))
      throw InputError(name() + ": frame " + std::to_string(index_) + " changes size");
    if (sbs_) {
      io::split_side_by_side(to_rgb(l), l_->path, &f.views.left, &f.views.right);
    } else {
      f.views.left = to_rgb(l);
      f.views.right = to_rgb(r);
    }
    return f;
  }

 private:
  std::optional<Frame> ended_right(long at) {
    early_ = r_->path + " ended at frame " + std::to_string(at) + ", before " + l_->path + "; stopped there";
    return std::nullopt;
  }
  bool sbs_;
  std::optional<Capture> l_, r_;
  int w_ = 0, h_ = 0;
  long index_ = -1;
  std::string early_;
};

// The disparity as a BGR frame: turbo over [0, maxdisp] (a fixed scale, so colours mean the same
// disparity in every frame), non-finite values black.
cv::Mat color_frame(const std::vector<float>& d, int w, int h, int maxdisp) {
  cv::Mat gray(h, w, CV_8UC1), bgr;
  std::vector<bool> bad(d.size());
  for (size_t i = 0; i < d.size(); ++i) {
    bad[i] = !std::isfinite(d[i]);
    gray.data[i] = bad[i] ? 0 : cv::saturate_cast<uint8_t>(double(d[i]) / maxdisp * 255.0);
  }
  cv::applyColorMap(gray, bgr, cv::COLORMAP_TURBO);
  for (size_t i = 0; i < d.size(); ++i)
    if (bad[i]) bgr.at<cv::Vec3b>(int(i) / w, int(i) % w) = cv::Vec3b(0, 0, 0);
  return bgr;
}

// The colour video under a temporary name, renamed into place by commit(); removed otherwise.
class StagedVideo {
 public:
  StagedVideo(const fs::path& dir, const std::string& stem, double fps, int w, int h) {
    const std::string tag = ".tmp-" + std::to_string(::getpid());
    struct Try {
      const char* ext;
      int fourcc;
      const char* what;
    } tries[] = {{".mp4", cv::VideoWriter::fourcc('m', 'p', '4', 'v'), "mp4v"},
                 {".avi", cv::VideoWriter::fourcc('M', 'J', 'P', 'G'), "MJPG .avi: this OpenCV cannot write MP4"}};
    for (const auto& t : tries) {
      tmp_ = dir / ("." + stem + "_disp_color" + tag + t.ext);
      final_ = dir / (stem + "_disp_color" + t.ext);
      try {
        if (writer_.open(tmp_.string(), cv::CAP_FFMPEG, t.fourcc, fps, cv::Size(w, h), true)) {
          codec_ = t.what;
          return;
        }
      } catch (const cv::Exception&) {
      }
      remove_tmp();
    }
    throw io::OutputError(final_.string() + ": OpenCV can write neither MP4 (mp4v) nor AVI (MJPG) here");
  }
  ~StagedVideo() {
    if (!done_) {
      writer_.release();
      remove_tmp();
    }
  }
  void write(const cv::Mat& bgr) { writer_.write(bgr); }
  void commit() {
    writer_.release();
    std::error_code ec;
    if (!fs::exists(tmp_, ec) || fs::file_size(tmp_, ec) == 0) throw io::OutputError(final_.string() + ": the video writer wrote nothing");
    fs::rename(tmp_, final_, ec);
    if (ec) throw io::OutputError(final_.string() + ": cannot rename the finished video into place: " + ec.message());
    done_ = true;
  }
  const fs::path& path() const { return final_; }
  const std::string& codec() const { return codec_; }

 private:
  void remove_tmp() {
    std::error_code ec;
    fs::remove(tmp_, ec);
  }
  cv::VideoWriter writer_;
  fs::path tmp_, final_;
  std::string codec_;
  bool done_ = false;
};

std::string frame_name(const std::string& stem, long index, const char* suffix) {
  char n[32];
  std::snprintf(n, sizeof n, "_%06ld", index);
  return stem + n + suffix;
}

}  // namespace

int video_mode(const Options& o, const std::string& weights) {
  const Args& a = o.args;
  check_video_args(a);
  cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);  // errors are ours, one line
  Source src(a);
  const std::string stem = fs::path(src.stem_path()).stem().string();
  if (stem.empty()) throw InputError(src.stem_path() + ": no file name to name the outputs after");
  if (o.rectify) prepare_rectifier(*o.rectify, src.width(), src.height());
  Model model(model_options(a, weights));
  if (!a.quiet) {  // --max-memory: how every frame runs (refused here, before any frame, when no tile fits)
    const std::string tiles = tile_plan_line(model, src.width(), src.height(), run_options(a));
    if (!tiles.empty()) std::printf("%s: %s\n", stem.c_str(), tiles.c_str());
  }

  const double fps_in = std::isfinite(src.fps()) && src.fps() > 0 && src.fps() <= 1000 ? src.fps() : 25.0;
  const size_t total = src.count() > 0 ? size_t((src.count() + a.every - 1) / a.every) : 0;
  Progress progress(total, a.quiet);
  std::optional<StagedVideo> video;
  std::vector<double> net_ms;
  const auto t0 = std::chrono::steady_clock::now();
  // Decoding overlapped with the device: the next frame is read on a second thread (the capture is
  // only ever used by one task at a time: each is waited for before the next starts).
  auto start = [&src, &a] { return std::async(std::launch::async, [&src, &a] { return src.next(a.every); }); };
  std::future<std::optional<Frame>> cur = start();
  for (size_t done = 0;;) {
    std::optional<Frame> f = cur.get();
    if (!f) break;
    cur = start();
    Metric metric = o.metric;
    Loaded rectified;
    const Loaded& im = o.rectify ? (rectified = rectify_pair(*o.rectify, f->views, &metric)) : f->views;
    const Outputs out = model.run(im.left, im.right, run_options(a));
    net_ms.push_back(out.total_ms);
    if (a.profile) print_profile(out, frame_name(stem, f->index, ""));
    ensure_out_dir(o.out_dir);
    if (!a.no_color) {
      if (!video) video.emplace(o.out_dir, stem, fps_in / a.every, out.width, out.height);
      video->write(color_frame(out.disparity, out.width, out.height, model.maxdisp()));
    }
    if (a.frames) {
      io::StagedFiles files;
      files.add((o.out_dir / frame_name(stem, f->index, "_disp.pfm")).string(), io::encode_pfm(out.disparity, out.width, out.height));
      if (metric.on)
        files.add((o.out_dir / frame_name(stem, f->index, "_depth.pfm")).string(),
                  io::encode_pfm(io::metric_depth(out.disparity, metric.focal, metric.baseline, metric.doffs), out.width, out.height));
      files.commit();
    }
    progress.done(++done, "frame " + std::to_string(f->index), out.total_ms);
  }
  progress.finish();
  if (video) video->commit();
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  if (!src.early_end().empty()) progress.error("warning: " + src.early_end());
  if (!a.quiet) {
    const std::string which = a.every == 1 ? "every frame" : "--every " + std::to_string(a.every);
    std::printf("%s: %zu frames (%s, %dx%d, maxdisp %d) in %.1f s: %.2f frames/s (network mean %.1f ms) on %s\n",
                src.name().c_str(), net_ms.size(), which.c_str(), src.width(), src.height(), model.maxdisp(), secs,
                secs > 0 ? double(net_ms.size()) / secs : 0.0, cli::mean(net_ms), model.device().name.c_str());
    if (video) std::printf("  wrote %s (%s)\n", video->path().string().c_str(), video->codec().c_str());
    if (a.frames) std::printf("  wrote %zu per-frame file sets %s in %s\n", net_ms.size(), (stem + "_NNNNNN_*.pfm").c_str(), o.out_dir.string().c_str());
  }
  return 0;
}

}  // namespace dvanet::cl_app
