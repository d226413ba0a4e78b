// Disparity metrics and the WRDE (include/dvanet/metrics.hpp, docs/design.md, "Metrics"): small cases computed
// by hand (each derivation is written next to it), edge cases, and agreement with the numpy
// implementation tools/eval/wrde_numpy.py on random data (tests/data/metrics/) to 1e-9 relative.
#include <cmath>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

#include "dvanet/metrics.hpp"
#include "test_util.hpp"

namespace dm = dvanet::metrics;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// W x H disparity image filled with v.
std::vector<float> filled(int w, int h, float v) { return std::vector<float>(size_t(w) * h, v); }

dm::WrdeConfig cfg(double fb, double zmin, double zmax, double res, int min_images = 1) {
  dm::WrdeConfig c;
  c.focal = fb;
  c.baseline = 1.0;
  c.zmin = zmin;
  c.zmax = zmax;
  c.res = res;
  c.min_images = min_images;
  return c;
}

bool close_or_both_nan(double a, double b, double rel) {
  if (std::isnan(a) || std::isnan(b)) return std::isnan(a) && std::isnan(b);
  if (std::isinf(a) || std::isinf(b)) return a == b;
  return std::fabs(a - b) <= rel * std::max(std::fabs(b), 1e-300) || std::fabs(a - b) <= 1e-300;
}

// A 20-row image whose inner region (border: int(0.05*W) columns, 1 row) is split in K column bands;
// band k has ground-truth depth z[k] (f*b = fb) and estimated depth z[k] * (1 + r[k]).
void banded(int W, double fb, const std::vector<double>& z, const std::vector<double>& r, std::vector<float>* est,
            std::vector<float>* gt) {
  const int H = 20, bw = int(0.05 * W), bh = int(0.05 * H);
  *est = filled(W, H, 0.0f);
  *gt = filled(W, H, 0.0f);
  const int inner = W - 2 * bw;
  const int K = int(z.size());
  for (int y = bh; y < H - bh; ++y)
    for (int x = bw; x < W - bw; ++x) {
      const int k = (x - bw) * K / inner;
      (*gt)[size_t(y) * W + x] = float(fb / z[size_t(k)]);
      (*est)[size_t(y) * W + x] = float(fb / (z[size_t(k)] * (1.0 + r[size_t(k)])));
    }
}

}  // namespace

// ------------------------------------------------------------------------------------------------
// Disparity metrics
// ------------------------------------------------------------------------------------------------

TEST_CASE("disparity metrics: a hand-computed case") {
  // errors |est - gt| = 0.5, 1.5, 2.5, 3.5, 4.0
  const std::vector<float> gt = {10, 10, 10, 100, 50};
  const std::vector<float> est = {10.5f, 11.5f, 12.5f, 103.5f, 54.0f};
  dm::DisparityMetrics m = dm::disparity_metrics(est, gt, {});
  CHECK(m.valid_pixels == 5);
  CHECK(m.epe == doctest::Approx(12.0 / 5));  // (0.5 + 1.5 + 2.5 + 3.5 + 4) / 5 = 2.4
  CHECK(m.bad1 == doctest::Approx(0.8));      // 1.5, 2.5, 3.5, 4 > 1
  CHECK(m.bad2 == doctest::Approx(0.6));      // 2.5, 3.5, 4 > 2
  CHECK(m.bad3 == doctest::Approx(0.4));      // 3.5, 4 > 3
  CHECK(m.bad4 == 0.0);                       // 4 > 4 is false
  // D1: 3.5 px on gt 100 is 3.5 % (not > 5 %); 4 px on gt 50 is 8 % -> 1 of 5
  CHECK(m.d1 == doctest::Approx(0.2));

  // the mask drops the last pixel: errors 0.5, 1.5, 2.5, 3.5
  m = dm::disparity_metrics(est, gt, std::vector<uint8_t>{1, 1, 1, 1, 0});
  CHECK(m.valid_pixels == 4);
  CHECK(m.epe == doctest::Approx(2.0));
  CHECK(m.bad1 == doctest::Approx(0.75));
  CHECK(m.bad2 == doctest::Approx(0.5));
  CHECK(m.bad3 == doctest::Approx(0.25));
  CHECK(m.bad4 == 0.0);
  CHECK(m.d1 == 0.0);
}

