// Tiled inference under ModelOptions::max_device_memory (src/model/tiling.cpp, README "Tiles"): the
// planner and the blend weights on the host, then the bundled model on pairs that fit whole, run with
// budgets that force 2x1, 1x2 and 2x2 tiles, against the untiled run of the same model (the known
// answer). Bars are about twice the difference measured with the bundled model on PoCL and Intel's
// CPU runtime (measured values beside them); a budget below the smallest tile is refused.
//
// Can the bars fail? Planted defects, each tried once and reverted. With exact tiles (2026-12-25,
// PoCL): (a) the tiles' SE blocks on their own means instead of the whole pair's (model.cpp,
// run_network: TileRun::given_means false): 2x1 disparity mean 4.6e-6 -> 0.0085 px, depth_norm max
// 3.2e-8 -> 2.4e-4, lr-check masks 0 -> 0.24 % differ; 1x2 mean 8.2e-6 -> 0.023 px, max 3.5e-4 ->
// 2.5 px: every case fails. (b) the tiles' regressions in their own frame (TileRun::frame left
// empty): 2x1 mean 0.0044 px, 1x2 mean 0.025 px: fails. Before exact tiles: (1) tiles without the maxdisp
// lead on the left (their right-view window missing its search range): not caught at maxdisp 64,
// where the context (96 px) alone already covers the search range (left disparity mean 0.0080 ->
// 0.0070 px, right view 0.021 -> 0.020); caught by the 110 / 170 px stripes case at maxdisp 192
// (mean 0.037 -> 0.74 px, share > 1 px 1.0 -> 6.3 %; a constant 150 px plane did not catch it: the
// aggregation fills the unmatched strip in from its neighbours). (2) Blend weights that do
// not sum to 1 are caught by the host test of the weights, and would scale the disparity in every
// ramp, far beyond the seam bars (0.013..0.036 px against disparities of 10..60 px). (3) Tiles
// that do not start on multiples of 64 are caught by the host layout test.
#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

#include "dvanet/dvanet.hpp"
#include "io/outputs.hpp"
#include "io/pfm.hpp"
#include "model/model_access.hpp"
#include "model/tiling.hpp"
#include "runtime/memory_size.hpp"
#include "test_util.hpp"

using namespace dvanet;

namespace {

const std::string kModel = std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.safetensors";

ModelOptions opts(uint64_t budget = 0, int maxdisp = 64) {
  ModelOptions o{dvt::test_device_index(), kModel, maxdisp, false};
  o.max_device_memory = budget;
  return o;
}

// A real pair: a crop of the full-size Motorcycle views (tests/data/middlebury/Motorcycle).
struct Pair {
  ImageRGB8 left, right;
};
Pair motorcycle(int x0, int y0, int w, int h) {
  static const ImageRGB8 L = io::load_image_rgb8(dvt::data_path("middlebury/Motorcycle/im0.png"));
  static const ImageRGB8 R = io::load_image_rgb8(dvt::data_path("middlebury/Motorcycle/im1.png"));
  auto cut = [&](const ImageRGB8& im) {
    ImageRGB8 o{w, h, std::vector<uint8_t>(size_t(w) * h * 3)};
    for (int y = 0; y < h; ++y)
      std::copy_n(&im.data[(size_t(y0 + y) * im.width + x0) * 3], size_t(w) * 3, &o.data[size_t(y) * w * 3]);
    return o;
  };
  return {cut(L), cut(R)};
}

// The largest budget (1 MiB steps below the untiled need) whose plan has exactly tx x ty tiles.
uint64_t budget_for(Model& m, int w, int h, int tx, int ty) {
  const uint64_t whole = m.memory_needed(w, h);
  for (uint64_t b = whole - 1; b > (uint64_t(1) << 20); b -= uint64_t(1) << 20) {
    ModelAccess::set_max_device_memory(m, b);
    TilePlan p;
    try {
      p = m.tile_plan(w, h);
    } catch (const DeviceLimitError&) {
      break;
    }
    if (p.tiles_x == tx && p.tiles_y == ty) return b;
    if (p.tiles_x > tx || p.tiles_y > ty) break;
  }
  return 0;
}

struct Stats {
  double mean = 0, max = 0, over1 = 0;  // |a - b|, share of pixels > 1 (fraction)
};
Stats stats(const std::vector<float>& a, const std::vector<float>& b, const std::vector<uint8_t>* mask = nullptr) {
  Stats s;
  size_t n = 0, over = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    if (mask && !(*mask)[i]) continue;
    const double d = std::fabs(double(a[i]) - double(b[i]));
    s.mean += d;
    s.max = std::max(s.max, d);
    over += d > 1.0;
    ++n;
  }
  if (n) s.mean /= double(n), s.over1 = double(over) / double(n);
  return s;
}

