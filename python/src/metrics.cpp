// metrics() and wrde(): the evaluation code of dvanet_eval (src/eval/report.*, dvanet/metrics.hpp).
// wrde() builds the same eval::Run as `dvanet_eval --est E --gt G` and returns its --json document.
#include <cmath>
#include <cstdio>

#include <nanobind/stl/optional.h>

#include <nanobind/stl/string.h>
#include <nanobind/stl/vector.h>

#include "bind.hpp"
#include "dvanet/metrics.hpp"
#include "eval/report.hpp"

namespace dvpy {
namespace {

namespace dm = dvanet::metrics;
namespace ev = dvanet::eval;

struct Image {
  std::vector<float> est, gt;
  std::vector<uint8_t> valid;  // empty: every pixel
  int w = 0, h = 0;
};

Image image(const AnyArray& est, const AnyArray& gt, const AnyArray* valid, size_t i) {
  const std::string n = i == size_t(-1) ? "" : "[" + std::to_string(i) + "]";
  Image im;
  int gw, gh;
  im.est = float_image(est, "est" + n, &im.w, &im.h);
  im.gt = float_image(gt, "gt" + n, &gw, &gh);
  if (gw != im.w || gh != im.h)
    throw dvanet::InputError("est" + n + " is " + std::to_string(im.w) + "x" + std::to_string(im.h) +
                             ", gt" + n + " " + std::to_string(gw) + "x" + std::to_string(gh));
  if (valid) {
    if (valid->ndim() != 2 || int(valid->shape(0)) != im.h || int(valid->shape(1)) != im.w ||
        (valid->dtype() != nb::dtype<uint8_t>() && valid->dtype() != nb::dtype<bool>()))
      throw dvanet::InputError("valid" + n + ": a bool or uint8 HxW array of the size of gt (" + std::to_string(im.w) +
                               "x" + std::to_string(im.h) + ") expected");
    im.valid.resize(im.gt.size());
    const uint8_t* p = static_cast<const uint8_t*>(valid->data());
    for (int y = 0; y < im.h; ++y)
      for (int x = 0; x < im.w; ++x) im.valid[size_t(y) * im.w + x] = p[y * valid->stride(0) + x * valid->stride(1)] != 0;
  }
  return im;
}

}  // namespace

void bind_metrics(nb::module_& m) {
  // One image: the counted pixels are those with a finite gt in (0.1, max_disp) (max_disp <= 0: no
  // upper bound) where `valid` (if given) is nonzero, as dvanet_eval counts them.
  m.def("metrics", [](const AnyArray& est, const AnyArray& gt, std::optional<AnyArray> valid, double max_disp) {
    const Image im = image(est, gt, valid ? &*valid : nullptr, size_t(-1));
    const auto mask = dm::valid_mask(im.gt, max_disp, im.valid.empty() ? nullptr : &im.valid);
    const dm::DisparityMetrics d = dm::disparity_metrics(im.est, im.gt, mask);
    nb::dict r;
    r["epe"] = d.epe;
    r["bad1"] = d.bad1;
    r["bad2"] = d.bad2;
    r["bad3"] = d.bad3;
    r["bad4"] = d.bad4;
    r["d1"] = d.d1;
    r["valid_pixels"] = d.valid_pixels;
    return r;
  });
  // Several images (lists of the same length): dvanet_eval's JSON over them, as a string.
  m.def("wrde_json", [](const std::vector<AnyArray>& est, const std::vector<AnyArray>& gt,
                        const std::vector<std::optional<AnyArray>>& valid, double focal, double baseline, double doffs,
                        double zmin, double zmax, double res, int min_images, int min_pixels, double max_disp,
                        const std::string& unit, const std::string& label) {
    if (est.size() != gt.size() || (!valid.empty() && valid.size() != gt.size()))
      throw dvanet::InputError("wrde: " + std::to_string(est.size()) + " estimates, " + std::to_string(gt.size()) +
                               " ground truths" + (valid.empty() ? "" : ", " + std::to_string(valid.size()) + " masks"));
    if (est.empty()) throw dvanet::InputError("wrde: no images");
    ev::Run run;
    run.what = "python: " + std::to_string(est.size()) + (est.size() == 1 ? " pair" : " pairs");
    run.max_disp_gt = max_disp;
    run.unit = unit;
    ev::Camera cam{focal, baseline, doffs};
    ev::DepthRange range{zmin, zmax, res};
    run.camera_note = "camera from dvanet.wrde";
    ev::MethodState ms;
    ms.spec = {ev::MethodSpec::EstDir, "", label};
    ev::enable_wrde(&run, cam, range, min_images, min_pixels);  // validates (InputError naming the field)
    ms.wrde = std::make_unique<dm::WrdeAccumulator>(run.wcfg);
    char b[160];
    std::snprintf(b, sizeof b, " (f %g px, b %g %s, doffs %g px)", cam.focal, cam.baseline, run.unit.c_str(), cam.doffs);
    run.camera_note += b;
    for (size_t i = 0; i < est.size(); ++i) {
      const bool has_valid = !valid.empty() && valid[i].has_value();
      const Image im = image(est[i], gt[i], has_valid ? &*valid[i] : nullptr, i);
      ev::add_pair(ms, run.max_disp_gt, im.est, im.gt, im.valid, im.w, im.h, nullptr);
      ms.pixels += im.gt.size();
    }
    run.methods.push_back(std::move(ms));
    ev::add_wrde_notes(&run);
    return ev::run_json(run);
  });
}

}  // namespace dvpy
