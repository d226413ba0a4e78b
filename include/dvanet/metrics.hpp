// Disparity and depth metrics of the DVANet paper (docs/design.md, "Metrics").
//
//   dvanet::metrics::DisparityAccumulator disp;
//   dvanet::metrics::WrdeAccumulator wrde({/*focal*/ 719, /*baseline*/ 0.537, /*doffs*/ 0,
//                                          /*zmin*/ 7, /*zmax*/ 50, /*res*/ 0.15});
//   for (each image) {
//     auto mask = dvanet::metrics::valid_mask(gt, /*max_disp*/ 192);
//     disp.add(dvanet::metrics::disparity_metrics(est, gt, mask));
//     wrde.add(est.data(), gt.data(), width, height);
//   }
//   auto d = disp.mean();        // EPE, >1/>2/>3/>4 px, D1, averaged over images
//   auto w = wrde.result();      // WRDE (%), near/medium/far means (%), the per-bin curve
//
// Disparities are in pixels, rows top to bottom. All figures are computed in double precision (the
// original evaluation works in float32; the two agree to float32 rounding).
#pragma once
#include <cstddef>
#include <cstdint>
#include <limits>
#include <vector>

#include "dvanet/errors.hpp"
#include "dvanet/export.hpp"

namespace dvanet::metrics {

// ---------------------------------------------------------------------------------------------
// Disparity metrics
// ---------------------------------------------------------------------------------------------

// Counts over the valid pixels of one or more images, and the figures derived from them.
struct DVANET_API DisparityMetrics {
  uint64_t valid_pixels = 0;
  double abs_err_sum = 0;   // sum of |est - gt|
  uint64_t over[4] = {};    // pixels with |est - gt| > 1, 2, 3, 4 px
  uint64_t d1_count = 0;    // pixels with |est - gt| > 3 px AND > 5 % of |gt| (KITTI D1)

  // Derived figures (NaN when there is no valid pixel). Fractions in 0..1, EPE in pixels.
  double epe = std::numeric_limits<double>::quiet_NaN();
  double bad1 = std::numeric_limits<double>::quiet_NaN();  // > 1 px
  double bad2 = std::numeric_limits<double>::quiet_NaN();  // > 2 px (Middlebury bad-2.0)
  double bad3 = std::numeric_limits<double>::quiet_NaN();  // > 3 px
  double bad4 = std::numeric_limits<double>::quiet_NaN();  // > 4 px (Middlebury bad-4.0)
  double d1 = std::numeric_limits<double>::quiet_NaN();    // KITTI D1

  void finalize();  // recomputes the derived figures from the counts
};

// Metrics of one image over the pixels where mask is nonzero (mask == nullptr: every pixel).
// A NaN estimate at a valid pixel makes EPE NaN (it is never silently skipped); it counts in no
// ">n px" figure since NaN compares false.
DVANET_API DisparityMetrics disparity_metrics(const float* est, const float* gt, const uint8_t* mask, size_t n);
// Same; throws InputError when the sizes differ (mask may be empty: every pixel).
DVANET_API DisparityMetrics disparity_metrics(const std::vector<float>& est, const std::vector<float>& gt,
                                   const std::vector<uint8_t>& mask);

// The original evaluation's validity: gt finite and 0.1 < gt < max_disp (max_disp <= 0: no upper
// bound), and extra[i] != 0 when extra is given (same size as gt). 1 = valid, 0 = invalid.
DVANET_API std::vector<uint8_t> valid_mask(const std::vector<float>& gt, double max_disp,
                                const std::vector<uint8_t>* extra = nullptr);

// Accumulates per-image metrics. mean() is the original evaluation's convention: each figure is
// computed per image and averaged over the images (images without a valid pixel are skipped and
// counted in skipped(); the original's further rule skipping images whose mask covers under a tenth
// of the pixels with gt > 0 is not applied); its valid_pixels and counts are the totals.
// pooled() treats all pixels of all images as one set.
class DVANET_API DisparityAccumulator {
 public:
  void add(const DisparityMetrics& image);
  int images() const { return images_; }
  int skipped() const { return skipped_; }
  DisparityMetrics mean() const;
  DisparityMetrics pooled() const;

