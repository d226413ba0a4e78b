// Disparity metrics and the WRDE (docs/design.md, "Metrics"). See include/dvanet/metrics.hpp for the rules.
#include "dvanet/metrics.hpp"

#include <algorithm>
#include <cstdio>
#include <cmath>
#include <string>

namespace dvanet::metrics {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string num(double v) {
  char b[64];
  std::snprintf(b, sizeof b, "%g", v);
  return b;
}
}  // namespace

// ------------------------------------------------------------------------------------------------
// Disparity metrics
// ------------------------------------------------------------------------------------------------

void DisparityMetrics::finalize() {
  if (valid_pixels == 0) {
    epe = bad1 = bad2 = bad3 = bad4 = d1 = kNaN;
    return;
  }
  const double n = double(valid_pixels);
  epe = abs_err_sum / n;
  bad1 = double(over[0]) / n;
  bad2 = double(over[1]) / n;
  bad3 = double(over[2]) / n;
  bad4 = double(over[3]) / n;
  d1 = double(d1_count) / n;
}

DisparityMetrics disparity_metrics(const float* est, const float* gt, const uint8_t* mask, size_t n) {
  DisparityMetrics m;
  for (size_t i = 0; i < n; ++i) {
    if (mask && !mask[i]) continue;
    const double g = gt[i];
    const double e = std::fabs(double(est[i]) - g);
    ++m.valid_pixels;
    m.abs_err_sum += e;
    for (int k = 0; k < 4; ++k)
      if (e > double(k + 1)) ++m.over[k];
    if (e > 3.0 && e > 0.05 * std::fabs(g)) ++m.d1_count;
  }
  m.finalize();
  return m;
}

DisparityMetrics disparity_metrics(const std::vector<float>& est, const std::vector<float>& gt,
                                   const std::vector<uint8_t>& mask) {
  if (est.size() != gt.size())
    throw InputError("disparity metrics: the estimate has " + std::to_string(est.size()) +
                     " pixels, the ground truth " + std::to_string(gt.size()));
  if (!mask.empty() && mask.size() != gt.size())
    throw InputError("disparity metrics: the mask has " + std::to_string(mask.size()) +
                     " pixels, the ground truth " + std::to_string(gt.size()));
  return disparity_metrics(est.data(), gt.data(), mask.empty() ? nullptr : mask.data(), gt.size());
}

std::vector<uint8_t> valid_mask(const std::vector<float>& gt, double max_disp, const std::vector<uint8_t>* extra) {
  if (extra && extra->size() != gt.size())
    throw InputError("valid_mask: the mask has " + std::to_string(extra->size()) + " pixels, the ground truth " +
                     std::to_string(gt.size()));
  std::vector<uint8_t> m(gt.size());
  for (size_t i = 0; i < gt.size(); ++i) {
    const float g = gt[i];
    bool ok = std::isfinite(g) && g > 0.1f;
    if (ok && max_disp > 0) ok = double(g) < max_disp;
    if (ok && extra) ok = (*extra)[i] != 0;
    m[i] = ok ? 1 : 0;
  }
  return m;
}

void DisparityAccumulator::add(const DisparityMetrics& im) {
  if (im.valid_pixels == 0) {
    ++skipped_;
    return;
  }
  ++images_;
  total_.valid_pixels += im.valid_pixels;
  total_.abs_err_sum += im.abs_err_sum;
  for (int k = 0; k < 4; ++k) total_.over[k] += im.over[k];
  total_.d1_count += im.d1_count;
  const double f[6] = {im.epe, im.bad1, im.bad2, im.bad3, im.bad4, im.d1};
  for (int k = 0; k < 6; ++k) sum_[k] += f[k];
}

DisparityMetrics DisparityAccumulator::pooled() const {
  DisparityMetrics m = total_;
  m.finalize();
  return m;
}

DisparityMetrics DisparityAccumulator::mean() const {
  DisparityMetrics m = total_;
  if (images_ == 0) {
    m.finalize();
    return m;
  }
  const double n = double(images_);
  m.epe = sum_[0] / n;
  m.bad1 = sum_[1] / n;
  m.bad2 = sum_[2] / n;
  m.bad3 = sum_[3] / n;
  m.bad4 = sum_[4] / n;
  m.d1 = sum_[5] / n;
  return m;
}

// ------------------------------------------------------------------------------------------------
// WRDE
// ------------------------------------------------------------------------------------------------

int WrdeConfig::bins() const {
  const double q = (zmax - zmin) / res;
  if (!(q >= 0) || q > 2e9) return 0;
  return int(q);  // truncation, as Python's int()
}