// Pixels of the blend ramps (where two tiles' outputs are mixed), in the caller's frame.
std::vector<uint8_t> seam_band(const Model& m, const TilePlan& p, int w, int h) {
  int context = 0, blend = 0;
  ModelAccess::tile_params(m, &context, &blend);
  tiling::Params tp{context, blend};
  tiling::Axis ax, ay;
  REQUIRE(tiling::make_axis(p.net_width, p.tile_width, m.maxdisp(), tp, &ax));
  REQUIRE(tiling::make_axis(p.net_height, p.tile_height, 0, tp, &ay));
  REQUIRE(ax.count() == p.tiles_x);
  REQUIRE(ay.count() == p.tiles_y);
  auto ramp = [&](const tiling::Axis& a, int v) {
    for (int i = 1; i < a.count(); ++i)
      if (v >= a.kept_lo(i, context) && v < a.kept_hi(i - 1, context)) return true;
    return false;
  };
  const int top = p.net_height - h;  // the library pads at the top
  std::vector<uint8_t> band(size_t(w) * h, 0);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) band[size_t(y) * w + x] = ramp(ax, x) || ramp(ay, y + top);
  return band;
}

// Elementwise |got - want| <= atol + rtol * |want| (a NaN on either side is a mismatch), the first
// mismatch printed with its index.
void check_close(const char* what, const std::vector<float>& got, const std::vector<float>& want, double atol,
                 double rtol) {
  const auto r = dvt::allclose(got, want, atol, rtol);
  INFO(what << ": " << r.bad << " of " << got.size() << " beyond " << atol << " + " << rtol
            << " * |untiled|; max |diff| " << r.max_abs << "; " << r.first);
  CHECK(r.ok);
}

// The right view's disparity of the 2x1 lr-check case (the flipped pair's own tiling and pre-pass),
// PoCL: mean 5.0e-6, max 9.5e-5.
constexpr double RIGHT_MEAN_BAR = 1e-5, RIGHT_MAX_BAR = 2e-4;

