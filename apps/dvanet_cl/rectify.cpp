// dvanet_cl --rectify FILE...: the pair is rectified from an OpenCV stereo calibration before the
// network runs; the metric outputs take the rectified camera.
#include <map>
#include <mutex>
#include <string>
#include <utility>

#include "cli_util.hpp"
#include "dvanet/rectify.hpp"
#include "dvanet_cl/dvanet_cl.hpp"

namespace dvanet::cl_app {

class PairRectifier {
 public:
  PairRectifier(StereoCalibration c, std::string files) : cal_(std::move(c)), files_(std::move(files)) {}
  // The rectifier for w x h (made on first use; thread-safe).
  const Rectifier& get(int w, int h) const {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = by_size_.find({w, h});
    if (it == by_size_.end()) {
      try {
        it = by_size_.emplace(std::make_pair(w, h), Rectifier(cal_, w, h)).first;
      } catch (const InputError& e) {
        throw InputError("--rectify " + files_ + ": " + e.what());
      }
    }
    return it->second;
  }

 private:
  StereoCalibration cal_;
  std::string files_;
  mutable std::mutex mu_;
  mutable std::map<std::pair<int, int>, Rectifier> by_size_;
};

std::shared_ptr<PairRectifier> make_rectifier(const Args& a) {
  if (a.rectify.empty()) return nullptr;
  std::string files;
  for (const auto& f : a.rectify) files += (files.empty() ? "" : " + ") + f;
  return std::make_shared<PairRectifier>(load_stereo_calibration(a.rectify), files);
}

Metric rectified_metric(const Args& a) {
  const char* clash = !a.calib.empty() ? "--calib" : a.focal ? "--focal" : a.baseline ? "--baseline" : a.doffs ? "--doffs" : nullptr;
  if (clash)
    throw cli::UsageError(std::string(clash) +
                          " cannot be combined with --rectify: the rectified camera (focal, principal point, baseline) "
                          "comes from the calibration");
  Metric m;
  m.on = true;  // the camera itself is filled per pair (it depends on the image size)
  m.has_principal_point = true;
  for (const auto& f : a.rectify) m.calib_path += (m.calib_path.empty() ? "" : " + ") + f;
  return m;
}

void prepare_rectifier(const PairRectifier& r, int w, int h) { r.get(w, h); }

Loaded rectify_pair(const PairRectifier& r, const Loaded& im, Metric* metric) {
  const Rectifier& rect = r.get(im.left.width, im.left.height);
  Loaded out;
  rect.rectify(im.left, im.right, &out.left, &out.right);
  metric->on = true;
  metric->focal = rect.focal();
  metric->baseline = rect.baseline();
  metric->doffs = 0;
  metric->has_principal_point = true;
  metric->cx = rect.cx();
  metric->cy = rect.cy();
  metric->width = metric->height = 0;  // the size was checked against the calibration's
  return out;
}

}  // namespace dvanet::cl_app
