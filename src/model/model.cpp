// dvanet::Model: weights loading, input padding and normalization, the forward pass, output crop.
#include <chrono>
#include <cmath>
#include <utility>

#include "dvanet/dvanet.hpp"
#include "dvanet/weights.hpp"
#include "model/model_access.hpp"
#include "model/network.hpp"
#include "model/stereo_post.hpp"
#include "runtime/context.hpp"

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
  bool half() const { return ctx.settings().precision == Precision::FP16; }
  Impl(const ModelOptions& o, const rt::Settings& s, const WeightMap& w, const WeightMetadata& meta, int md)
      : maxdisp(o.scale == 1.0 ? md : std::max(64, int(std::ceil(md * o.scale / 64.0)) * 64)),
        full_maxdisp(md), scale(o.scale), metadata(meta), ctx(o.device, s, rt::ContextOptions{o.profiling}), weights(net::load_network(ctx, w, o.weights)),
        ws(ctx), weights_bytes(ctx.live_bytes()) {}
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
Model::~Model() = default;
Model::Model(Model&&) noexcept = default;
Model& Model::operator=(Model&&) noexcept = default;

int Model::maxdisp() const { return impl_->full_maxdisp; }
int Model::network_maxdisp() const { return impl_->maxdisp; }
double Model::scale() const { return impl_->scale; }
const std::map<std::string, std::string>& Model::metadata() const { return impl_->metadata; }
const DeviceInfo& Model::device() const { return impl_->ctx.info(); }
uint64_t Model::peak_device_bytes() const { return impl_->ctx.peak_bytes(); }

uint64_t Model::memory_needed(int width, int height) const {
  const int Hp = pad32(post::scaled_size(height, impl_->scale)), Wp = pad32(post::scaled_size(width, impl_->scale));
  return impl_->weights_bytes +
         net::plan_bytes(net::plan(Hp, Wp, impl_->maxdisp, false, false, impl_->half()), impl_->ctx.limits().base_align) +
         net::scratch_bytes(Hp, Wp, impl_->maxdisp, impl_->half());
}

namespace {
// One forward pass of the network on a pair of the network's size: upload, forward, crop, download.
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
Outputs run_network(Model::Impl& m, const ImageRGB8& left, const ImageRGB8& right, bool want_prob, bool want_att,
                    bool want_conf) {
  const int H = left.height, W = left.width, Hp = pad32(H), Wp = pad32(W);
  rt::Context& ctx = m.ctx;

  // Device memory is checked before anything is allocated or any kernel runs.
  const auto p = net::plan(Hp, Wp, m.maxdisp, want_prob, false, m.half());
  const uint64_t need = net::plan_bytes(p, ctx.limits().base_align) + net::scratch_bytes(Hp, Wp, m.maxdisp, m.half());
  const uint64_t weights_bytes = m.weights_bytes;
  if (need + weights_bytes > ctx.limits().global_mem)
    throw DeviceLimitError("a " + std::to_string(W) + "x" + std::to_string(H) + " pair at maxdisp " +
                           std::to_string(m.maxdisp) + " needs " + mib(need + weights_bytes) +
                           " of device memory but " + ctx.info().name + " has " + mib(ctx.limits().global_mem) +
                           "; use a smaller --maxdisp or a smaller image");
  for (const auto& s : p) {
    const uint64_t b = s.bytes();
    if (b > ctx.limits().max_alloc)
      throw DeviceLimitError("a " + std::to_string(W) + "x" + std::to_string(H) + " pair at maxdisp " +
                             std::to_string(m.maxdisp) + " needs a " + mib(b) + " buffer ('" + s.name +
                             "') but the device's CL_DEVICE_MAX_MEM_ALLOC_SIZE is " + mib(ctx.limits().max_alloc) +
                             "; use a smaller --maxdisp or a smaller image");
  }
  m.ws.prepare(Hp, Wp, m.maxdisp, want_prob, false);

  Outputs out;
  out.width = W;
  out.height = H;
  const auto l = normalize_padded(left, Hp, Wp);
  const auto r = normalize_padded(right, Hp, Wp);
  ctx.upload(m.ws.acts().left.buf, l.data(), l.size() * 4, "left image");
  ctx.upload(m.ws.acts().right.buf, r.data(), r.size() * 4, "right image");
  ctx.clear_profile();
  net::ForwardOutputs fo = net::forward(ctx, m.weights, m.ws, m.maxdisp, want_prob, &out.stage_ms, nullptr,
                                        &out.layer_macs, want_conf, ctx.profiling() ? &out.layer_cost : nullptr);
  out.disparity = crop(ctx.to_host(*fo.disparity, "disparity"), 1, Hp, Wp, H, W);
  out.depth_norm = crop(ctx.to_host(*fo.depth_norm, "depth_norm"), 1, Hp, Wp, H, W);
  if (want_conf) out.confidence = crop(ctx.to_host(*fo.confidence, "confidence"), 1, Hp, Wp, H, W);
  if (want_att) {
    out.channel_attention = ctx.to_host(*fo.channel_attention, "channel_attention");
    out.att_height = Hp / 4;
    out.att_width = Wp / 4;
  }
  if (want_prob) out.probability = crop(ctx.to_host(*fo.probability, "probability"), m.maxdisp, Hp, Wp, H, W);
  ctx.finish("outputs");
  if (ctx.profiling()) out.layer_ms = ctx.kernel_ms();
  return out;
}
}  // namespace

}  // namespace dvanet
