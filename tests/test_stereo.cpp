// Confidence, validity (min_confidence, lr_check) and scale through the public API
// (include/dvanet/dvanet.hpp; docs/design.md, "Confidence"; docs/stereo_options.md), with the bundled
// model (models/dvanet_synth.safetensors) on synthetic two-layer scenes of known disparity built by
// dvt::layered_scene (tests/test_util.hpp), plus the host-side helpers on hand-made maps. The bundled
// model may be retrained: the network-level bars are margins on behaviour (ratios, fractions), each
// with the figure measured with the model of 2026-12-18 beside it.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numeric>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "model/stereo_post.hpp"
#include "test_util.hpp"

using namespace dvanet;

namespace {

const std::string kModel = std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.safetensors";
constexpr int kW = 160, kH = 128;

ModelOptions opts(double scale = 1.0, int maxdisp = 64) {
  ModelOptions o{dvt::test_device_index(), kModel, maxdisp, false};
  o.scale = scale;
  return o;
}

// Scene of the network-level tests: background at 8 px, a rectangle at 24 px in front of it; the
// occluded background strip is x in [54, 70), y in [32, 96) (16 x 64 pixels).
dvt::LayeredScene scene(bool flat_bg = false) { return dvt::layered_scene(kW, kH, 8, 24, 70, 120, 32, 96, 3, flat_bg); }

// Pixels at least `m` px away (in x and y) from the rectangle's edges, off the image border by m.
bool away_from_edges(int x, int y, int m) {
  auto near = [&](int v, int e) { return std::abs(v - e) < m; };
  if (x < m || y < m || x >= kW - m || y >= kH - m) return false;
  const bool inside_rows = y >= 32 - m && y < 96 + m, inside_cols = x >= 54 - m && x < 120 + m;
  if (inside_rows && (near(x, 54) || near(x, 70) || near(x, 120))) return false;
  if (inside_cols && (near(y, 32) || near(y, 96))) return false;
  return true;
}

}  // namespace

TEST_CASE("post: lr_check, confidence_check and mark_invalid on hand-made maps") {
  const int W = 12, H = 2;
  // Left disparity 3 everywhere; the right view agrees (3) except at right column 6, which says 5.
  std::vector<float> dl(W * H, 3.0f), dr(W * H, 3.0f);
  dr[6] = 5.0f;
  std::vector<uint8_t> valid(W * H, 1);
  post::lr_check(dl, dr, W, H, 1.0f, valid);
  for (int x = 0; x < W; ++x) {
    INFO("x " << x);
    // x - 3 < 0: the match leaves the right view; x = 9 on row 0 reads right column 6 (|3 - 5| > 1).
    CHECK(valid[x] == (x >= 3 && x != 9 ? 1 : 0));
    CHECK(valid[W + x] == (x >= 3 ? 1 : 0));
  }
  // Threshold 2: |3 - 5| = 2 is not more than 2, valid again. Rounding: d = 2.6 at x = 2 matches
  // column round(-0.6) = -1 (outside), d = 2.4 matches column 0 (inside).
  std::vector<uint8_t> v2(W * H, 1);
  post::lr_check(dl, dr, W, H, 2.0f, v2);
  CHECK(v2[9] == 1);
  std::vector<float> d3 = dl;
  d3[2] = 2.6f, d3[W + 2] = 2.4f;
  std::vector<uint8_t> v3(W * H, 1);
  post::lr_check(d3, dr, W, H, 1.0f, v3);
  CHECK(v3[2] == 0);
  CHECK(v3[W + 2] == 1);
  // Confidence below the threshold (not equal to it) is invalid; NaN is invalid.
  std::vector<float> c = {0.1f, 0.5f, 0.9f, std::numeric_limits<float>::quiet_NaN()};
  std::vector<uint8_t> vc(4, 1);
  post::confidence_check(c, 0.5f, vc);
  CHECK(vc == std::vector<uint8_t>{0, 1, 1, 0});
  std::vector<float> d = {1, 2, 3, 4};
  post::mark_invalid(d, vc);
  CHECK(std::isinf(d[0]));
  CHECK(d[0] > 0);
  CHECK(d[1] == 2.0f);
  CHECK(std::isinf(d[3]));
  // Flips and sizes.
  CHECK(post::flip_x(std::vector<float>{1, 2, 3, 4, 5, 6}, 3, 2) == std::vector<float>{3, 2, 1, 6, 5, 4});
  CHECK(post::scaled_size(741, 0.5) == 371);
  CHECK(post::scaled_size(40, 0.5) == 32);
  // Bilinear up-sampling of a constant map times a factor is that constant times the factor.
  const auto up = post::resize_linear(std::vector<float>(4 * 3, 7.0f), 4, 3, 9, 7, 2.0f);
  REQUIRE(up.size() == 63u);
  for (float v : up) CHECK(std::fabs(v - 14.0f) <= 1e-5f);  // measured 0
}