 private:
  int images_ = 0, skipped_ = 0;
  DisparityMetrics total_;
  double sum_[6] = {};  // epe, bad1..bad4, d1 of the images
};

// ---------------------------------------------------------------------------------------------
// WRDE, the weighted relative depth error (docs/design.md, "WRDE"), as the original evaluation computes it
// ---------------------------------------------------------------------------------------------
//
// Per image (est, gt: W x H disparities):
//   - depth z = focal * baseline / (d + doffs), for the estimate and the ground truth;
//   - a border of int(border * W) columns and int(border * H) rows is cropped on every side. As in
//     the original (a Python slice a[b:-b]), a border that rounds to 0 with border > 0 leaves
//     nothing: images under 20 pixels a side contribute to no bin. border == 0 crops nothing;
//   - ground-truth pixels with d_gt > min_disp (0.1) take part, compared in float32 as the
//     original's float tensors do (0.1f itself does not); non-finite d_gt never does;
//   - bins: n = int((zmax - zmin) / res), edges e_i = zmin + i * (n * res) / n as numpy.linspace
//     computes them, e_n = zmin + n * res; a pixel belongs to bin i when e_i < z_gt <= e_{i+1};
//   - for each bin with MORE than min_pixels (10) pixels, the image's mean of |z_est - z_gt| / z_gt
//     is added to the bin, and the bin's image count incremented.
// Over the images (result()):
//   - a bin's relative error is the sum divided by its image count (x 100, percent);
//   - bins with at least min_images (10) images are kept;
//   - the n_k kept bins, in depth order, form 3 segments of n_k / 3 (integer division) bins, the
//     remainder joining the far segment (so with fewer than 3 kept bins all are "far");
//   - weights 1, 2, 3 (near, medium, far), normalized to sum 1 over the kept bins;
//     WRDE = the weighted sum of the kept bins' relative errors (percent);
//   - near / medium / far: the unweighted mean of each segment's bins (NaN when empty).
// An estimate of 0 with doffs == 0 gives an infinite depth, so an infinite relative error in its bin
// and an infinite WRDE (the original behaves the same); a negative estimate gives a negative depth
// and a relative error above 1. Callers should fill holes before (dvanet_eval warns about them).
struct DVANET_API WrdeConfig {
  double focal = 0;     // pixels
  double baseline = 0;  // the depth unit (m for KITTI/RSRD, mm for Middlebury)
  double doffs = 0;     // pixels, x-difference of the principal points (Middlebury)
  double zmin = 0, zmax = 0, res = 0;  // depth unit
  double border = 0.05;
  double min_disp = 0.1;
  int min_pixels = 10;  // an image counts in a bin with more than this many pixels there
  int min_images = 10;  // a bin is kept with at least this many images

  // Throws InputError naming the bad field: focal, baseline or res <= 0, zmin < 0, zmax <= zmin,
  // fewer than 1 bin or more than 1e6, border outside [0, 0.5), min_images < 1, min_pixels < 0.
  void validate() const;
  int bins() const;  // int((zmax - zmin) / res)
};

struct DVANET_API WrdeBin {
  double z_lo = 0, z_hi = 0;  // (z_lo, z_hi]
  double z_centre = 0;
  double rel_err_sum = 0;     // sum over the contributing images of their mean relative error (fraction)
  int images = 0;             // contributing images
  bool kept = false;
  int segment = -1;           // 0 near, 1 medium, 2 far; -1 when not kept
  double weight = 0;          // normalized WRDE weight; 0 when not kept
  double rel_err() const;     // percent: 100 * rel_err_sum / images; NaN when images == 0
};

struct WrdeResult {
  double wrde = std::numeric_limits<double>::quiet_NaN();    // percent; NaN when no bin is kept
  double near = std::numeric_limits<double>::quiet_NaN();    // percent, unweighted
  double medium = std::numeric_limits<double>::quiet_NaN();
  double far = std::numeric_limits<double>::quiet_NaN();
  int kept_bins = 0;
  int images = 0;             // images added
  std::vector<WrdeBin> bins;  // every bin, in depth order
  // Depth range of each segment over the kept bins: seg_z[s] = {first bin's z_lo, last bin's z_hi};
  // {NaN, NaN} for an empty segment.
  double seg_z[3][2] = {};
};

// The camera of one image, when it differs from the configuration's (KITTI calib files, Middlebury
// scenes): depth z = focal * baseline / (d + doffs).
struct DepthCamera {
  double focal = 0, baseline = 0, doffs = 0;
};

class DVANET_API WrdeAccumulator {
 public:
  explicit WrdeAccumulator(const WrdeConfig& config);  // validates the config
  const WrdeConfig& config() const { return config_; }
  int bins() const { return int(sum_.size()); }
  int images() const { return images_; }
  const std::vector<double>& edges() const { return edges_; }  // bins() + 1 edges

  // Adds one image. Throws InputError when width or height is not positive.
  void add(const float* est, const float* gt, int width, int height);
  void add(const std::vector<float>& est, const std::vector<float>& gt, int width, int height);
  // Same with this image's camera instead of the configuration's focal, baseline and doffs (throws
  // InputError when focal or baseline is not positive, or doffs not finite).
  void add(const float* est, const float* gt, int width, int height, const DepthCamera& camera);
  // Adds another accumulator's images (same configuration; throws InputError otherwise).
  void merge(const WrdeAccumulator& other);
  void clear();
  WrdeResult result() const;

  // Pixels of the added images inside the crop with a valid ground truth and an estimate <= -doffs
  // (zero or negative depth) or non-finite: what makes the relative error infinite or large.
  uint64_t nonpositive_estimates() const { return nonpositive_; }

 private:
  WrdeConfig config_;
  std::vector<double> edges_;
  std::vector<double> sum_;
  std::vector<int> count_;
  int images_ = 0;
  uint64_t nonpositive_ = 0;
  void add_impl(const float* est, const float* gt, int width, int height, double fb, double doffs);
};

}  // namespace dvanet::metrics
