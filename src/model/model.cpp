// dvanet::Model: weights loading, input padding and normalization, the forward pass, output crop.
#include <chrono>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "dvanet/dvanet.hpp"
#include "dvanet/weights.hpp"
#include "model/model_access.hpp"
#include "model/network.hpp"
#include "model/stereo_post.hpp"
#include "model/tiling.hpp"
#include "runtime/context.hpp"
#include "runtime/device_class.hpp"
#include "runtime/device_profiles.hpp"

namespace dvanet {

struct Model::Impl {
  int maxdisp;      // the network's range (ModelOptions::maxdisp, scaled; "Scale" in docs/design.md)
  int full_maxdisp;  // the caller's range, full-resolution pixels
  double scale;
  WeightMetadata metadata;
  rt::Context ctx;
  net::NetWeights weights;
  net::Workspace ws;
  uint64_t weights_bytes;  // device memory of the weights (allocated at load)
  uint64_t max_device_memory;  // ModelOptions::max_device_memory (0 = none)
  tiling::Params tile_params;  // the tiles' context and blend (tiling.hpp; ModelAccess may change them)
  std::string prepared;        // the padded size the workspace was last prepared for (under a budget)
  bool half() const { return ctx.settings().precision == Precision::FP16; }
  Impl(const ModelOptions& o, const rt::Settings& s, const WeightMap& w, const WeightMetadata& meta, int md)
      : maxdisp(o.scale == 1.0 ? md : std::max(64, int(std::ceil(md * o.scale / 64.0)) * 64)),
        full_maxdisp(md), scale(o.scale), metadata(meta), ctx(o.device, s, rt::ContextOptions{o.profiling}), weights(net::load_network(ctx, w, o.weights)),
        ws(ctx), weights_bytes(ctx.live_bytes()), max_device_memory(o.max_device_memory) {}
};

namespace {

int pad32(int n) { return (n + 31) / 32 * 32; }

void check_maxdisp(int maxdisp) {
  if (maxdisp <= 0 || maxdisp % 64 != 0 || maxdisp > 1024)
    throw InputError("invalid maxdisp " + std::to_string(maxdisp) + ": it must be a positive multiple of 64 (at most 1024)");
}

void check_image(const ImageRGB8& im, const char* which) {
  if (im.width < 32 || im.height < 32)
    throw InputError(std::string(which) + " image is " + std::to_string(im.width) + "x" + std::to_string(im.height) +
                     ": images must be at least 32x32");
  if (im.width > 16384 || im.height > 16384)
    throw InputError(std::string(which) + " image is " + std::to_string(im.width) + "x" + std::to_string(im.height) +
                     ": at most 16384 pixels a side");
  if (im.data.size() != size_t(im.width) * size_t(im.height) * 3)
    throw InputError(std::string(which) + " image: " + std::to_string(im.data.size()) + " bytes for " +
                     std::to_string(im.width) + "x" + std::to_string(im.height) + " RGB");
}

// RGB HWC uint8 -> normalized {3,Hp,Wp}: (x/255 - 0.5)/0.5, padded with -1 on the top rows and right
// columns (docs/design.md, "Input normalisation" and "Padding and cropping").
std::vector<float> normalize_padded(const ImageRGB8& im, int Hp, int Wp) {
  std::vector<float> out(size_t(3) * Hp * Wp, -1.0f);
  const int top = Hp - im.height;
  for (int y = 0; y < im.height; ++y)
    for (int x = 0; x < im.width; ++x)
      for (int c = 0; c < 3; ++c) {
        const float v = float(im.data[(size_t(y) * im.width + x) * 3 + c]) / 255.0f;
        out[(size_t(c) * Hp + (y + top)) * Wp + x] = (v - 0.5f) / 0.5f;
      }
  return out;
}

// Crops planes of {n,Hp,Wp} to {n,H,W}: rows [Hp-H, Hp), columns [0, W).
std::vector<float> crop(const std::vector<float>& v, int n, int Hp, int Wp, int H, int W) {
  std::vector<float> out(size_t(n) * H * W);
  const int top = Hp - H;
  for (int i = 0; i < n; ++i)
    for (int y = 0; y < H; ++y)
      std::copy_n(&v[(size_t(i) * Hp + y + top) * Wp], W, &out[(size_t(i) * H + y) * W]);
  return out;
}

std::string mib(uint64_t b) { return std::to_string((b + (1 << 20) - 1) >> 20) + " MiB"; }

}  // namespace

namespace {
// The checks and the load behind every Model: `s` is used as given (Model(options) passes
// rt::settings_for(options): the options, then the DVANET_* overrides).
std::unique_ptr<Model::Impl> make_impl(const ModelOptions& o, const rt::Settings& s) {
  if (o.maxdisp != 0) check_maxdisp(o.maxdisp);
  if (!(o.scale > 0.0 && o.scale <= 1.0))
    throw InputError("invalid scale " + std::to_string(o.scale) + ": it must be in (0, 1]");
  if (o.weights.empty()) throw InputError("no weights file given (--weights FILE)");
  WeightMetadata meta;
  const WeightMap w = load_weights(o.weights, &meta);
  const int maxdisp = o.maxdisp != 0 ? o.maxdisp : model_maxdisp(meta, o.weights);
  check_maxdisp(maxdisp);
  return std::make_unique<Model::Impl>(o, s, w, meta, maxdisp);
}
}  // namespace

Model::Model(const ModelOptions& o) : impl_(make_impl(o, rt::settings_for(o))) {}
Model::Model(std::unique_ptr<Impl> impl) noexcept : impl_(std::move(impl)) {}
Model ModelAccess::make(const ModelOptions& o, const rt::Settings& s) { return Model(make_impl(o, s)); }
void ModelAccess::set_tile_params(Model& model, int context, int blend) {
  if (context < 0 || context % 4 != 0 || blend < 0)
    throw InputError("tile context " + std::to_string(context) + " / blend " + std::to_string(blend) +
                     ": the context must be a non-negative multiple of 4, the blend non-negative");
  model.impl_->tile_params.context = context;
  model.impl_->tile_params.blend = blend;
}
void ModelAccess::set_mean_passes(Model& model, int passes, bool own_layout) {
  if (passes < 0) throw InputError("mean passes " + std::to_string(passes) + ": at least 0");
  model.impl_->tile_params.mean_passes = passes;
  model.impl_->tile_params.means_layout = own_layout;
}
void ModelAccess::set_max_device_memory(Model& model, uint64_t bytes) { model.impl_->max_device_memory = bytes; }
void ModelAccess::tile_params(const Model& model, int* context, int* blend) {
  *context = model.impl_->tile_params.context;
  *blend = model.impl_->tile_params.blend;
}
namespace {
std::vector<PlannedLaunch> planned(const rt::Context& ctx) {
  std::vector<PlannedLaunch> v;
  v.reserve(ctx.launches().size());
  for (const auto& r : ctx.launches()) v.push_back({r.layer, r.program, r.kernel, r.options, r.where, r.global, r.local});
  return v;
}
}  // namespace
void ModelAccess::record_launches(Model& model, bool on) {
  model.impl_->ctx.clear_launches();
  model.impl_->ctx.record_launches(on);
}
std::vector<PlannedLaunch> ModelAccess::launches(const Model& model) { return planned(model.impl_->ctx); }
bool ModelAccess::kernels_narrowed(const Model& model) { return model.impl_->ctx.kernels_narrowed(); }

RunPlan ModelAccess::plan(const ModelOptions& options, rt::Settings s, int width, int height, const RunOptions& ro) {
  s.plan_only = true;
  ModelOptions o = options;
  o.profiling = true;  // the layers' costs
  Model model(make_impl(o, s));
  Model::Impl& m = *model.impl_;
  RunPlan p;
  p.device = m.ctx.info();
  p.profile = m.ctx.limits().profile;
  p.device_class = rt::class_defaults(m.ctx.limits()).name;
  p.width = width;
  p.height = height;
  p.maxdisp = m.maxdisp;
  p.tiles = model.tile_plan(width, height, ro);
  m.ctx.clear_launches();  // the weights' uploads launch nothing, but a conversion kernel might
  ImageRGB8 blank{width, height, std::vector<uint8_t>(size_t(std::max(width, 0)) * size_t(std::max(height, 0)) * 3, 128)};
  const Outputs out = model.run(blank, blank, ro);
  p.layer_cost = out.layer_cost;
  p.device_bytes = m.ctx.peak_bytes();
  p.launches = planned(m.ctx);
  m.ctx.write_program_dump();  // here, so that a folder that cannot be written is an error
  return p;
}

RunPlan Model::plan(const ModelOptions& options, int width, int height, const RunOptions& ro, const PlanOptions& po) {
  rt::Settings s = rt::settings_for(options);
  if (!po.dump_programs.empty()) s.dump_programs = po.dump_programs;
  if (po.device_profile.empty()) return ModelAccess::plan(options, s, width, height, ro);
  s.device_profile = rt::find_device_profile(po.device_profile, "device profile").name;
  ModelOptions o = options;
  o.device = -1;  // the profile's device alone (rt::Settings::plan_only)
  return ModelAccess::plan(o, s, width, height, ro);
}

std::vector<std::pair<std::string, std::string>> list_device_profiles() {
  std::vector<std::pair<std::string, std::string>> v;
  for (const auto& p : rt::device_profiles()) v.emplace_back(p.name, p.description);
  return v;
}

Model::~Model() = default;
Model::Model(Model&&) noexcept = default;
Model& Model::operator=(Model&&) noexcept = default;

int Model::maxdisp() const { return impl_->full_maxdisp; }
int Model::network_maxdisp() const { return impl_->maxdisp; }
double Model::scale() const { return impl_->scale; }
const std::map<std::string, std::string>& Model::metadata() const { return impl_->metadata; }
const DeviceInfo& Model::device() const { return impl_->ctx.info(); }
uint64_t Model::peak_device_bytes() const { return impl_->ctx.peak_bytes(); }

namespace {
// Planned device bytes of one run at padded size Hp x Wp, weights included.
// features_only: of the feature extraction alone (the SE means' pre-pass).
uint64_t planned_bytes(const Model::Impl& m, int Hp, int Wp, bool want_prob, bool features_only = false) {
  return m.weights_bytes +
         net::plan_bytes(net::plan(Hp, Wp, m.maxdisp, want_prob, false, m.half(), features_only),
                         m.ctx.limits().base_align) +
         (features_only ? 0 : net::scratch_bytes(Hp, Wp, m.maxdisp, m.half()));
}

// The largest planned buffer of a run at padded size Hp x Wp, and its name.
std::pair<uint64_t, std::string> largest_buffer(const Model::Impl& m, int Hp, int Wp, bool want_prob,
                                                bool features_only = false) {
  std::pair<uint64_t, std::string> big{0, ""};
  for (const auto& s : net::plan(Hp, Wp, m.maxdisp, want_prob, false, m.half(), features_only))
    if (s.bytes() > big.first) big = {s.bytes(), s.name};
  return big;
}

// The budget in effect: min(max_device_memory, the device's global memory); 0 = no budget.
uint64_t budget_of(const Model::Impl& m) {
  return m.max_device_memory == 0 ? 0 : std::min(m.max_device_memory, m.ctx.limits().global_mem);
}

// The layout of the SE means' pre-pass (tiling.cpp, "Exact tiles") of a pair that runs as `tiles`:
// the feature extraction alone needs a fraction of a whole run and no maxdisp lead, so its tiles are
// larger, the whole frame when it fits the budget; `tiles` itself with Params::means_layout off.
tiling::Layout means_layout(const Model::Impl& m, int Hp, int Wp, const tiling::Layout& tiles) {
  if (!m.tile_params.means_layout) return tiles;
  const uint64_t budget = budget_of(m), max_alloc = m.ctx.limits().max_alloc;
  const tiling::NeedFn need = [&](int h, int w) {
    return largest_buffer(m, h, w, false, true).first > max_alloc ? std::numeric_limits<uint64_t>::max()
                                                                   : planned_bytes(m, h, w, false, true);
  };
  tiling::Layout l;
  if (need(Hp, Wp) <= budget) {
    tiling::make_axis(Wp, Wp, 0, m.tile_params, &l.x);
    tiling::make_axis(Hp, Hp, 0, m.tile_params, &l.y);
  } else if (!tiling::plan(Hp, Wp, 0, budget, need, m.tile_params, &l, nullptr)) {
    return tiles;  // not reached: the features of `tiles` fit, since its whole runs do
  }
  l.context = m.tile_params.context;
  return l;
}

// Passes of the pre-pass on layout `ml`: one over the whole frame computes its means exactly.
int mean_passes(const Model::Impl& m, const tiling::Layout& ml) {
  return ml.tiles() == 1 ? std::min(1, m.tile_params.mean_passes) : m.tile_params.mean_passes;
}
// How a padded Hp x Wp pair runs (one tile when it fits or when there is no budget); `info` gets the
// public description. Throws DeviceLimitError when even the smallest tile exceeds the budget.
tiling::Layout layout_for(const Model::Impl& m, int W, int H, int Hp, int Wp, bool want_prob, TilePlan* info) {
  const uint64_t budget = budget_of(m), whole = planned_bytes(m, Hp, Wp, want_prob);
  const uint64_t max_alloc = m.ctx.limits().max_alloc;
  tiling::Layout l;
  const bool fits = whole <= budget && largest_buffer(m, Hp, Wp, want_prob).first <= max_alloc;
  if (budget == 0 || fits) {
    tiling::make_axis(Wp, Wp, m.maxdisp, m.tile_params, &l.x);
    tiling::make_axis(Hp, Hp, 0, m.tile_params, &l.y);
    l.tile_bytes = whole;
  } else {
    const tiling::NeedFn need = [&](int h, int w) {
      return largest_buffer(m, h, w, want_prob).first > max_alloc ? std::numeric_limits<uint64_t>::max()
                                                                  : planned_bytes(m, h, w, want_prob);
    };
    tiling::Layout least;
    if (!tiling::plan(Hp, Wp, m.maxdisp, budget, need, m.tile_params, &l, &least)) {
      std::string smallest = "no tile layout exists";
      if (least.tile_bytes != 0) {
        smallest = "its smallest tile (" + std::to_string(least.x.tile) + "x" + std::to_string(least.y.tile) + ") needs " +
                   (least.tile_bytes == std::numeric_limits<uint64_t>::max()
                        ? "a buffer above the device's CL_DEVICE_MAX_MEM_ALLOC_SIZE of " + mib(max_alloc)
                        : mib(least.tile_bytes));
      }
      throw DeviceLimitError("a " + std::to_string(W) + "x" + std::to_string(H) + " pair at maxdisp " +
                             std::to_string(m.maxdisp) + " needs " + mib(whole) + " of device memory whole and " +
                             smallest + " (weights " + mib(m.weights_bytes) + " included), above the memory budget of " +
                             mib(budget) + " (--max-memory, ModelOptions::max_device_memory" +
                             (budget < m.max_device_memory ? ", capped by the device's memory" : "") +
                             "); raise the budget, or use a smaller --maxdisp, --scale or --precision fp16");
    }
  }
  if (info) {
    info->tiles_x = l.x.count();
    info->tiles_y = l.y.count();
    info->tile_width = l.x.tile;
    info->tile_height = l.y.tile;
    info->net_width = Wp;
    info->net_height = Hp;
    info->context = l.tiles() > 1 ? l.context : 0;
    info->budget = budget;
    info->tile_bytes = l.tile_bytes;
    info->untiled_bytes = whole;
  }
  return l;
}

}  // namespace

uint64_t Model::memory_needed(int width, int height) const {
  const int Hp = pad32(post::scaled_size(height, impl_->scale)), Wp = pad32(post::scaled_size(width, impl_->scale));
  return planned_bytes(*impl_, Hp, Wp, false);
}

TilePlan Model::tile_plan(int width, int height, const RunOptions& ro) const {
  if (width < 32 || height < 32 || width > 16384 || height > 16384)
    throw InputError("tile_plan: a " + std::to_string(width) + "x" + std::to_string(height) +
                     " pair: images must be at least 32x32 and at most 16384 pixels a side");
  const int Ws = post::scaled_size(width, impl_->scale), Hs = post::scaled_size(height, impl_->scale);
  TilePlan t;
  layout_for(*impl_, Ws, Hs, pad32(Hs), pad32(Ws), ro.probability, &t);
  return t;
}

ModelAccess::MeansPlan ModelAccess::means_plan(const Model& model, int width, int height, const RunOptions& run) {
  const Model::Impl& m = *model.impl_;
  model.tile_plan(width, height, run);  // the checks and the refusal of tile_plan
  const int Ws = post::scaled_size(width, m.scale), Hs = post::scaled_size(height, m.scale);
  const int Hp = pad32(Hs), Wp = pad32(Ws);
  const tiling::Layout l = layout_for(m, Ws, Hs, Hp, Wp, run.probability, nullptr);
  MeansPlan p;
  if (l.tiles() == 1) return p;
  const tiling::Layout ml = means_layout(m, Hp, Wp, l);
  p.tiles_x = ml.x.count();
  p.tiles_y = ml.y.count();
  p.passes = mean_passes(m, ml);
  p.bytes = planned_bytes(m, ml.y.tile, ml.x.tile, false, true);
  return p;
}

namespace {
// One forward pass of the network on a pair of the network's size: upload, forward, crop, download;
// in tiles (tiling.hpp) when the pair exceeds ModelOptions::max_device_memory.
Outputs run_network(Model::Impl& m, const ImageRGB8& left, const ImageRGB8& right, bool want_prob, bool want_att,
                    bool want_conf);
}  // namespace


Outputs Model::run(const ImageRGB8& left, const ImageRGB8& right, const RunOptions& ro) {
  const auto t_start = std::chrono::steady_clock::now();
  check_image(left, "left");
  check_image(right, "right");
  if (left.width != right.width || left.height != right.height)
    throw InputError("left image is " + std::to_string(left.width) + "x" + std::to_string(left.height) +
                     " but right image is " + std::to_string(right.width) + "x" + std::to_string(right.height) +
                     ": the views must have the same size");
  if (!(ro.min_confidence >= 0.0f && ro.min_confidence <= 1.0f))
    throw InputError("invalid min_confidence " + std::to_string(ro.min_confidence) + ": it must be in [0, 1]");
  if (!(ro.lr_check >= 0.0f) || std::isinf(ro.lr_check))
    throw InputError("invalid lr_check " + std::to_string(ro.lr_check) + ": it must be a positive number of pixels (0 = off)");
  Impl& m = *impl_;
  const bool scaled = m.scale != 1.0;
  if (scaled && ro.probability)
    throw InputError("the probability volume is not available with scale " + std::to_string(m.scale) +
                     " (it would be at the network's size); use scale 1");
  const bool want_conf = ro.confidence || ro.min_confidence > 0.0f;
  const int W = left.width, H = left.height;
  const int Ws = post::scaled_size(W, m.scale), Hs = post::scaled_size(H, m.scale);
  const ImageRGB8 ls = scaled ? post::resize_area(left, Ws, Hs) : ImageRGB8{};
  const ImageRGB8 rs = scaled ? post::resize_area(right, Ws, Hs) : ImageRGB8{};
  const ImageRGB8& l = scaled ? ls : left;
  const ImageRGB8& r = scaled ? rs : right;
  // Back to the input size: bilinear, disparities divided by the horizontal scale in effect.
  const float to_full = float(W) / float(Ws);
  auto full = [&](std::vector<float>& v, float factor) {
    if (scaled && !v.empty()) v = post::resize_linear(v, Ws, Hs, W, H, factor);
  };

  Outputs out = run_network(m, l, r, ro.probability, ro.channel_attention, want_conf);
  full(out.disparity, to_full);
  full(out.depth_norm, 1.0f);
  full(out.confidence, 1.0f);
  out.width = W;
  out.height = H;
  if (ro.lr_check > 0.0f) {
    // The right view's disparity: the network on (flip(right), flip(left)), flipped back.
    Outputs rv = run_network(m, post::flip_x(r), post::flip_x(l), false, false, false);
    out.disparity_right = post::flip_x(rv.disparity, l.width, l.height);
    full(out.disparity_right, to_full);
    for (const auto& [k, v] : rv.stage_ms) out.stage_ms["right view: " + k] += v;
    for (const auto& [k, v] : rv.layer_ms) out.layer_ms["right view: " + k] += v;
  }
  if (ro.min_confidence > 0.0f || ro.lr_check > 0.0f) {
    out.valid.assign(size_t(W) * H, 1);
    if (ro.min_confidence > 0.0f) post::confidence_check(out.confidence, ro.min_confidence, out.valid);
    if (ro.lr_check > 0.0f) post::lr_check(out.disparity, out.disparity_right, W, H, ro.lr_check, out.valid);
    post::mark_invalid(out.disparity, out.valid);
  }
  out.total_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t_start).count();
  return out;
}