TEST_CASE("disparity metrics: validity, empty masks, sizes, negative and zero estimates") {
  // 0.1 < gt < 192, finite
  const std::vector<float> gt = {0.0f, 0.1f, 0.11f, 191.9f, 192.0f, INFINITY, NAN, 5.0f};
  const auto v = dm::valid_mask(gt, 192);
  CHECK(v == std::vector<uint8_t>{0, 0, 1, 1, 0, 0, 0, 1});
  CHECK(dm::valid_mask(gt, 0) == std::vector<uint8_t>{0, 0, 1, 1, 1, 0, 0, 1});  // no upper bound
  const std::vector<uint8_t> extra = {1, 1, 1, 0, 1, 1, 1, 1};
  CHECK(dm::valid_mask(gt, 192, &extra) == std::vector<uint8_t>{0, 0, 1, 0, 0, 0, 0, 1});

  // every pixel invalid: NaN figures, no crash
  const std::vector<float> g0 = {0, 0, 0};
  const auto m0 = dm::disparity_metrics(std::vector<float>{1, 2, 3}, g0, dm::valid_mask(g0, 192));
  CHECK(m0.valid_pixels == 0);
  CHECK(std::isnan(m0.epe));
  CHECK(std::isnan(m0.bad2));
  CHECK(std::isnan(m0.d1));

  // est 0 and negative are plain errors: |0 - 10| = 10, |-2 - 10| = 12 -> EPE 11, all > 4 px, D1 1
  const auto mn = dm::disparity_metrics(std::vector<float>{0, -2}, std::vector<float>{10, 10}, {});
  CHECK(mn.epe == doctest::Approx(11.0));
  CHECK(mn.bad4 == 1.0);
  CHECK(mn.d1 == 1.0);

  CHECK_THROWS_AS(dm::disparity_metrics(std::vector<float>{1}, std::vector<float>{1, 2}, {}), dvanet::InputError);
  CHECK_THROWS_AS(dm::disparity_metrics(std::vector<float>{1, 2}, std::vector<float>{1, 2}, std::vector<uint8_t>{1}),
                  dvanet::InputError);
}

TEST_CASE("disparity accumulator: mean over images (the original's convention) and pooled pixels") {
  dm::DisparityAccumulator acc;
  // image A: errors 0.5, 1.5, 2.5, 3.5, 4.0 (EPE 2.4, >1 px 0.8); image B: one pixel, error 0
  acc.add(dm::disparity_metrics(std::vector<float>{10.5f, 11.5f, 12.5f, 103.5f, 54.0f},
                                std::vector<float>{10, 10, 10, 100, 50}, {}));
  acc.add(dm::disparity_metrics(std::vector<float>{7}, std::vector<float>{7}, {}));
  // image C has no valid pixel: skipped, not a zero
  acc.add(dm::disparity_metrics(std::vector<float>{7}, std::vector<float>{0}, std::vector<uint8_t>{0}));
  CHECK(acc.images() == 2);
  CHECK(acc.skipped() == 1);
  const auto mean = acc.mean();
  CHECK(mean.epe == doctest::Approx((2.4 + 0.0) / 2));  // 1.2
  CHECK(mean.bad1 == doctest::Approx((0.8 + 0.0) / 2));
  CHECK(mean.d1 == doctest::Approx((0.2 + 0.0) / 2));
  CHECK(mean.valid_pixels == 6);
  const auto pooled = acc.pooled();
  CHECK(pooled.epe == doctest::Approx(12.0 / 6));  // all 6 pixels as one set
  CHECK(pooled.bad1 == doctest::Approx(4.0 / 6));
  CHECK(pooled.d1 == doctest::Approx(1.0 / 6));
}

// ------------------------------------------------------------------------------------------------
// WRDE by hand
// ------------------------------------------------------------------------------------------------