// Tiled vs untiled on one pair: disparity, depth branch, confidence; the seam band on its own.
// `passes` >= 0: the SE means' pre-pass on the tiles' own layout with that many passes (the path of
// pairs whose feature extraction does not fit the budget whole), else the default.
struct Case {
  int tx, ty;
  double mean_bar, max_bar, seam_bar, depth_bar, conf_bar;
  int passes = -1;
};
void check_case(const Pair& pr, const Case& c, bool lr_check) {
  const int w = pr.left.width, h = pr.left.height;
  RunOptions ro;
  ro.confidence = true;
  if (lr_check) ro.lr_check = 1.0f;
  Model whole(opts());
  const Outputs u = whole.run(pr.left, pr.right, ro);
  const uint64_t budget = budget_for(whole, w, h, c.tx, c.ty);
  REQUIRE_MESSAGE(budget > 0, "no budget gives " << c.tx << "x" << c.ty << " tiles");
  Model m(opts(budget));
  if (c.passes >= 0) ModelAccess::set_mean_passes(m, c.passes, false);
  const TilePlan p = m.tile_plan(w, h, ro);
  REQUIRE(p.tiles_x == c.tx);
  REQUIRE(p.tiles_y == c.ty);
  CHECK(p.tile_bytes <= budget);
  // The SE means' pre-pass: the feature extraction of these small pairs fits whole (one exact pass).
  const ModelAccess::MeansPlan mp = ModelAccess::means_plan(m, w, h, ro);
  CHECK(mp.tiles_x == (c.passes >= 0 ? c.tx : 1));
  CHECK(mp.tiles_y == (c.passes >= 0 ? c.ty : 1));
  CHECK(mp.passes == (c.passes >= 0 ? c.passes : 1));
  CHECK(mp.bytes <= budget);
  const Outputs t = m.run(pr.left, pr.right, ro);
  // The library's own accounting: the peak of the tiled run stays within the budget.
  INFO("budget " << budget << ", tile plan " << p.tile_bytes << ", peak " << m.peak_device_bytes());
  CHECK(m.peak_device_bytes() <= budget);
  CHECK(m.peak_device_bytes() + (uint64_t(4) << 20) >= p.tile_bytes);  // the plan is what was allocated

  // With the lr-check the disparities hold +inf where invalid: compare the raw left disparities
  // where both runs kept them, and the masks' agreement.
  std::vector<uint8_t> both(size_t(w) * h, 1);
  if (lr_check)
    for (size_t i = 0; i < both.size(); ++i) both[i] = u.valid[i] && t.valid[i];
  const Stats d = stats(t.disparity, u.disparity, &both);
  MESSAGE(c.tx << "x" << c.ty << " tiles of " << p.tile_width << "x" << p.tile_height << ": disparity mean " << d.mean
                << " px, max " << d.max << ", share > 1 px " << d.over1);
  CHECK(d.mean <= c.mean_bar);
  // Elementwise, every pixel (the first mismatch printed): the bar is absolute (the differences do
  // not grow with the disparity), the relative term only float rounding.
  {
    std::vector<float> a, b;
    for (size_t i = 0; i < both.size(); ++i)
      if (both[i]) a.push_back(t.disparity[i]), b.push_back(u.disparity[i]);
    check_close("disparity", a, b, c.max_bar, 1e-6);
  }
  // The seams: the ramps themselves are no worse than the bar (no visible seam).
  const auto band = seam_band(m, p, w, h);
  std::vector<uint8_t> band_both(band.size());
  for (size_t i = 0; i < band.size(); ++i) band_both[i] = band[i] && both[i];
  const Stats s = stats(t.disparity, u.disparity, &band_both);
  MESSAGE("  seam band mean " << s.mean << " px over " << std::accumulate(band.begin(), band.end(), size_t(0)) << " px");
  CHECK(s.mean <= c.seam_bar);
  // The other outputs, blended the same way.
  const Stats z = stats(t.depth_norm, u.depth_norm), cf = stats(t.confidence, u.confidence);
  MESSAGE("  depth_norm mean " << z.mean << " max " << z.max << "; confidence mean " << cf.mean << " max " << cf.max);
  check_close("depth_norm", t.depth_norm, u.depth_norm, c.depth_bar, 0.0);
  CHECK(cf.mean <= c.conf_bar);
  if (lr_check) {
    // Validity is not blended: it is recomputed from the blended disparities of both views, so it
    // agrees with the untiled mask except where the disparities differ near the 1 px threshold.
    size_t differ = 0;
    for (size_t i = 0; i < both.size(); ++i) differ += u.valid[i] != t.valid[i];
    const double share = double(differ) / double(both.size());
    MESSAGE("  lr-check masks differ at " << share * 100 << " % of pixels");
    CHECK(share <= 1e-4);  // measured 0 (with each tile's own SE means: 0.27 %)
    const Stats dr = stats(t.disparity_right, u.disparity_right);
    MESSAGE("  right view's disparity mean " << dr.mean << " px, max " << dr.max);
    CHECK(dr.mean <= RIGHT_MEAN_BAR);  // the flipped pair's own tiling and pre-pass
    check_close("right view's disparity", t.disparity_right, u.disparity_right, RIGHT_MAX_BAR, 1e-6);
  }
}

}  // namespace