namespace {
// The network on normalized padded inputs {3,Hp,Wp} (the whole pair, or one tile): the memory checks,
// upload, forward, download, uncropped. Times, MACs and costs add up in `out` over tiles. `tile`: how
// a tile's run differs (network.hpp); `means`: the whole frame's SE means (se_given) it takes; with
// tile->features_only only maps.se_share comes back (the tile's share of the means).
tiling::Maps forward_padded(Model::Impl& m, const std::vector<float>& l, const std::vector<float>& r, int Hp, int Wp,
                            int W, int H, bool want_prob, bool want_att, bool want_conf, Outputs& out,
                            const net::TileRun* tile = nullptr, const std::vector<float>* means = nullptr) {
  rt::Context& ctx = m.ctx;

  // Device memory is checked before anything is allocated or any kernel runs.
  const bool feat_only = tile && tile->features_only;
  const auto p = net::plan(Hp, Wp, m.maxdisp, want_prob, false, m.half(), feat_only);
  const uint64_t need = planned_bytes(m, Hp, Wp, want_prob, feat_only) - m.weights_bytes;
  const uint64_t weights_bytes = m.weights_bytes;
  const std::string what = Hp == pad32(H) && Wp == pad32(W)
                               ? "a " + std::to_string(W) + "x" + std::to_string(H) + " pair"
                               : "a " + std::to_string(Wp) + "x" + std::to_string(Hp) + " tile of a " + std::to_string(W) +
                                     "x" + std::to_string(H) + " pair";
  if (need + weights_bytes > ctx.limits().global_mem)
    throw DeviceLimitError(what + " at maxdisp " + std::to_string(m.maxdisp) + " needs " + mib(need + weights_bytes) +
                           " of device memory but " + ctx.info().name + " has " + mib(ctx.limits().global_mem) +
                           "; use a smaller --maxdisp or a smaller image, or a memory budget (--max-memory) to run "
                           "it in tiles");
  for (const auto& s : p) {
    const uint64_t b = s.bytes();
    if (b > ctx.limits().max_alloc)
      throw DeviceLimitError(what + " at maxdisp " + std::to_string(m.maxdisp) + " needs a " + mib(b) + " buffer ('" +
                             s.name + "') but the device's CL_DEVICE_MAX_MEM_ALLOC_SIZE is " +
                             mib(ctx.limits().max_alloc) +
                             "; use a smaller --maxdisp or a smaller image, or a memory budget (--max-memory) to "
                             "run it in tiles");
  }
  if (m.max_device_memory != 0) {
    // Under a budget a new size frees the old buffers and the ops' scratch first, so the peak is the
    // plan of the new size alone.
    const std::string key =
        std::to_string(Hp) + "x" + std::to_string(Wp) + (want_prob ? "p" : "") + (feat_only ? "f" : "");
    if (key != m.prepared) {
      m.ws.clear();
      ctx.release_scratch();
      m.prepared = key;
    }
  }
  m.ws.prepare(Hp, Wp, m.maxdisp, want_prob, false, feat_only);

  ctx.upload(m.ws.acts().left.buf, l.data(), l.size() * 4, "left image");
  ctx.upload(m.ws.acts().right.buf, r.data(), r.size() * 4, "right image");
  if (means) ctx.upload(m.ws.acts().se_given.buf, means->data(), means->size() * 4, "the frame's SE means");
  ctx.clear_profile();
  net::ForwardOutputs fo = net::forward(ctx, m.weights, m.ws, m.maxdisp, want_prob, &out.stage_ms, nullptr,
                                        &out.layer_macs, want_conf, ctx.profiling() ? &out.layer_cost : nullptr, tile);
  tiling::Maps maps;
  if (tile && tile->features_only) {
    maps.se_share = ctx.to_host(m.ws.acts().se_share, "SE means' share");
    return maps;
  }
  maps.disp = ctx.to_host(*fo.disparity, "disparity");
  maps.depth = ctx.to_host(*fo.depth_norm, "depth_norm");
  if (want_conf) maps.conf = ctx.to_host(*fo.confidence, "confidence");
  if (want_att) maps.chatt = ctx.to_host(*fo.channel_attention, "channel_attention");
  if (want_prob) maps.prob = ctx.to_host(*fo.probability, "probability");
  ctx.finish("outputs");
  if (ctx.profiling())
    for (const auto& [k, v] : ctx.kernel_ms()) out.layer_ms[k] += v;
  return maps;
}

// The whole padded frame's squeeze-excitation means (net::kSEChannels, in the blocks' order) from the
// tiles of `layout` (tiling.cpp, "Exact tiles"): passes of the feature extraction over every tile,
// each adding up the tiles' shares (their windows partition the frame); the first pass with each
// tile's own means, every later one with the previous pass's. Empty with mean_passes 0.
std::vector<float> frame_means(Model::Impl& m, const tiling::Layout& layout, const std::vector<float>& l,
                               const std::vector<float>& r, int W, int H, Outputs& out) {
  const int Hp = layout.y.length, Wp = layout.x.length;
  std::vector<float> means;
  for (int pass = 0; pass < mean_passes(m, layout); ++pass) {
    std::vector<double> sum(size_t(net::kSEChannels), 0.0);
    tiling::visit_tiles(layout, l, r,
                        [&](const std::vector<float>& tl, const std::vector<float>& tr, int th, int tw, int y0, int x0,
                            int wy0, int wy1, int wx0, int wx1) {
                          net::TileRun t;
                          t.frame = {Hp, Wp, y0, x0};
                          t.given_means = !means.empty();
                          t.share = t.features_only = true;
                          t.y0 = wy0, t.y1 = wy1, t.x0 = wx0, t.x1 = wx1;
                          const auto share = forward_padded(m, tl, tr, th, tw, W, H, false, false, false, out, &t,
                                                            means.empty() ? nullptr : &means)
                                                 .se_share;
                          for (size_t k = 0; k < sum.size(); ++k) sum[k] += share[k];
                        });
    means.assign(sum.begin(), sum.end());
  }
  return means;
}

Outputs run_network(Model::Impl& m, const ImageRGB8& left, const ImageRGB8& right, bool want_prob, bool want_att,
                    bool want_conf) {
  const int H = left.height, W = left.width, Hp = pad32(H), Wp = pad32(W);
  const tiling::Layout layout = layout_for(m, W, H, Hp, Wp, want_prob, nullptr);
  Outputs out;
  out.width = W;
  out.height = H;
  const auto l = normalize_padded(left, Hp, Wp);
  const auto r = normalize_padded(right, Hp, Wp);
  tiling::Maps maps;
  if (layout.tiles() == 1) {
    maps = forward_padded(m, l, r, Hp, Wp, W, H, want_prob, want_att, want_conf, out);
  } else {
    // Exact tiles (tiling.cpp): the whole frame's SE means first, then every tile with them, its
    // regressions sampling at the frame's positions.
    const std::vector<float> means = frame_means(m, means_layout(m, Hp, Wp, layout), l, r, W, H, out);
    maps = tiling::run_tiles(layout, l, r, want_conf, want_prob ? m.maxdisp : 0, want_att,
                             [&](const std::vector<float>& tl, const std::vector<float>& tr, int th, int tw, int y0,
                                 int x0) {
                               net::TileRun t;
                               t.frame = {Hp, Wp, y0, x0};
                               t.given_means = !means.empty();
                               return forward_padded(m, tl, tr, th, tw, W, H, want_prob, want_att, want_conf, out, &t,
                                                     means.empty() ? nullptr : &means);
                             });
  }
  out.disparity = crop(maps.disp, 1, Hp, Wp, H, W);
  out.depth_norm = crop(maps.depth, 1, Hp, Wp, H, W);
  if (want_conf) out.confidence = crop(maps.conf, 1, Hp, Wp, H, W);
  if (want_att) {
    out.channel_attention = std::move(maps.chatt);
    out.att_height = Hp / 4;
    out.att_width = Wp / 4;
  }
  if (want_prob) out.probability = crop(maps.prob, m.maxdisp, Hp, Wp, H, W);
  return out;
}
}  // namespace

}  // namespace dvanet