TEST_CASE("bad RunOptions / ModelOptions::scale are refused naming the field") {
  CHECK_THROWS_WITH_AS(Model(opts(0.0)), doctest::Contains("scale"), InputError);
  CHECK_THROWS_WITH_AS(Model(opts(1.5)), doctest::Contains("scale"), InputError);
  CHECK_THROWS_WITH_AS(Model(opts(std::nan(""))), doctest::Contains("scale"), InputError);
  Model m(opts());
  const auto s = dvt::layered_scene(64, 64, 8, 8, 0, 0, 0, 0);
  RunOptions ro;
  ro.min_confidence = 1.5f;
  CHECK_THROWS_WITH_AS(m.run(s.left, s.right, ro), doctest::Contains("min_confidence"), InputError);
  ro = {};
  ro.lr_check = -1.0f;
  CHECK_THROWS_WITH_AS(m.run(s.left, s.right, ro), doctest::Contains("lr_check"), InputError);
  Model half(opts(0.5));
  ro = {};
  ro.probability = true;
  CHECK_THROWS_WITH_AS(half.run(s.left, s.right, ro), doctest::Contains("probability"), InputError);
}

TEST_CASE("confidence: errors concentrate in the least confident pixels; min_confidence marks them +inf") {
  Model m(opts());
  // The occlusion scene: the occluded strip and the depth edges are where the errors are. (On a
  // texture-less background the bundled model is confidently wrong: mean confidence 0.82 there vs
  // 0.91 on the textured rectangle, so no such bar is asserted.)
  const auto s = scene(false);
  RunOptions ro;
  ro.confidence = true;
  const Outputs out = m.run(s.left, s.right, ro);
  REQUIRE(out.confidence.size() == size_t(kW) * kH);
  CHECK(out.valid.empty());  // no criterion: no mask
  std::vector<size_t> idx(out.confidence.size());
  std::iota(idx.begin(), idx.end(), 0);
  for (float c : out.confidence) REQUIRE((c >= 0.0f && c <= 1.0f));
  std::sort(idx.begin(), idx.end(), [&](size_t a, size_t b) { return out.confidence[a] < out.confidence[b]; });
  auto mean_err = [&](size_t from, size_t to) {
    double e = 0;
    for (size_t k = from; k < to; ++k) e += std::fabs(out.disparity[idx[k]] - s.disp[idx[k]]);
    return e / double(to - from);
  };
  const size_t n = idx.size(), q = n / 4;
  const double low = mean_err(0, q), high = mean_err(n - q, n);
  // Measured: least-confident quarter 2.38 px, most-confident quarter 0.27 px (ratio 8.7).
  INFO("least-confident quarter EPE " << low << ", most-confident quarter " << high);
  CHECK(low > 4.0 * high);
  CHECK(high <= 0.6);

  // min_confidence: every pixel below it is invalid and holds +inf, the others keep their value.
  ro.min_confidence = out.confidence[idx[n / 2]];  // the median
  ro.confidence = false;  // min_confidence alone computes (and returns) the confidence too
  const Outputs mc = m.run(s.left, s.right, ro);
  REQUIRE(mc.valid.size() == n);
  REQUIRE(mc.confidence == out.confidence);
  size_t invalid = 0;
  for (size_t i = 0; i < n; ++i) {
    const bool below = mc.confidence[i] < ro.min_confidence;
    REQUIRE(mc.valid[i] == (below ? 0 : 1));
    if (below) {
      ++invalid;
      REQUIRE(std::isinf(mc.disparity[i]));
      REQUIRE(mc.disparity[i] > 0);
    } else {
      REQUIRE(mc.disparity[i] == out.disparity[i]);
    }
  }
  CHECK(invalid >= n / 2 - n / 100);  // the median splits the pixels in halves (ties aside)
  CHECK(invalid <= n / 2 + n / 100);
}