void WrdeConfig::validate() const {
  auto bad = [](const std::string& what) { throw InputError("WRDE configuration: " + what); };
  if (!(std::isfinite(focal) && focal > 0)) bad("focal length " + num(focal) + " must be positive");
  if (!(std::isfinite(baseline) && baseline > 0)) bad("baseline " + num(baseline) + " must be positive");
  if (!std::isfinite(doffs)) bad("doffs " + num(doffs) + " must be finite");
  if (!(std::isfinite(res) && res > 0)) bad("depth resolution (res) " + num(res) + " must be positive");
  if (!(std::isfinite(zmin) && zmin >= 0)) bad("zmin " + num(zmin) + " must be >= 0");
  if (!(std::isfinite(zmax) && zmax > zmin)) bad("zmax " + num(zmax) + " must be above zmin " + num(zmin));
  const double q = (zmax - zmin) / res;
  if (q > 1e6) bad("(zmax - zmin) / res = " + num(q) + " bins; at most 1e6");
  if (bins() < 1)
    bad("(zmax - zmin) / res = (" + num(zmax) + " - " + num(zmin) + ") / " + num(res) + " gives no bin");
  if (!(border >= 0 && border < 0.5)) bad("border " + num(border) + " must be in [0, 0.5)");
  if (!std::isfinite(min_disp)) bad("min_disp must be finite");
  if (min_pixels < 0) bad("min_pixels " + std::to_string(min_pixels) + " must be >= 0");
  if (min_images < 1) bad("min_images " + std::to_string(min_images) + " must be >= 1");
}

double WrdeBin::rel_err() const { return images > 0 ? 100.0 * rel_err_sum / double(images) : kNaN; }

WrdeAccumulator::WrdeAccumulator(const WrdeConfig& c) : config_(c) {
  config_.validate();
  const int n = config_.bins();
  // numpy.linspace(zmin, zmin + n * res, n + 1): start + i * step, step = (stop - start) / n, and the
  // last edge set to stop exactly.
  const double stop = config_.zmin + double(n) * config_.res;
  const double step = (stop - config_.zmin) / double(n);
  edges_.resize(size_t(n) + 1);
  for (int i = 0; i <= n; ++i) edges_[size_t(i)] = double(i) * step + config_.zmin;
  edges_[size_t(n)] = stop;
  sum_.assign(size_t(n), 0.0);
  count_.assign(size_t(n), 0);
}

void WrdeAccumulator::clear() {
  std::fill(sum_.begin(), sum_.end(), 0.0);
  std::fill(count_.begin(), count_.end(), 0);
  images_ = 0;
  nonpositive_ = 0;
}

void WrdeAccumulator::add(const std::vector<float>& est, const std::vector<float>& gt, int width, int height) {
  if (width <= 0 || height <= 0)
    throw InputError("WRDE: image size " + std::to_string(width) + "x" + std::to_string(height) + " is not positive");
  const size_t n = size_t(width) * size_t(height);
  if (est.size() != n || gt.size() != n)
    throw InputError("WRDE: " + std::to_string(width) + "x" + std::to_string(height) + " image but the estimate has " +
                     std::to_string(est.size()) + " pixels and the ground truth " + std::to_string(gt.size()));
  add(est.data(), gt.data(), width, height);
}

void WrdeAccumulator::add(const float* est, const float* gt, int width, int height) {
  add_impl(est, gt, width, height, config_.focal * config_.baseline, config_.doffs);
}

void WrdeAccumulator::add(const float* est, const float* gt, int width, int height, const DepthCamera& cam) {
  if (!(std::isfinite(cam.focal) && cam.focal > 0) || !(std::isfinite(cam.baseline) && cam.baseline > 0) ||
      !std::isfinite(cam.doffs))
    throw InputError("WRDE: image camera focal " + num(cam.focal) + ", baseline " + num(cam.baseline) + ", doffs " +
                     num(cam.doffs) + ": focal and baseline must be positive, doffs finite");
  add_impl(est, gt, width, height, cam.focal * cam.baseline, cam.doffs);
}