TEST_CASE("tiles: axis layouts and blend weights (host)") {
  const tiling::Params p{96, 32};
  tiling::Axis a;
  // One tile only when it is the whole axis.
  CHECK(tiling::make_axis(512, 512, 192, p, &a));
  CHECK(a.count() == 1);
  CHECK_FALSE(tiling::make_axis(512, 544, 192, p, &a));
  // Too small for its lead (maxdisp) + 2 x context + blend + one alignment step.
  CHECK_FALSE(tiling::make_axis(1024, 448, 192, p, &a));
  CHECK(tiling::make_axis(1024, 512, 192, p, &a));
  for (int L : {384, 416, 768, 1248, 2176})
    for (int lead : {0, 64, 192})
      for (int T = L - 64; T >= 32; T -= 64) {
        if (!tiling::make_axis(L, T, lead, p, &a)) continue;
        INFO("L " << L << " T " << T << " lead " << lead);
        REQUIRE(a.count() >= 2);
        CHECK(a.starts.front() == 0);
        CHECK(a.starts.back() + T == L);
        for (int i = 0; i < a.count(); ++i) {
          CHECK(a.starts[size_t(i)] % tiling::kAlign == 0);
          // Inner kept regions keep the lead and the context inside the tile's input.
          CHECK(a.kept_lo(i, p.context) >= a.starts[size_t(i)] + (i ? lead + p.context : 0));
          CHECK(a.kept_hi(i, p.context) <= a.starts[size_t(i)] + T - (i + 1 < a.count() ? p.context : 0));
          if (i) CHECK(a.kept_hi(i - 1, p.context) - a.kept_lo(i, p.context) >= p.blend);
        }
        // The SE means' share windows partition the axis at multiples of 16, each inside its tile's
        // kept region (where the tile's features are the whole frame's).
        int next = 0;
        for (int i = 0; i < a.count(); ++i) {
          int lo = 0, hi = 0;
          tiling::share_window(a, i, p.context, &lo, &hi);
          const int s0 = a.starts[size_t(i)];
          INFO("share window of tile " << i << ": [" << lo + s0 << ", " << hi + s0 << ")");
          CHECK(lo + s0 == next);
          CHECK((lo + s0) % 16 == 0);
          CHECK(lo + s0 >= a.kept_lo(i, p.context));
          CHECK(hi + s0 <= a.kept_hi(i, p.context));
          CHECK(hi > lo);
          next = hi + s0;
        }
        CHECK(next == L);
        // The weights of all tiles sum to 1 at every sample, full and quarter resolution, and each
        // is 0 outside its tile's kept region.
        for (int f : {1, 4}) {
          std::vector<double> sum(size_t(L / f), 0.0);
          int outside = -1, not_one = -1;  // the first sample that breaks each rule
          for (int i = 0; i < a.count(); ++i) {
            const auto w = tiling::axis_weights(a, i, p.context, f);
            for (int s = 0; s < L / f; ++s) {
              sum[size_t(s)] += w[size_t(s)];
              const double c = (s + 0.5) * f;
              if ((c < a.kept_lo(i, p.context) || c >= a.kept_hi(i, p.context)) && w[size_t(s)] != 0.0f && outside < 0)
                outside = s;
            }
          }
          for (int s = 0; s < L / f; ++s)
            if (std::fabs(sum[size_t(s)] - 1.0) > 1e-6 && not_one < 0) not_one = s;
          INFO("factor " << f << ": weight outside its kept region at sample " << outside << ", sum != 1 at sample "
                         << not_one << (not_one >= 0 ? " (sum " + std::to_string(sum[size_t(not_one)]) + ")" : ""));
          CHECK(outside < 0);
          CHECK(not_one < 0);
        }
      }
  // The planner keeps every tile within the budget and picks the least total area.
  const tiling::NeedFn need = [](int h, int w) { return uint64_t(h) * w; };
  tiling::Layout best, least;
  REQUIRE(tiling::plan(384, 1024, 64, 200000, need, p, &best, &least));
  CHECK(best.tile_bytes <= 200000);
  CHECK(best.tiles() >= 2);
  CHECK(least.tile_bytes <= best.tile_bytes);
  CHECK_FALSE(tiling::plan(384, 1024, 64, 1000, need, p, &best, &least));
}

