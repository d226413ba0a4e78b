// Tiled inference under ModelOptions::max_device_memory (README "Tiles"): the planner that cuts a
// padded pair into overlapping tiles whose planned device memory fits a budget, the blend weights,
// and the loop that runs the tiles and blends their outputs. Everything here works in the padded
// frame of the whole pair (Hp x Wp, the library's padding: -1 rows at the top, -1 columns at the
// right); Model crops the blended result back as it crops an untiled one.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

namespace dvanet::tiling {

// Tile starts are multiples of this (in padded pixels): the windowed attention groups 4x4x4 cells of
// the 1/16-resolution bottleneck, i.e. 64x64-pixel windows counted from the padded origin, and the
// stride-2 steps need multiples of 16; a tile that starts on a multiple of 64 sees every window and
// every stride phase exactly where the whole pair's network sees them.
constexpr int kAlign = 64;

struct Params {
  // Pixels of input kept beyond each inner edge of the region whose output a tile contributes (the
  // 2D features' and the 3D aggregation's receptive field reaching across the tile's cut). The
  // choice and its measurement are in tiling.cpp, "The overlap".
  int context = 96;
  // Least width of the linear ramp in which two neighbours' outputs are blended.
  int blend = 32;
  // Passes of the feature extractor over all tiles that compute the whole frame's squeeze-excitation
  // means before the tiles run (tiling.cpp, "Exact tiles"); 0: each tile takes its own means.
  int mean_passes = 3;
  // The pre-pass on a layout of its own (the whole frame when its feature extraction fits the
  // budget: one exact pass); false: on the tiles' layout (the tests of the iterated means).
  bool means_layout = true;
};

// One axis of a layout: tiles of `tile` pixels starting at `starts` (multiples of kAlign, the last
// one ending at `length`). `lead` is the extra context a tile that is not the first needs on its low
// side: maxdisp along x (its right view's search range), 0 along y.
struct Axis {
  int length = 0, tile = 0, lead = 0;
  std::vector<int> starts;
  int count() const { return int(starts.size()); }
  // [lo, hi) of the region whose output tile i contributes (its input minus the context it needs).
  int kept_lo(int i, int context) const;
  int kept_hi(int i, int context) const;
};

// The starts of tiles of size `tile` covering `length` with the context and blend of `p`; false when
// no such layout exists (tile too small for its lead and context, or length - tile not a multiple of
// kAlign). tile >= length means one tile (only tile == length is valid).
bool make_axis(int length, int tile, int lead, const Params& p, Axis* out);

struct Layout {
  Axis x, y;
  int context = 0;
  uint64_t tile_bytes = 0;  // planned device bytes of one tile's run
  int tiles() const { return x.count() * y.count(); }
};

// Planned device bytes of a run at padded size h x w, weights included; UINT64_MAX when one of its
// buffers exceeds the device's maximum allocation.
using NeedFn = std::function<uint64_t(int h, int w)>;

// The layout of least total tile area (then fewest tiles) for a padded Hp x Wp pair whose tiles each
// need at most `budget` bytes. `smallest` gets the layout of the smallest tile need whether or not it
// fits (for the refusal message). Returns false when no tile fits.
bool plan(int Hp, int Wp, int maxdisp, uint64_t budget, const NeedFn& need, const Params& p, Layout* best,
          Layout* smallest);

// Per-pixel weight of tile i along an axis, for the `n` samples of a map at 1/`factor` of the padded
// resolution (sample s covers padded pixels [s*factor, (s+1)*factor)). The weights of all tiles
// sum to 1 at every sample: linear ramps across the overlap of neighbouring kept regions, then
// normalised.
std::vector<float> axis_weights(const Axis& a, int i, int context, int factor);

// The outputs of one network run in its padded frame (h x w): disparity, normalized depth,
// confidence (when requested), probability {maxdisp,h,w} (when requested), channel attention
// {32,h/4,w/4} (when requested).
struct Maps {
  std::vector<float> disp, depth, conf, prob, chatt;
  std::vector<float> se_share;  // the means' pre-pass: the tile's share of the frame's SE means
};
// Runs the network on normalized inputs {3,h,w}: the crop of the tile at (y0, x0) of the padded frame.
using TileFn = std::function<Maps(const std::vector<float>& left, const std::vector<float>& right, int h, int w,
                                  int y0, int x0)>;

// Runs every tile of `layout` on its crop of the normalized padded views {3,Hp,Wp} and blends the
// outputs into the whole padded frame. `planes` = maxdisp when the probability is wanted, else 0.
Maps run_tiles(const Layout& layout, const std::vector<float>& left, const std::vector<float>& right, bool want_conf,
               int planes, bool want_att, const TileFn& run);

// The part [*lo, *hi) of tile i of an axis, in the tile's own pixels, that counts towards the whole
// frame's squeeze-excitation means (tiling.cpp, "Exact tiles"): the tiles' parts partition the axis,
// cut in the middle of each blend ramp, at multiples of 16.
void share_window(const Axis& a, int i, int context, int* lo, int* hi);

// Calls `fn` for every tile of `layout` with its crops of the normalized padded views, its origin and
// its share window (share_window along each axis): the means' pre-pass.
using ShareFn = std::function<void(const std::vector<float>& left, const std::vector<float>& right, int h, int w,
                                   int y0, int x0, int wy0, int wy1, int wx0, int wx1)>;
void visit_tiles(const Layout& layout, const std::vector<float>& left, const std::vector<float>& right,
                 const ShareFn& fn);

// "2x1 tiles of 448x512 (context 96 px), 301 MiB each" for log lines.
std::string describe(const Layout& l);

}  // namespace dvanet::tiling