TEST_CASE("WRDE: one image, one bin, the border crop and the inclusive upper edge") {
  // 20 x 20, f*b = 100: gt d = 10 -> z = 10; est d = 8 -> z = 12.5, relative error 2.5 / 10 = 25 %.
  // Bins of 10 over [0, 30]: (0,10], (10,20], (20,30]; z = 10 falls in the FIRST (upper edge inclusive).
  // Border: int(0.05 * 20) = 1 row/column on every side -> the inner 18 x 18 = 324 pixels count.
  std::vector<float> gt = filled(20, 20, 10.0f), est = filled(20, 20, 8.0f);
  // the border ring gets a wild estimate that must not count
  for (int y = 0; y < 20; ++y)
    for (int x = 0; x < 20; ++x)
      if (x == 0 || y == 0 || x == 19 || y == 19) est[size_t(y) * 20 + x] = 1000.0f;
  dm::WrdeAccumulator acc(cfg(100, 0, 30, 10));
  CHECK(acc.bins() == 3);
  acc.add(est, gt, 20, 20);
  const auto r = acc.result();
  REQUIRE(r.bins.size() == 3);
  CHECK(r.bins[0].images == 1);
  CHECK(r.bins[1].images == 0);
  CHECK(r.bins[0].rel_err() == doctest::Approx(25.0));
  CHECK(std::isnan(r.bins[1].rel_err()));  // empty bin
  CHECK(r.bins[0].z_lo == 0.0);
  CHECK(r.bins[0].z_hi == 10.0);
  CHECK(r.bins[0].z_centre == 5.0);
  // one kept bin < 3 segments: n/3 = 0 near, 0 medium, the one bin is "far", weight 3/3 = 1
  CHECK(r.kept_bins == 1);
  CHECK(r.bins[0].segment == 2);
  CHECK(r.bins[0].weight == doctest::Approx(1.0));
  CHECK(r.wrde == doctest::Approx(25.0));
  CHECK(std::isnan(r.near));
  CHECK(std::isnan(r.medium));
  CHECK(r.far == doctest::Approx(25.0));
  CHECK(r.seg_z[2][0] == 0.0);
  CHECK(r.seg_z[2][1] == 10.0);
  CHECK(std::isnan(r.seg_z[0][0]));
}

TEST_CASE("WRDE: six bins make three segments of two, weights 1/2/3 normalized") {
  // f*b = 120, bins of 1 over [0, 6]. Six column bands at depths 0.5, 1.5, ..., 5.5 (one per bin)
  // with relative errors 1 %, 2 %, ..., 6 %. W = 66: border int(3.3) = 3 columns -> 60 inner columns,
  // 10 per band, x 18 rows = 180 pixels per band (> 10).
  // n = 6 kept bins, n/3 = 2: near = {1, 2}, medium = {3, 4}, far = {5, 6}.
  // weights 1,1,2,2,3,3 (sum 12): WRDE = (1 + 2 + 2*(3 + 4) + 3*(5 + 6)) / 12 = 50 / 12 %.
  std::vector<float> est, gt;
  banded(66, 120, {0.5, 1.5, 2.5, 3.5, 4.5, 5.5}, {0.01, 0.02, 0.03, 0.04, 0.05, 0.06}, &est, &gt);
  dm::WrdeAccumulator acc(cfg(120, 0, 6, 1));
  acc.add(est, gt, 66, 20);
  const auto r = acc.result();
  CHECK(r.kept_bins == 6);
  for (int k = 0; k < 6; ++k) {
    CHECK(r.bins[size_t(k)].images == 1);
    // float32 disparities: the relative error is (1 + r) up to ~1e-7
    CHECK(r.bins[size_t(k)].rel_err() == doctest::Approx(k + 1.0).epsilon(1e-5));
    CHECK(r.bins[size_t(k)].segment == k / 2);
    CHECK(r.bins[size_t(k)].weight == doctest::Approx((k / 2 + 1) / 12.0));
  }
  CHECK(r.wrde == doctest::Approx(50.0 / 12).epsilon(1e-5));
  CHECK(r.near == doctest::Approx(1.5).epsilon(1e-5));
  CHECK(r.medium == doctest::Approx(3.5).epsilon(1e-5));
  CHECK(r.far == doctest::Approx(5.5).epsilon(1e-5));
  CHECK(r.seg_z[0][0] == 0.0);
  CHECK(r.seg_z[0][1] == 2.0);
  CHECK(r.seg_z[1][0] == 2.0);
  CHECK(r.seg_z[1][1] == 4.0);
  CHECK(r.seg_z[2][0] == 4.0);
  CHECK(r.seg_z[2][1] == 6.0);
}