TEST_CASE("tiles: no budget, or a pair that fits, runs whole; the CLI's budget spellings") {
  Model m(opts());
  TilePlan p = m.tile_plan(256, 128);
  CHECK_FALSE(p.tiled());
  CHECK(p.budget == 0);
  CHECK(p.untiled_bytes == m.memory_needed(256, 128));
  Model b(opts(uint64_t(1) << 30));
  p = b.tile_plan(256, 128);
  CHECK_FALSE(p.tiled());
  CHECK(p.budget == uint64_t(1) << 30);
  CHECK(rt::parse_memory_size("512M", "x") == uint64_t(512) << 20);
  CHECK(rt::parse_memory_size("1.5GiB", "x") == uint64_t(3) << 29);
  CHECK(rt::parse_memory_size("2g", "x") == uint64_t(2) << 30);
  CHECK(rt::parse_memory_size("1000", "x") == 1000u);
  CHECK(rt::parse_memory_size("64kb", "x") == 65536u);
  for (const char* bad : {"", "0", "0.0001", "1.5", "-1G", "1e9", "G", "1GG", "1 G", "1.2.3M", "2P", "0x10", "inf"})
    CHECK_THROWS_WITH_AS(rt::parse_memory_size(bad, "--max-memory"), doctest::Contains("--max-memory"), InputError);
}

TEST_CASE("tiles: a budget below the smallest tile is refused naming the budget and the tile's need") {
  Model m(opts(uint64_t(48) << 20));  // the bundled weights alone take about 42 MiB
  const auto s = dvt::layered_scene(448, 384, 8, 24, 100, 300, 100, 300);
  try {
    m.run(s.left, s.right);
    FAIL("no exception");
  } catch (const DeviceLimitError& e) {
    const std::string msg = e.what();
    INFO(msg);
    CHECK(msg.find("a 448x384 pair at maxdisp 64 needs ") != std::string::npos);
    CHECK(msg.find("its smallest tile (") != std::string::npos);
    CHECK(msg.find("above the memory budget of 48 MiB") != std::string::npos);
  }
  CHECK_THROWS_AS(m.tile_plan(448, 384), DeviceLimitError);
}

// Measured with exact tiles (the whole pair's SE means, the regressions at the frame's positions)
// on PoCL 3.1 and Intel's CPU runtime (AMD EPYC, 2 cores; the bundled model, context 96, blend 32);
// each bar about twice the larger: {tiles x, y, disparity mean px, disparity |diff| everywhere px,
// seam-band mean px, depth_norm |diff| everywhere, confidence mean, passes}.
//   2x1, 448x128 (tiles 384x128), lr-check: PoCL mean 4.6e-6, max 8.4e-5, seam 1.3e-5, depth_norm
//        max 3.2e-8, confidence mean 2.4e-7; lr-check masks identical; right view mean 5.0e-6
//   1x2, 160x384 (tiles 160x320): PoCL mean 8.2e-6, max 3.5e-4, seam 3.6e-5, depth 3.5e-8, conf 5.6e-7
//   2x2, 448x384 (tiles 384x320): PoCL mean 1.7e-4, max 0.377, seam 5.9e-4, depth 3.4e-8, conf 1.1e-5
// Intel's runtime: the same to 2 digits (2x1 mean 4.56e-6, 2x2 max 0.377). No pixel differs by 1 px.
// Before (each tile its own SE means and upsampling): 2x1 mean 0.0080, max 0.128; 1x2 mean 0.041,
// max 3.58, 1.02 % > 1 px; 2x2 mean 0.029, max 4.47, 0.51 % > 1 px; depth_norm max 2.3e-4..3.3e-4. What remains is the 3D aggregation's reach across a cut beyond the context.
TEST_CASE("tiles: 2x1 tiles (a wide pair), with the left-right check, against the untiled run") {
  check_case(motorcycle(150, 200, 448, 128), {2, 1, 1e-5, 2e-4, 3e-5, 1e-7, 5e-7}, true);
}

TEST_CASE("tiles: 1x2 tiles (a tall pair) against the untiled run") {
  check_case(motorcycle(300, 60, 160, 384), {1, 2, 2e-5, 8e-4, 8e-5, 1e-7, 1.2e-6}, false);
}