TEST_CASE("lr_check: the occluded strip beside a foreground object is invalidated, most of the rest stays") {
  Model m(opts());
  const auto s = scene();
  RunOptions ro;
  ro.lr_check = 1.0f;
  const Outputs out = m.run(s.left, s.right, ro);
  REQUIRE(out.valid.size() == size_t(kW) * kH);
  REQUIRE(out.disparity_right.size() == size_t(kW) * kH);
  size_t strip = 0, strip_bad = 0, vis = 0, vis_ok = 0;
  double right_err = 0;
  size_t right_n = 0;
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x) {
      const size_t i = size_t(y) * kW + x;
      REQUIRE(std::isinf(out.disparity[i]) == (out.valid[i] == 0));
      if (x >= 56 && x < 68 && y >= 36 && y < 92) {  // the occluded strip, 2-4 px inside its edges
        ++strip;
        strip_bad += out.valid[i] ? 0 : 1;
      }
      if (!s.occluded[i] && away_from_edges(x, y, 4) && x >= 12) {
        ++vis;
        vis_ok += out.valid[i];
      }
      // The right view's disparity: background 8, the rectangle (right columns [46, 96)) 24.
      if (y >= 36 && y < 92 && x >= 50 && x < 92) {
        right_err += std::fabs(out.disparity_right[i] - 24.0f);
        ++right_n;
      }
    }
  const double f_strip = double(strip_bad) / double(strip), f_vis = double(vis_ok) / double(vis);
  // Measured: 90.3 % of the strip invalid, 95.1 % of the visible pixels valid, right-view EPE 2.09 px.
  INFO("strip invalid " << f_strip << ", visible valid " << f_vis << ", right-view EPE " << right_err / double(right_n));
  CHECK(f_strip >= 0.6);
  CHECK(f_vis >= 0.8);
  CHECK(right_err / double(right_n) <= 4.0);
  // The left border (x < 8: the match leaves the right view) is invalid.
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < 4; ++x) CHECK(out.valid[size_t(y) * kW + x] == 0);
}

TEST_CASE("scale 0.5: a fronto-parallel textured plane gives its disparity at full resolution") {
  const int d = 20;
  const auto s = dvt::layered_scene(kW, kH, d, d, 0, 0, 0, 0, 5);
  for (double sc : {1.0, 0.5}) {
    Model m(opts(sc, 64));
    CHECK(m.maxdisp() == 64);
    CHECK(m.network_maxdisp() == 64);
    RunOptions ro;
    ro.confidence = true;
    const Outputs out = m.run(s.left, s.right, ro);
    REQUIRE(out.width == kW);
    REQUIRE(out.height == kH);
    REQUIRE(out.disparity.size() == size_t(kW) * kH);
    REQUIRE(out.confidence.size() == size_t(kW) * kH);
    REQUIRE(out.depth_norm.size() == size_t(kW) * kH);
    std::vector<double> e;
    for (int y = 8; y < kH - 8; ++y)
      for (int x = d + 8; x < kW - 8; ++x) e.push_back(std::fabs(out.disparity[size_t(y) * kW + x] - d));
    const double mean = std::accumulate(e.begin(), e.end(), 0.0) / double(e.size());
    std::sort(e.begin(), e.end());
    // Measured mean |d - 20|: 0.38 px at scale 1, 0.53 px at scale 0.5 (90th percentile 0.61 / 0.84).
    INFO("scale " << sc << ": mean |d - 20| " << mean << ", p90 " << e[e.size() * 9 / 10]);
    CHECK(mean <= 1.0);
    CHECK(e[e.size() * 9 / 10] <= 1.7);
  }
  // maxdisp stays in full-resolution pixels; the network runs at ceil(maxdisp * S / 64) * 64.
  Model m128(opts(0.5, 128));
  CHECK(m128.maxdisp() == 128);
  CHECK(m128.network_maxdisp() == 64);
  Model m192(opts(0.75, 192));
  CHECK(m192.network_maxdisp() == 192);
  CHECK(m128.memory_needed(kW, kH) < Model(opts(1.0, 128)).memory_needed(kW, kH));
}
