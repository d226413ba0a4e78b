// Tiled inference (tiling.hpp; README "Tiles").
//
// Geometry. A tile is a window [x0, x0 + tw) x [y0, y0 + th) of the whole pair's padded frame, the
// same window of both views, so it sees what the untiled network sees there, including the image
// border and the library's -1 padding where it reaches them. Tile starts are multiples of kAlign;
// all tiles of a layout have one size (one workspace, allocated once), the last one of each axis
// ending at the frame's edge. Along x a tile that is not the first keeps its output only from
// x0 + maxdisp + context on: the right view's match of left pixel x lies at x - d, d < maxdisp, so
// the disparity range is never split, and `context` more pixels cover the receptive field of the
// layers that mix neighbouring columns. Every other inner edge keeps `context` pixels. Neighbouring
// kept regions overlap by at least Params::blend pixels; across that overlap the outputs are blended
// with linear weights (a partition of unity), so no seam is left, only the small tile-to-tile
// difference spread over the ramp.
//
// Exact tiles. Two parts of the network see more than a neighbourhood: the squeeze-excitation (SE)
// blocks of the feature extraction scale channels by a mean over the whole image, and the
// regressions' align-corners upsampling maps pixel x to (n/4 - 1)/(n - 1) * x, which depends on the
// run's size n. A tile takes both from the whole frame: (1) before the tiles run, a pre-pass of the
// feature extraction alone computes the whole frame's SE means (every block's, in the order they
// run: left view, depth branch, right view), and every tile's SE blocks take them instead of their
// own (net::TileRun::given_means, ops::SEFrame). The feature extraction needs far less memory than a
// whole run (no cost volumes), so the pre-pass usually runs on the whole frame: one pass, exact. When
// even that exceeds the budget it runs on tiles of its own layout (no maxdisp lead), each tile adding
// its share, the sums over a window; the windows partition the frame (share_window: cut in the
// middle of each blend ramp, inside both kept regions). A block's share is exact when the blocks
// before it had the frame's means, so the first pass (each tile with its own means) is exact for
// the first block only, and each further pass, with the previous pass's means, for one block more:
// Params::mean_passes (3) passes (the 1.4-megapixel pair of README "Tiles", SE means from 2x1 tiles:
// 1 pass 0.0090 px mean difference to the untiled run, 2 passes 0.0017 px, 3 passes 0.0004 px, each
// pass about 5 % of the tiled run's time). (2) The regressions get the frame's size and the tile's origin
// (ops::Frame): they sample at the positions and with the weights of the whole frame's upsampling,
// bit for bit. What is left is the reach of the 3D aggregation across a cut beyond the context.
// Measured (PoCL, the bundled model): the 2x1 tiles of 448x128 in tests/test_tiles.cpp differ from
// the untiled run by 4.6e-6 px mean (was 0.0080 with each tile's own means and upsampling).
//
// The overlap. Params::context (96) comes from a sweep with bench/tiles_measure (--sweep): the
// bundled model, a 512x256 Motorcycle crop, maxdisp 64, 2 tiles along x, tiled minus untiled
// disparity over all pixels, mean / share > 1 px, with each tile's own SE means and upsampling:
// context 0: 0.072 px / 0.98 %; 64: 0.039 / 0.58 %; 96: 0.024 / 0.34 %; 128: 0.023 / 0.31 %;
// README "Tiles" has the sweep with exact tiles.
#include "model/tiling.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