TEST_CASE("tiles: 2x2 tiles against the untiled run") {
  check_case(motorcycle(150, 60, 448, 384), {2, 2, 4e-4, 0.8, 1.2e-3, 1e-7, 2.5e-5}, false);
}

// The pre-pass on the tiles' own 2x2 layout (as for a pair whose feature extraction does not fit the
// budget whole): the first pass with each tile's own means, the second with the first's.
// Not converged in the deep depth branch after two passes, hence the looser depth_norm bar.
//   PoCL: mean 3.8e-4, max 0.384, seam 7.5e-4, depth_norm max 1.2e-5, confidence mean 2.7e-5
TEST_CASE("tiles: 2x2 tiles, the SE means iterated over the tiles (2 passes), against the untiled run") {
  check_case(motorcycle(150, 60, 448, 384), {2, 2, 8e-4, 0.8, 1.5e-3, 2.5e-5, 5.5e-5, 2}, false);
}

// A pair whose disparity exceeds the context, at maxdisp 192 in 2x1 tiles: stripes 48 px wide at
// 110 and 170 px (left(x) = right(x - d(x)), a smoothed random texture), so no disparity can be
// inferred from a neighbouring stripe. A tile that is not the first must keep its whole search range
// (the maxdisp lead) to the left of its kept region: without it, the first d - 96 px of the second
// tile's kept output have no match inside its right view.
TEST_CASE("tiles: 110 / 170 px stripes at maxdisp 192 in 2x1 tiles (the maxdisp lead) against the untiled run") {
  constexpr int W = 704, H = 96, M = 200;  // M: texture columns left of the right view's first
  auto dgt = [](int x) { return 110 + 60 * ((x / 48) % 2); };
  std::vector<float> tex(size_t(W + M) * H);
  uint32_t st = 12345;
  for (auto& v : tex) v = float((st = st * 1664525u + 1013904223u) >> 24);
  std::vector<float> sm(tex.size(), 0.0f);  // 3x3 box blur: texture at a few pixels' scale
  for (int y = 1; y + 1 < H; ++y)
    for (int x = 1; x + 1 < W + M; ++x) {
      float a = 0;
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) a += tex[size_t(y + dy) * (W + M) + x + dx];
      sm[size_t(y) * (W + M) + x] = a / 9.0f;
    }
  Pair pr{{W, H, std::vector<uint8_t>(size_t(W) * H * 3)}, {W, H, std::vector<uint8_t>(size_t(W) * H * 3)}};
  for (int y = 0; y < H; ++y)
    for (int x = 0; x < W; ++x)
      for (int c = 0; c < 3; ++c) {
        pr.right.data[(size_t(y) * W + x) * 3 + c] = uint8_t(sm[size_t(y) * (W + M) + x + M]);
        pr.left.data[(size_t(y) * W + x) * 3 + c] = uint8_t(sm[size_t(y) * (W + M) + x + M - dgt(x)]);
      }
  Model whole(opts(0, 192));
  const Outputs u = whole.run(pr.left, pr.right);
  const uint64_t budget = budget_for(whole, W, H, 2, 1);
  REQUIRE(budget > 0);
  Model m(opts(budget, 192));
  const TilePlan p = m.tile_plan(W, H);
  REQUIRE(p.tiles_x == 2);
  const Outputs t = m.run(pr.left, pr.right);
  // Where the right view holds the match (x >= 170), away from the top and bottom rows and the
  // stripes' edges: the untiled answer follows the stripes, and the tiles agree with it.
  std::vector<uint8_t> in(size_t(W) * H, 0);
  std::vector<float> err;
  for (int y = 8; y < H - 8; ++y)
    for (int x = 178; x < W - 8; ++x) {
      if (x % 48 < 8 || x % 48 >= 40) continue;
      in[size_t(y) * W + x] = 1;
      err.push_back(std::fabs(u.disparity[size_t(y) * W + x] - float(dgt(x))));
    }
  std::nth_element(err.begin(), err.begin() + long(err.size() / 2), err.end());
  const float median = err[err.size() / 2];
  const Stats d = stats(t.disparity, u.disparity, &in);
  MESSAGE("2x1 tiles of " << p.tile_width << "x" << p.tile_height << " at maxdisp 192: untiled median |error| "
                          << median << " px, tiled vs untiled mean " << d.mean << " px, max " << d.max
                          << ", share > 1 px " << d.over1);
  // Measured (PoCL 3.1, AMD EPYC with AVX-512, 2026-12-25): untiled median |error| 0.70 px; tiled vs
  // untiled mean 8.5e-4 px, max 0.263, none > 1 px (exact tiles; before: mean 0.037, max 4.4, 1.03 %
  // > 1 px). The planted defect (no lead: tiling::plan's x axis with lead 0) gave mean 0.74, max
  // 40.2, 6.3 % (with each tile's own SE means).
  CHECK(median <= 3.0f);  // the untiled run sees the stripes
  CHECK(d.mean <= 2e-3);
  CHECK(d.max <= 0.6);
  CHECK(d.over1 == 0.0);
}