TEST_CASE("WRDE: the remainder joins the far segment; fewer bins than segments are all far") {
  // Seven bins with 1..7 %: n/3 = 2 -> near {1,2}, medium {3,4}, far {5,6,7};
  // weights 1,1,2,2,3,3,3 (sum 15): WRDE = (3 + 2*7 + 3*18) / 15 = 71 / 15 %; far mean 6.
  // W = 91: border int(4.55) = 4 -> 83 inner columns, bands of 11 or 12 columns.
  std::vector<float> est, gt;
  banded(91, 120, {0.5, 1.5, 2.5, 3.5, 4.5, 5.5, 6.5}, {0.01, 0.02, 0.03, 0.04, 0.05, 0.06, 0.07}, &est, &gt);
  dm::WrdeAccumulator acc(cfg(120, 0, 7, 1));
  acc.add(est, gt, 91, 20);
  auto r = acc.result();
  CHECK(r.kept_bins == 7);
  CHECK(r.bins[4].segment == 2);
  CHECK(r.bins[6].segment == 2);
  CHECK(r.wrde == doctest::Approx(71.0 / 15).epsilon(1e-5));
  CHECK(r.near == doctest::Approx(1.5).epsilon(1e-5));
  CHECK(r.medium == doctest::Approx(3.5).epsilon(1e-5));
  CHECK(r.far == doctest::Approx(6.0).epsilon(1e-5));

  // Two bins (1 %, 2 %): n/3 = 0, both far with equal weights -> WRDE = mean = 1.5 %.
  banded(66, 120, {0.5, 1.5}, {0.01, 0.02}, &est, &gt);
  dm::WrdeAccumulator two(cfg(120, 0, 6, 1));
  two.add(est, gt, 66, 20);
  r = two.result();
  CHECK(r.kept_bins == 2);
  CHECK(r.wrde == doctest::Approx(1.5).epsilon(1e-5));
  CHECK(std::isnan(r.near));
  CHECK(std::isnan(r.medium));
  CHECK(r.far == doctest::Approx(1.5).epsilon(1e-5));
  CHECK(r.bins[0].weight == doctest::Approx(0.5));
}

TEST_CASE("WRDE: more than 10 pixels per image and bin, at least 10 images per bin") {
  // 20 x 20, f*b = 120, bins of 1 over [0, 4]; gt 0 (invalid) except: 10 pixels at z = 1.5 (bin 1)
  // and 11 pixels at z = 2.5 (bin 2), all inside the crop. 10 is not "more than 10": bin 1 gets no
  // image, bin 2 one.
  std::vector<float> gt = filled(20, 20, 0.0f), est = filled(20, 20, 1.0f);
  for (int i = 0; i < 10; ++i) gt[size_t(2 * 20 + 2 + i)] = float(120 / 1.5);
  for (int i = 0; i < 11; ++i) gt[size_t(5 * 20 + 2 + i)] = float(120 / 2.5);
  dm::WrdeAccumulator acc(cfg(120, 0, 4, 1));
  acc.add(est, gt, 20, 20);
  auto r = acc.result();
  CHECK(r.bins[1].images == 0);
  CHECK(r.bins[2].images == 1);
  CHECK(r.kept_bins == 1);

  // Ten images: bin 1 (z = 1.5) in all ten with relative error (i + 1) %, bin 3 (z = 3.5) in nine.
  // min_images 10: bin 1 kept with the mean over images (1 + ... + 10) / 10 = 5.5 %, bin 3 dropped.
  dm::WrdeAccumulator ten(cfg(120, 0, 4, 1, 10));
  for (int i = 0; i < 10; ++i) {
    std::vector<float> e2, g2;
    if (i < 9) banded(66, 120, {1.5, 3.5}, {0.01 * (i + 1), 0.5}, &e2, &g2);
    else banded(66, 120, {1.5, 1.5}, {0.01 * (i + 1), 0.01 * (i + 1)}, &e2, &g2);
    ten.add(e2, g2, 66, 20);
  }
  r = ten.result();
  CHECK(r.images == 10);
  CHECK(r.bins[1].images == 10);
  CHECK(r.bins[3].images == 9);
  CHECK(r.bins[1].kept);
  CHECK_FALSE(r.bins[3].kept);
  CHECK(r.kept_bins == 1);
  CHECK(r.wrde == doctest::Approx(5.5).epsilon(1e-5));
  CHECK(r.bins[3].weight == 0.0);
  CHECK(r.bins[3].segment == -1);
}