void WrdeAccumulator::add_impl(const float* est, const float* gt, int width, int height, double fb, double doffs) {
  if (width <= 0 || height <= 0)
    throw InputError("WRDE: image size " + std::to_string(width) + "x" + std::to_string(height) + " is not positive");
  ++images_;
  const WrdeConfig& c = config_;
  const int bw = int(c.border * width), bh = int(c.border * height);
  // The original slices a[bh:-bh, bw:-bw]; with a border of 0 (and border > 0) that slice is empty.
  if (c.border > 0 && (bw == 0 || bh == 0)) return;
  const int x0 = bw, x1 = width - bw, y0 = bh, y1 = height - bh;
  if (x1 <= x0 || y1 <= y0) return;

  const size_t nb = sum_.size();
  std::vector<double> s(nb, 0.0);
  std::vector<int64_t> cnt(nb, 0);
  const double zlo = edges_.front(), zhi = edges_.back();
  for (int y = y0; y < y1; ++y) {
    const float* e = est + size_t(y) * width;
    const float* g = gt + size_t(y) * width;
    for (int x = x0; x < x1; ++x) {
      // the threshold compares in float32, as the original's float tensors do (0.1f is not > 0.1)
      if (!(std::isfinite(g[x]) && g[x] > float(c.min_disp))) continue;
      const double dg = g[x];
      const double zg = fb / (dg + doffs);
      if (!(zg > zlo && zg <= zhi)) continue;
      // bin k - 1 where edges[k - 1] < zg <= edges[k]
      const size_t k = size_t(std::lower_bound(edges_.begin(), edges_.end(), zg) - edges_.begin());
      if (k == 0 || k > nb) continue;
      const double de = double(e[x]) + doffs;
      if (!(std::isfinite(de) && de > 0)) ++nonpositive_;
      const double ze = fb / de;
      s[k - 1] += std::fabs(ze - zg) / zg;
      ++cnt[k - 1];
    }
  }
  for (size_t b = 0; b < nb; ++b) {
    if (cnt[b] > c.min_pixels) {
      sum_[b] += s[b] / double(cnt[b]);
      ++count_[b];
    }
  }
}

void WrdeAccumulator::merge(const WrdeAccumulator& o) {
  const WrdeConfig& a = config_;
  const WrdeConfig& b = o.config_;
  if (a.focal != b.focal || a.baseline != b.baseline || a.doffs != b.doffs || a.zmin != b.zmin || a.zmax != b.zmax ||
      a.res != b.res || a.border != b.border || a.min_disp != b.min_disp || a.min_pixels != b.min_pixels ||
      a.min_images != b.min_images)
    throw InputError("WRDE: cannot merge accumulators with different configurations");
  for (size_t i = 0; i < sum_.size(); ++i) {
    sum_[i] += o.sum_[i];
    count_[i] += o.count_[i];
  }
  images_ += o.images_;
  nonpositive_ += o.nonpositive_;
}

WrdeResult WrdeAccumulator::result() const {
  WrdeResult r;
  r.images = images_;
  const size_t nb = sum_.size();
  r.bins.resize(nb);
  std::vector<size_t> kept;
  for (size_t i = 0; i < nb; ++i) {
    WrdeBin& b = r.bins[i];
    b.z_lo = edges_[i];
    b.z_hi = edges_[i + 1];
    b.z_centre = 0.5 * (b.z_lo + b.z_hi);
    b.rel_err_sum = sum_[i];
    b.images = count_[i];
    b.kept = count_[i] >= config_.min_images;
    if (b.kept) kept.push_back(i);
  }
  r.kept_bins = int(kept.size());
  for (auto& s : r.seg_z) s[0] = s[1] = kNaN;
  if (kept.empty()) return r;

  // Segments: n/3 bins near, n/3 medium, the rest far; weights 1, 2, 3 normalized over kept bins.
  const size_t n = kept.size(), per = n / 3;
  double wsum = 0;
  for (size_t j = 0; j < n; ++j) {
    const int seg = j < per ? 0 : (j < 2 * per ? 1 : 2);
    r.bins[kept[j]].segment = seg;
    wsum += double(seg + 1);
  }
  double wrde = 0, seg_sum[3] = {0, 0, 0};
  int seg_n[3] = {0, 0, 0};
  for (size_t j = 0; j < n; ++j) {
    WrdeBin& b = r.bins[kept[j]];
    b.weight = double(b.segment + 1) / wsum;
    const double e = b.rel_err();
    wrde += b.weight * e;
    seg_sum[b.segment] += e;
    if (seg_n[b.segment] == 0) r.seg_z[b.segment][0] = b.z_lo;
    r.seg_z[b.segment][1] = b.z_hi;
    ++seg_n[b.segment];
  }
  r.wrde = wrde;
  r.near = seg_n[0] ? seg_sum[0] / seg_n[0] : kNaN;
  r.medium = seg_n[1] ? seg_sum[1] / seg_n[1] : kNaN;
  r.far = seg_n[2] ? seg_sum[2] / seg_n[2] : kNaN;
  return r;
}

}  // namespace dvanet::metrics