namespace dvanet::tiling {

int Axis::kept_lo(int i, int context) const { return i == 0 ? 0 : starts[size_t(i)] + lead + context; }
int Axis::kept_hi(int i, int context) const {
  return i + 1 == count() ? length : starts[size_t(i)] + tile - context;
}

bool make_axis(int length, int tile, int lead, const Params& p, Axis* out) {
  Axis a;
  a.length = length;
  a.tile = tile;
  a.lead = lead;
  if (tile >= length) {
    if (tile != length) return false;
    a.starts = {0};
    *out = a;
    return true;
  }
  if (tile < 32 || tile % 32 != 0 || (length - tile) % kAlign != 0) return false;
  // Consecutive starts: the kept regions [x_i + lead + c, ...) and [..., x_{i-1} + tile - c) overlap
  // by tile - lead - 2c - gap >= blend.
  const int step = (tile - lead - 2 * p.context - std::max(0, p.blend)) / kAlign * kAlign;
  if (step <= 0) return false;
  const int span = (length - tile) / kAlign, su = step / kAlign;
  const int gaps = (span + su - 1) / su;
  for (int i = 0; i <= gaps; ++i) a.starts.push_back(kAlign * int((int64_t(i) * span + gaps / 2) / gaps));
  a.starts.back() = length - tile;
  *out = a;
  return true;
}

bool plan(int Hp, int Wp, int maxdisp, uint64_t budget, const NeedFn& need, const Params& p, Layout* best,
          Layout* smallest) {
  bool found = false, any = false;
  double best_area = 0;
  uint64_t least = std::numeric_limits<uint64_t>::max();
  for (int tw = Wp; tw >= 32; tw -= kAlign) {
    Axis ax;
    if (!make_axis(Wp, tw, maxdisp, p, &ax)) continue;
    for (int th = Hp; th >= 32; th -= kAlign) {
      Axis ay;
      if (!make_axis(Hp, th, 0, p, &ay)) continue;
      const uint64_t b = need(th, tw);
      Layout l{ax, ay, p.context, b};
      if (!any || b < least) {
        least = b;
        if (smallest) *smallest = l;
        any = true;
      }
      if (b > budget) continue;
      const double area = double(tw) * th * ax.count() * ay.count();
      if (!found || area < best_area || (area == best_area && l.tiles() < best->tiles())) {
        *best = l;
        best_area = area;
        found = true;
      }
    }
  }
  return found;
}

std::vector<float> axis_weights(const Axis& a, int i, int context, int factor) {
  const int n = a.length / factor, count = a.count();
  auto raw = [&](int k, double c) -> double {
    const double lo = a.kept_lo(k, context), hi = a.kept_hi(k, context);
    if (c < lo || c >= hi) return 0.0;
    double w = 1.0;
    if (k > 0) w *= std::clamp((c - lo) / std::max(1e-3, double(a.kept_hi(k - 1, context)) - lo), 0.0, 1.0);
    if (k + 1 < count) w *= std::clamp((hi - c) / std::max(1e-3, hi - double(a.kept_lo(k + 1, context))), 0.0, 1.0);
    return w;
  };
  std::vector<float> w(size_t(n), 0.0f);
  for (int s = 0; s < n; ++s) {
    const double c = (s + 0.5) * factor;
    double sum = 0;
    for (int k = 0; k < count; ++k) sum += raw(k, c);
    if (sum > 0) w[size_t(s)] = float(raw(i, c) / sum);
  }
  return w;
}

namespace {
// Rows [y0, y0+th) and columns [x0, x0+tw) of every plane of {n,H,W}.
std::vector<float> crop(const std::vector<float>& v, int n, int H, int W, int y0, int x0, int th, int tw) {
  std::vector<float> out(size_t(n) * th * tw);
  for (int c = 0; c < n; ++c)
    for (int y = 0; y < th; ++y)
      std::copy_n(&v[(size_t(c) * H + y0 + y) * W + x0], tw, &out[(size_t(c) * th + y) * tw]);
  return out;
}

// acc {n,H,W} += wy(y) * wx(x) * tile {n,th,tw} placed at (y0, x0).
void accumulate(std::vector<float>& acc, const std::vector<float>& tile, int n, int H, int W, int y0, int x0, int th,
                int tw, const std::vector<float>& wy, const std::vector<float>& wx) {
  for (int y = 0; y < th; ++y) {
    const float a = wy[size_t(y0 + y)];
    if (a == 0.0f) continue;
    for (int c = 0; c < n; ++c) {
      float* dst = &acc[(size_t(c) * H + y0 + y) * W + x0];
      const float* src = &tile[(size_t(c) * th + y) * tw];
      for (int x = 0; x < tw; ++x) dst[x] += a * wx[size_t(x0 + x)] * src[x];
    }
  }
}
}  // namespace

Maps run_tiles(const Layout& l, const std::vector<float>& left, const std::vector<float>& right, bool want_conf,
               int planes, bool want_att, const TileFn& run) {
  const int H = l.y.length, W = l.x.length, th = l.y.tile, tw = l.x.tile;
  const size_t px = size_t(H) * W;
  Maps out;
  out.disp.assign(px, 0.0f);
  out.depth.assign(px, 0.0f);
  if (want_conf) out.conf.assign(px, 0.0f);
  if (planes > 0) out.prob.assign(size_t(planes) * px, 0.0f);
  if (want_att) out.chatt.assign(size_t(32) * (H / 4) * (W / 4), 0.0f);
  for (int j = 0; j < l.y.count(); ++j) {
    const int y0 = l.y.starts[size_t(j)];
    const auto wy = axis_weights(l.y, j, l.context, 1), wyq = axis_weights(l.y, j, l.context, 4);
    for (int i = 0; i < l.x.count(); ++i) {
      const int x0 = l.x.starts[size_t(i)];
      const auto wx = axis_weights(l.x, i, l.context, 1), wxq = axis_weights(l.x, i, l.context, 4);
      const Maps t = run(crop(left, 3, H, W, y0, x0, th, tw), crop(right, 3, H, W, y0, x0, th, tw), th, tw, y0, x0);
      accumulate(out.disp, t.disp, 1, H, W, y0, x0, th, tw, wy, wx);
      accumulate(out.depth, t.depth, 1, H, W, y0, x0, th, tw, wy, wx);
      if (want_conf) accumulate(out.conf, t.conf, 1, H, W, y0, x0, th, tw, wy, wx);
      if (planes > 0) accumulate(out.prob, t.prob, planes, H, W, y0, x0, th, tw, wy, wx);
      if (want_att) accumulate(out.chatt, t.chatt, 32, H / 4, W / 4, y0 / 4, x0 / 4, th / 4, tw / 4, wyq, wxq);
    }
  }
  return out;
}

void share_window(const Axis& a, int i, int context, int* lo, int* hi) {
  // The cut between tiles k - 1 and k: the middle of their blend ramp, rounded down to 16.
  auto cut = [&](int k) {
    if (k == 0) return 0;
    if (k == a.count()) return a.length;
    return (a.kept_lo(k, context) + a.kept_hi(k - 1, context)) / 2 / 16 * 16;
  };
  *lo = cut(i) - a.starts[size_t(i)];
  *hi = cut(i + 1) - a.starts[size_t(i)];
}

void visit_tiles(const Layout& l, const std::vector<float>& left, const std::vector<float>& right, const ShareFn& fn) {
  const int H = l.y.length, W = l.x.length, th = l.y.tile, tw = l.x.tile;
  for (int j = 0; j < l.y.count(); ++j)
    for (int i = 0; i < l.x.count(); ++i) {
      const int y0 = l.y.starts[size_t(j)], x0 = l.x.starts[size_t(i)];
      int wy0 = 0, wy1 = 0, wx0 = 0, wx1 = 0;
      share_window(l.y, j, l.context, &wy0, &wy1);
      share_window(l.x, i, l.context, &wx0, &wx1);
      fn(crop(left, 3, H, W, y0, x0, th, tw), crop(right, 3, H, W, y0, x0, th, tw), th, tw, y0, x0, wy0, wy1, wx0, wx1);
    }
}

std::string describe(const Layout& l) {
  char s[160];
  std::snprintf(s, sizeof s, "%dx%d tiles of %dx%d (context %d px), %.0f MiB each", l.x.count(), l.y.count(), l.x.tile,
                l.y.tile, l.context, double(l.tile_bytes) / double(1 << 20));
  return s;
}

}  // namespace dvanet::tiling