TEST_CASE("WRDE: a bin averages per-image means, not pixels") {
  // Image A: the whole inner region at z = 1.5 with 10 % error (18 x 18 = 324 pixels).
  // Image B: 20 pixels at z = 1.5 with 40 % error. Bin = (10 + 40) / 2 = 25 % (pooled would be 11.7 %).
  std::vector<float> ea, ga;
  banded(20, 120, {1.5}, {0.10}, &ea, &ga);
  std::vector<float> gb = filled(20, 20, 0.0f), eb = filled(20, 20, 0.0f);
  for (int i = 0; i < 20; ++i) {
    gb[size_t(3 * 20 + 1 + i % 18) + size_t(i / 18) * 20] = float(120 / 1.5);
    eb[size_t(3 * 20 + 1 + i % 18) + size_t(i / 18) * 20] = float(120 / (1.5 * 1.4));
  }
  dm::WrdeAccumulator acc(cfg(120, 0, 4, 1, 2));
  acc.add(ea, ga, 20, 20);
  acc.add(eb, gb, 20, 20);
  const auto r = acc.result();
  CHECK(r.bins[1].images == 2);
  CHECK(r.wrde == doctest::Approx(25.0).epsilon(1e-5));
}

TEST_CASE("WRDE: all pixels invalid, no surviving bin, tiny images, zero and negative estimates, doffs") {
  // all invalid: no bin, WRDE NaN (the note in dvanet_eval explains --min-images)
  dm::WrdeAccumulator none(cfg(120, 0, 4, 1));
  none.add(filled(20, 20, 5.0f), filled(20, 20, 0.0f), 20, 20);
  auto r = none.result();
  CHECK(r.images == 1);
  CHECK(r.kept_bins == 0);
  CHECK(std::isnan(r.wrde));
  CHECK(std::isnan(r.near));
  CHECK(std::isnan(r.far));

  // a single image with the paper's min_images = 10: nothing survives
  dm::WrdeAccumulator single(cfg(100, 0, 30, 10, 10));
  single.add(filled(20, 20, 8.0f), filled(20, 20, 10.0f), 20, 20);
  CHECK(single.result().kept_bins == 0);
  CHECK(single.result().bins[0].images == 1);

  // 19 x 19: int(0.05 * 19) = 0 and the original's slice a[0:-0] is empty -> no pixel counts
  dm::WrdeAccumulator tiny(cfg(100, 0, 30, 10));
  tiny.add(filled(19, 19, 8.0f), filled(19, 19, 10.0f), 19, 19);
  CHECK(tiny.result().bins[0].images == 0);
  // border 0: no crop at all
  dm::WrdeConfig nb = cfg(100, 0, 30, 10);
  nb.border = 0;
  dm::WrdeAccumulator nob(nb);
  nob.add(filled(19, 19, 8.0f), filled(19, 19, 10.0f), 19, 19);
  CHECK(nob.result().wrde == doctest::Approx(25.0));

  // est = 0: z_est = 120 / 0 = inf -> infinite relative error, infinite WRDE (as the original)
  dm::WrdeAccumulator zero(cfg(120, 0, 4, 1));
  zero.add(filled(20, 20, 0.0f), filled(20, 20, 80.0f), 20, 20);  // z_gt = 1.5
  r = zero.result();
  CHECK(std::isinf(r.wrde));
  CHECK(zero.nonpositive_estimates() == 324);
  // est = -80: z_est = -1.5, |-1.5 - 1.5| / 1.5 = 200 %
  dm::WrdeAccumulator neg(cfg(120, 0, 4, 1));
  neg.add(filled(20, 20, -80.0f), filled(20, 20, 80.0f), 20, 20);
  CHECK(neg.result().wrde == doctest::Approx(200.0));
  CHECK(neg.nonpositive_estimates() == 324);
  // doffs 20: gt d = 60 -> z = 120 / 80 = 1.5; est 0 -> z = 120 / 20 = 6: 300 %, finite
  dm::WrdeConfig cd = cfg(120, 0, 4, 1);
  cd.doffs = 20;
  dm::WrdeAccumulator dof(cd);
  dof.add(filled(20, 20, 0.0f), filled(20, 20, 60.0f), 20, 20);
  CHECK(dof.result().bins[1].images == 1);
  CHECK(dof.result().wrde == doctest::Approx(300.0));
  CHECK(dof.nonpositive_estimates() == 0);
  // gt exactly at the 0.1 threshold does not count; non-finite gt never does
  dm::WrdeAccumulator thr(cfg(1, 0, 100, 1));
  thr.add(filled(20, 20, 0.1f), filled(20, 20, 0.1f), 20, 20);
  CHECK(thr.result().kept_bins == 0);
  dm::WrdeAccumulator inf(cfg(120, 0, 4, 1));
  inf.add(filled(20, 20, 1.0f), filled(20, 20, INFINITY), 20, 20);
  CHECK(inf.result().kept_bins == 0);
}