// The command line: --max-memory parses sizes and refuses bad ones as a usage error (exit 2, the
// option named, nothing written); a tiled run says how it is tiled and writes every output; a
// budget below the smallest tile is a device-limit error (exit 3) before any output.
TEST_CASE("tiles: dvanet_cl --max-memory") {
  dvt::TempDir dir("dvanet_test_tiles");
  const Pair pr = motorcycle(150, 200, 448, 128);
  dvt::write_bytes(dir / "l.png", io::encode_rgb_png(pr.left));
  dvt::write_bytes(dir / "r.png", io::encode_rgb_png(pr.right));
  const std::vector<std::string> base = {"-d", dvt::test_device_arg(), "-w", kModel, "--maxdisp", "64", "-o", dir / "out"};
  auto run = [&](std::vector<std::string> extra) {
    std::vector<std::string> a = base;
    a.insert(a.end(), extra.begin(), extra.end());
    a.push_back(dir / "l.png");
    a.push_back(dir / "r.png");
    return dvt::run_process(DVANET_CLI_PATH, a, dir.path.string());
  };
  for (const char* bad : {"", "0", "lots", "1.5", "-1G", "3X", "1e9", "2P"}) {
    const auto r = run({"--max-memory", bad});
    INFO("--max-memory '" << bad << "': " << r.err);
    CHECK(r.rc == 2);
    CHECK(r.err.find("--max-memory '" + std::string(bad) + "'") != std::string::npos);
    CHECK_FALSE(std::filesystem::exists(dir / "out"));
  }
  {
    const auto r = run({"--max-memory", "48M"});
    INFO(r.err);
    CHECK(r.rc == 3);
    CHECK(r.err.find("above the memory budget of 48 MiB") != std::string::npos);
    CHECK_FALSE(std::filesystem::exists(dir / "out"));
  }
  // 100 MiB: the pair needs about 120 MiB whole (weights included), a 384x128 tile about 100.
  Model m(opts());
  const uint64_t budget = budget_for(m, 448, 128, 2, 1);
  REQUIRE(budget > 0);
  const auto r = run({"--max-memory", std::to_string(budget), "--confidence", "--calib",
                      dvt::data_path("middlebury/Motorcycle/calib.txt"), "--ply"});
  INFO(r.out << r.err);
  REQUIRE(r.rc == 0);
  CHECK(r.out.find("l: --max-memory ") != std::string::npos);
  CHECK(r.out.find(": 2x1 tiles of 384x128 (context ") != std::string::npos);
  for (const char* f : {"l_disp.pfm", "l_disp.png", "l_disp_color.png", "l_depthnorm.pfm", "l_depth.pfm", "l.ply",
                        "l_conf.pfm", "l_conf.png"})
    CHECK_MESSAGE(std::filesystem::exists(dir / ("out/" + std::string(f))), f);
  // The CLI's disparity is the library's tiled one.
  Model t(opts(budget));
  const Outputs o = t.run(pr.left, pr.right);
  const io::PfmImage pfm = io::read_pfm(dir / "out/l_disp.pfm");
  REQUIRE(pfm.data.size() == o.disparity.size());
  DVT_CHECK_CLOSE(pfm.data, o.disparity, 0.0, 0.0);  // measured: identical
}