TEST_CASE("WRDE: bins as the original counts them, per-image cameras, merge, bad configurations") {
  // int((8 - 2) / 0.15) = int(40.000000000000007) = 40; int((50 - 7) / 0.4) = int(107.5) = 107
  CHECK(cfg(1, 2, 8, 0.15).bins() == 40);
  CHECK(cfg(1, 7, 50, 0.4).bins() == 107);
  CHECK(cfg(1, 7, 50, 0.15).bins() == 286);
  dm::WrdeAccumulator k(cfg(1, 7, 50, 0.4));
  CHECK(k.edges().size() == 108);
  CHECK(k.edges().front() == 7.0);
  CHECK(k.edges().back() == doctest::Approx(7 + 107 * 0.4));

  // a per-image camera equal to the configuration's gives the same result
  std::vector<float> est, gt;
  banded(66, 120, {0.5, 1.5, 2.5}, {0.01, 0.02, 0.03}, &est, &gt);
  dm::WrdeAccumulator a(cfg(120, 0, 6, 1)), b(cfg(999, 0, 6, 1));
  a.add(est, gt, 66, 20);
  b.add(est.data(), gt.data(), 66, 20, dm::DepthCamera{120, 1, 0});
  CHECK(a.result().wrde == b.result().wrde);
  CHECK_THROWS_AS(b.add(est.data(), gt.data(), 66, 20, dm::DepthCamera{0, 1, 0}), dvanet::InputError);

  // merge == adding everything to one accumulator
  dm::WrdeAccumulator m1(cfg(120, 0, 6, 1, 2)), m2(cfg(120, 0, 6, 1, 2)), all(cfg(120, 0, 6, 1, 2));
  std::vector<float> e2, g2;
  banded(66, 120, {1.5, 3.5}, {0.05, 0.07}, &e2, &g2);
  m1.add(est, gt, 66, 20);
  m2.add(e2, g2, 66, 20);
  all.add(est, gt, 66, 20);
  all.add(e2, g2, 66, 20);
  m1.merge(m2);
  CHECK(m1.result().wrde == doctest::Approx(all.result().wrde));
  CHECK(m1.images() == 2);
  CHECK_THROWS_AS(m1.merge(dm::WrdeAccumulator(cfg(120, 0, 6, 2))), dvanet::InputError);

  auto bad = [](dm::WrdeConfig c, const char* what) {
    try {
      dm::WrdeAccumulator x(c);
      FAIL("no exception for " << what);
    } catch (const dvanet::InputError& e) {
      CHECK(std::string(e.what()).find(what) != std::string::npos);
    }
  };
  bad(cfg(0, 0, 6, 1), "focal");
  dm::WrdeConfig c = cfg(1, 0, 6, 1);
  c.baseline = -1;
  bad(c, "baseline");
  bad(cfg(1, 0, 6, 0), "res");
  bad(cfg(1, 5, 5, 1), "zmax");
  bad(cfg(1, -1, 5, 1), "zmin");
  bad(cfg(1, 0, 0.5, 1), "no bin");
  c = cfg(1, 0, 6, 1);
  c.border = 0.5;
  bad(c, "border");
  bad(cfg(1, 0, 6, 1, 0), "min_images");
  CHECK_THROWS_AS(a.add(est, gt, 0, 20), dvanet::InputError);
  CHECK_THROWS_AS(a.add(est, gt, 65, 20), dvanet::InputError);
}

// ------------------------------------------------------------------------------------------------
// Agreement with the numpy implementation
// ------------------------------------------------------------------------------------------------

namespace {

double expected(const std::string& dir, const std::string& key) {
  const std::string v = dvt::param(dvt::data_path("metrics/" + dir + "/expected.txt"), key);
  if (v == "nan") return kNaN;
  return std::stod(v);
}
double par(const std::string& dir, const std::string& key) {
  return std::stod(dvt::param(dvt::data_path("metrics/" + dir + "/params.txt"), key));
}

}  // namespace

TEST_CASE("WRDE and disparity metrics agree with tools/eval/wrde_numpy.py to 1e-9 relative") {
  for (const std::string c : {"kitti_like", "middlebury_like", "few_bins"}) {
    INFO("case " << c << " (regenerate: /usr/bin/python3 tools/eval/wrde_numpy.py)");
    std::vector<int64_t> se, sg, sc;
    const auto est = dvanet::io::read_npy_f32(dvt::data_path("metrics/" + c + "/est.npy"), &se);
    const auto gt = dvanet::io::read_npy_f32(dvt::data_path("metrics/" + c + "/gt.npy"), &sg);
    const auto curve = dvanet::io::read_npy(dvt::data_path("metrics/" + c + "/curve.npy"));
    REQUIRE(se.size() == 3);
    REQUIRE(se == sg);
    const int N = int(se[0]), H = int(se[1]), W = int(se[2]);
    dm::WrdeConfig wc;
    wc.focal = par(c, "focal");
    wc.baseline = par(c, "baseline");
    wc.doffs = par(c, "doffs");
    wc.zmin = par(c, "zmin");
    wc.zmax = par(c, "zmax");
    wc.res = par(c, "res");
    wc.min_images = int(par(c, "min_images"));
    wc.min_pixels = int(par(c, "min_pixels"));
    wc.border = par(c, "border");
    const double max_disp = par(c, "max_disp");
    dm::WrdeAccumulator acc(wc);
    dm::DisparityAccumulator disp;
    const size_t plane = size_t(H) * W;
    for (int i = 0; i < N; ++i) {
      const std::vector<float> e(est.begin() + i * plane, est.begin() + (i + 1) * plane);
      const std::vector<float> g(gt.begin() + i * plane, gt.begin() + (i + 1) * plane);
      acc.add(e, g, W, H);
      disp.add(dm::disparity_metrics(e, g, dm::valid_mask(g, max_disp)));
    }
    const auto r = acc.result();
    const double tol = 1e-9;
    CHECK(r.kept_bins == int(expected(c, "kept_bins")));
    CHECK(close_or_both_nan(r.wrde, expected(c, "wrde"), tol));
    CHECK(close_or_both_nan(r.near, expected(c, "near"), tol));
    CHECK(close_or_both_nan(r.medium, expected(c, "medium"), tol));
    CHECK(close_or_both_nan(r.far, expected(c, "far"), tol));
    REQUIRE(curve.shape.size() == 2);
    REQUIRE(curve.shape[0] == int64_t(r.bins.size()));
    REQUIRE(curve.shape[1] == 6);
    for (size_t b = 0; b < r.bins.size(); ++b) {
      const double* row = curve.data.data() + b * 6;
      INFO("bin " << b);
      CHECK(r.bins[b].z_lo == doctest::Approx(row[0]).epsilon(1e-12));
      CHECK(r.bins[b].z_hi == doctest::Approx(row[1]).epsilon(1e-12));
      CHECK(r.bins[b].images == int(row[4]));
      CHECK(int(r.bins[b].kept) == int(row[5]));
      CHECK(close_or_both_nan(r.bins[b].rel_err(), row[3], tol));
    }
    const auto m = disp.mean();
    const auto p = disp.pooled();
    CHECK(m.valid_pixels == uint64_t(expected(c, "valid_pixels")));
    CHECK(close_or_both_nan(m.epe, expected(c, "epe"), tol));
    CHECK(close_or_both_nan(m.bad1, expected(c, "bad1"), tol));
    CHECK(close_or_both_nan(m.bad2, expected(c, "bad2"), tol));
    CHECK(close_or_both_nan(m.bad3, expected(c, "bad3"), tol));
    CHECK(close_or_both_nan(m.bad4, expected(c, "bad4"), tol));
    CHECK(close_or_both_nan(m.d1, expected(c, "d1"), tol));
    CHECK(close_or_both_nan(p.epe, expected(c, "pooled_epe"), tol));
    CHECK(close_or_both_nan(p.bad1, expected(c, "pooled_bad1"), tol));
    CHECK(close_or_both_nan(p.bad2, expected(c, "pooled_bad2"), tol));
    CHECK(close_or_both_nan(p.bad3, expected(c, "pooled_bad3"), tol));
    CHECK(close_or_both_nan(p.bad4, expected(c, "pooled_bad4"), tol));
    CHECK(close_or_both_nan(p.d1, expected(c, "pooled_d1"), tol));
  }
}
