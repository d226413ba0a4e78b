// DVANet forward pass (docs/design.md, "Forward pass"). Shapes are written {C,H,W} / {C,D,H,W} for batch 1;
// H, W are the padded input size, h = H/4, w = W/4, D = maxdisp/4.
#include "model/network.hpp"

#include <algorithm>
#include <chrono>

#include "model/layer_cost.hpp"

namespace dvanet::net {
namespace {

using ops::Act;
using rt::Tensor;

// ------------------------------------------------------------------ weights
// One walk over the architecture serves both to list the expected keys (dry, ctx == nullptr) and
// to load them.
class Loader {
 public:
  Loader(rt::Context* ctx, const WeightMap* w) : ctx_(ctx), w_(w) {}
  ShapeList expected;

  const std::vector<float>& take(const std::string& name, std::vector<int64_t> shape) {
    expected.emplace_back(name, shape);
    static const std::vector<float> none;
    if (!ctx_) return none;
    return w_->at(name).f32;
  }
  void take_i64(const std::string& name) { expected.emplace_back(name, std::vector<int64_t>{}); }

  struct BN {
    std::vector<float> gamma, beta, mean, var;
  };
  BN bn(const std::string& p, int c) {
    BN b;
    b.gamma = take(p + ".weight", {c});
    b.beta = take(p + ".bias", {c});
    b.mean = take(p + ".running_mean", {c});
    b.var = take(p + ".running_var", {c});
    take_i64(p + ".num_batches_tracked");
    return b;
  }

  // ConvBNAct / convbn2d: <p>.0.weight, <p>.1.* .
  ops::ConvWeights conv_bn2d(const std::string& p, int cin, int cout, int k, int stride, int groups) {
    auto wt = take(p + ".0.weight", {cout, cin / groups, k, k});
    auto b = bn(p + ".1", cout);
    if (!ctx_) return {};
    std::vector<float> bias;
    ops::fold_batchnorm(wt, bias, 0, {cout, cin / groups, k, k}, b.gamma, b.beta, b.mean, b.var);
    return ops::conv2d_weights(*ctx_, wt, bias, cout, cin, k, stride, groups, p);
  }
  // convbn3d: <p>.0.weight, <p>.1.* .
  ops::ConvWeights conv_bn3d(const std::string& p, int cin, int cout, int k, int stride) {
    auto wt = take(p + ".0.weight", {cout, cin, k, k, k});
    auto b = bn(p + ".1", cout);
    if (!ctx_) return {};
    std::vector<float> bias;
    ops::fold_batchnorm(wt, bias, 0, {cout, cin, k, k, k}, b.gamma, b.beta, b.mean, b.var);
    return ops::conv3d_weights(*ctx_, wt, bias, cout, cin, k, stride, p);
  }
  // Plain Conv3d without bias: <p>.weight.
  ops::ConvWeights conv3d(const std::string& p, int cin, int cout) {
    auto wt = take(p + ".weight", {cout, cin, 3, 3, 3});
    if (!ctx_) return {};
    return ops::conv3d_weights(*ctx_, wt, std::vector<float>(cout, 0.0f), cout, cin, 3, 1, p);
  }
  // ConvTranspose3d + BN: <p>.0.weight [cin, cout, 3,3,3], <p>.1.* .
  ops::ConvWeights deconv_bn3d(const std::string& p, int cin, int cout) {
    auto wt = take(p + ".0.weight", {cin, cout, 3, 3, 3});
    auto b = bn(p + ".1", cout);
    if (!ctx_) return {};
    std::vector<float> bias;
    ops::fold_batchnorm(wt, bias, 1, {cin, cout, 3, 3, 3}, b.gamma, b.beta, b.mean, b.var);
    return ops::deconv3d_weights(*ctx_, wt, bias, cin, cout, p);
  }

  MBConvW mbconv(const std::string& p, int cin, int cout, int e, int k, int stride) {
    MBConvW m;
    const int ch = cin * e;
    m.expand = ch != cin;
    m.residual = stride == 1 && cin == cout;
    int i = 0;
    const std::string b = p + ".block.";
    if (m.expand) m.exp = conv_bn2d(b + std::to_string(i++), cin, ch, 1, 1, 1);
    m.dw = conv_bn2d(b + std::to_string(i++), ch, ch, k, stride, ch);
    const int sq = std::max(1, cin / 4);
    const std::string se = b + std::to_string(i++);
    auto w1 = take(se + ".fc1.weight", {sq, ch, 1, 1});
    auto b1 = take(se + ".fc1.bias", {sq});
    auto w2 = take(se + ".fc2.weight", {ch, sq, 1, 1});
    auto b2 = take(se + ".fc2.bias", {ch});
    if (ctx_) m.se = ops::se_weights(*ctx_, w1, b1, w2, b2, ch, sq, se);
    m.proj = conv_bn2d(b + std::to_string(i++), ch, cout, 1, 1, 1);
    return m;
  }
  std::vector<MBConvW> stage(const std::string& p, int n, int cin, int cout, int e, int k, int stride) {
    std::vector<MBConvW> v;
    for (int i = 0; i < n; ++i) v.push_back(mbconv(p + "." + std::to_string(i), i ? cout : cin, cout, e, k, i ? 1 : stride));
    return v;
  }

  HourglassW hourglass(const std::string& p, int c) {
    HourglassW h;
    h.conv1 = conv_bn3d(p + ".conv1.0", c, 2 * c, 3, 2);
    h.conv2 = conv_bn3d(p + ".conv2.0", 2 * c, 2 * c, 3, 1);
    h.conv3 = conv_bn3d(p + ".conv3.0", 2 * c, 4 * c, 3, 2);
    h.conv4 = conv_bn3d(p + ".conv4.0", 4 * c, 4 * c, 3, 1);
    const std::string a = p + ".attention_block";
    const int C = 4 * c;
    auto qw = take(a + ".qkv_3d.weight", {3 * C, C});
    auto qb = take(a + ".qkv_3d.bias", {3 * C});
    auto fw = take(a + ".final1x1.weight", {C, C, 1, 1, 1});
    auto fb = take(a + ".final1x1.bias", {C});
    if (ctx_) h.att = ops::attention_weights(*ctx_, qw, qb, fw, fb, C, a);
    h.conv5 = deconv_bn3d(p + ".conv5", 4 * c, 2 * c);
    h.conv6 = deconv_bn3d(p + ".conv6", 2 * c, c);
    h.redir1 = conv_bn3d(p + ".redir1", c, c, 1, 1);
    h.redir2 = conv_bn3d(p + ".redir2", 2 * c, 2 * c, 1, 1);
    return h;
  }

  NetWeights network() {
    NetWeights n;
    const std::string fe = "feature_extraction.";
    n.first[0] = conv_bn2d(fe + "first_conv.0", 3, 32, 9, 1, 1);
    n.first[1] = conv_bn2d(fe + "first_conv.1", 32, 32, 7, 1, 1);
    n.first[2] = conv_bn2d(fe + "first_conv.2", 32, 32, 5, 1, 1);
    n.l1 = stage(fe + "l1", 2, 32, 32, 1, 5, 2);
    n.l2 = stage(fe + "l2", 1, 32, 64, 6, 3, 2);
    n.l3 = stage(fe + "l3", 2, 64, 128, 6, 3, 1);
    n.l4 = stage(fe + "l4", 2, 128, 128, 6, 3, 1);
    n.depth_l1 = stage(fe + "depth_l1", 2, 64, 64, 6, 3, 1);
    n.depth_l2 = stage(fe + "depth_l2", 1, 64, 32, 6, 3, 1);
    n.depth_l3 = stage(fe + "depth_l3", 2, 32, 32, 6, 3, 1);
    // feature_extraction.final_conv exists in checkpoints but is unused (docs/design.md, "Feature extractor").
    take(fe + "final_conv.0.conv.weight", {1, 32, 1, 1});
    bn(fe + "final_conv.0.bn", 1);

    n.agg0 = conv_bn3d("volume_agg.0", 32, 32, 3, 1);
    n.agg2 = conv_bn3d("volume_agg.2", 32, 32, 3, 1);
    n.agg4 = hourglass("volume_agg.4", 32);
    n.agg5 = conv_bn3d("volume_agg.5", 32, 32, 3, 1);
    n.agg7 = conv_bn3d("volume_agg.7", 32, 32, 3, 1);
    n.agg9 = conv3d("volume_agg.9", 32, 32);

    n.dres_att0 = conv_bn3d("dres_att_dis.0", 32, 32, 3, 1);
    n.dres_att2 = hourglass("dres_att_dis.2", 32);
    n.dres_att3 = conv_bn3d("dres_att_dis.3", 32, 32, 3, 1);
    n.cls_att0 = conv_bn3d("classif_att_dis.0", 32, 32, 3, 1);
    n.cls_att2 = conv3d("classif_att_dis.2", 32, 1);

    for (int i = 0; i < 3; ++i) n.dres0[i] = conv_bn3d("dres0." + std::to_string(2 * i), 32, 32, 3, 1);
    n.dres1 = hourglass("dres1", 32);
    for (int i = 0; i < 3; ++i) n.cls0[i] = conv_bn3d("classif0." + std::to_string(2 * i), 32, 32, 3, 1);
    n.cls0[3] = conv3d("classif0.6", 32, 1);
    return n;
  }

 private:
  rt::Context* ctx_;
  const WeightMap* w_;
};

// ------------------------------------------------------------------ forward helpers
// One wrapper per op with weights: it counts the layer's multiply-accumulates (when asked) and
// launches; the launcher itself sets the profiling tag to the layer name.

struct Fwd {
  rt::Context& ctx;
  Activations& a;
  const TraceFn& trace;
  std::map<std::string, double>* macs;  // multiply-accumulates per layer, when wanted
  std::map<std::string, LayerCost>* costs = nullptr;  // FLOPs / bytes per layer (roofline), when wanted
  const TileRun* tile = nullptr;  // a tile of tiled inference, or null
  int se_offset = 0;              // the next SE block's first channel in se_given / se_share

  void count(const std::string& layer, double m) {
    if (macs) (*macs)[layer] += m;
  }
  void tally(const std::string& layer, const LayerCost& c) {
    if (costs) cost::add((*costs)[layer], c);
  }
  void tr(const std::string& name, const Tensor& t) {
    if (trace) trace(name, t);
  }
  void conv(const Tensor& in, Tensor& out, const ops::ConvWeights& w, Act act, const Tensor* res = nullptr,
            const Tensor* scale = nullptr) {
    count(w.name, double(out.numel()) * (w.cin / w.groups) * w.k * w.k);
    tally(w.name, cost::conv2d(w.cin, w.cout, w.k, w.groups, in.dim(1), in.dim(2), out.dim(1), out.dim(2), res, scale));
    ops::conv2d(ctx, in, out, w, act, res, scale);
  }
  void conv3(const Tensor& in, Tensor& out, const ops::ConvWeights& w, Act act, const Tensor* res = nullptr) {
    count(w.name, double(out.numel()) * w.cin * w.k * w.k * w.k);
    // The cost of the path the op took (Winograd tile m, or 0), not a second guess of it.
    const int m = ops::conv3d(ctx, in, out, w, act, res);
    tally(w.name, cost::conv3d(w.cin, w.cout, w.k, in.dim(1), in.dim(2), in.dim(3), out.dim(1), out.dim(2), out.dim(3),
                               res, m, w.plan.wino.cob));
  }
  // ConvTranspose3d k3 s2: {cin,D,H,W} -> {cout,2D,2H,2W}; res may be `out` (accumulated in place).
  void deconv(const Tensor& in, Tensor& out, const ops::ConvWeights& w, Act act, const Tensor* res) {
    count(w.name, double(in.numel()) * w.cout * 27);
    tally(w.name, cost::deconv3d(w.cin, w.cout, in.dim(1), in.dim(2), in.dim(3), res));
    ops::deconv3d(ctx, in, out, w, act, res);
  }
  // Windowed attention block: {C,D,H,W} -> {C,D,H,W}.
  void attention(const Tensor& in, Tensor& out, const ops::AttentionWeights& w) {
    const double tokens = double(in.numel()) / w.c;  // before padding; qkv, attention, final
    count(w.name, tokens * (3 * w.c * w.c + 2 * 64 * w.c + w.c * w.c));
    tally(w.name, cost::attention(w.c, tokens));
    ops::attention_block(ctx, in, out, w);
  }

  // MBConv: [expand 1x1 SiLU into *e] -> depthwise kxk SiLU into dw -> SE scale into se -> project 1x1
  // (SE scale fused) [+ in]. e may be null for a block without expansion.
  void mbconv(const MBConvW& m, const Tensor& in, Tensor& out, Tensor* e, Tensor& dw, Tensor& se) {
    const Tensor* x = &in;
    if (m.expand) {
      if (!e) throw DeviceError("internal: MBConv " + m.exp.name + " expands but has no expansion tensor");
      conv(in, *e, m.exp, Act::SiLU);  // {C*e, H, W}
      x = e;
    }
    conv(*x, dw, m.dw, Act::SiLU);  // {C*e, H/s, W/s}
    tally(m.se.name, cost::squeeze_excite(m.se.c, m.se.sq, dw.dim(1), dw.dim(2)));
    ops::SEFrame sf;
    if (tile) {
      // The window at dw's resolution, the whole frame's pixels at it.
      const int f = a.left.dim(1) / dw.dim(1);
      sf = {tile->given_means ? &a.se_given : nullptr,
            tile->share ? &a.se_share : nullptr,
            se_offset,
            tile->y0 / f,
            tile->y1 / f,
            tile->x0 / f,
            tile->x1 / f,
            double(tile->frame.height / f) * double(tile->frame.width / f)};
    }
    ops::squeeze_excite(ctx, dw, se, m.se, tile ? &sf : nullptr);  // {C*e}
    se_offset += m.se.c;
    conv(dw, out, m.proj, Act::None, m.residual ? &in : nullptr, &se);
  }

  // Feature extractor up to l4: feat {128,h,w}; leaves l2's output in fe_l2 for the depth branch.
  void features(const Tensor& img, Tensor& feat, const NetWeights& w, bool left) {
    conv(img, a.full_a, w.first[0], Act::SiLU);       // {32,H,W}
    conv(a.full_a, a.full_b, w.first[1], Act::SiLU);  // {32,H,W}
    conv(a.full_b, a.full_a, w.first[2], Act::SiLU);  // {32,H,W}
    // The official fixture's fe_first_conv / fe_l2 files hold the RIGHT view (measured; its README
    // says left), so those names trace the right view and *_left the left one.
    tr(left ? "fe_first_conv_left" : "fe_first_conv", a.full_a);
    mbconv(w.l1[0], a.full_a, a.half_a, nullptr, a.half_dw, a.se32);            // {32,H/2,W/2}
    mbconv(w.l1[1], a.half_a, a.half_b, nullptr, a.half_dw, a.se32);            // {32,H/2,W/2}
    mbconv(w.l2[0], a.half_b, a.fe_l2, &a.half_e192, a.q_dw192, a.se192);       // {64,h,w}
    tr(left ? "fe_l2_left" : "fe_l2", a.fe_l2);
    mbconv(w.l3[0], a.fe_l2, a.q_a, &a.q_e384, a.q_dw384, a.se384);  // {128,h,w}
    mbconv(w.l3[1], a.q_a, a.q_b, &a.q_e768, a.q_dw768, a.se768);    // {128,h,w}
    mbconv(w.l4[0], a.q_b, a.q_a, &a.q_e768, a.q_dw768, a.se768);    // {128,h,w}
    mbconv(w.l4[1], a.q_a, feat, &a.q_e768, a.q_dw768, a.se768);     // {128,h,w}
  }

  // Depth branch on the left view's l2 output: F_att {32,h,w}.
  void depth_branch(const NetWeights& w, Tensor& fatt) {
    mbconv(w.depth_l1[0], a.fe_l2, a.d_a, &a.q_e384, a.q_dw384, a.se384);  // {64,h,w}
    mbconv(w.depth_l1[1], a.d_a, a.d_b, &a.q_e384, a.q_dw384, a.se384);    // {64,h,w}
    mbconv(w.depth_l2[0], a.d_b, a.d_c, &a.q_e384, a.q_dw384, a.se384);    // {32,h,w}
    mbconv(w.depth_l3[0], a.d_c, a.d_d, &a.q_e192, a.q_dw192, a.se192);    // {32,h,w}
    mbconv(w.depth_l3[1], a.d_d, fatt, &a.q_e192, a.q_dw192, a.se192);     // {32,h,w}
  }

  // Hourglass (docs/design.md, "Hourglass"): x {32,D,h,w} -> out {32,D,h,w} (out must not alias x).
  void hourglass(const HourglassW& g, const Tensor& x, Tensor& out, const std::string& trace_att = "") {
    conv3(x, a.hg_c1, g.conv1, Act::ReLU);          // {64,D/2,h/2,w/2}
    conv3(a.hg_c1, a.hg_c2, g.conv2, Act::ReLU);    // {64,D/2,h/2,w/2}
    conv3(a.hg_c2, a.hg_c3, g.conv3, Act::ReLU);    // {128,D/4,h/4,w/4}
    conv3(a.hg_c3, a.hg_c4, g.conv4, Act::ReLU);    // {128,D/4,h/4,w/4}
    attention(a.hg_c4, a.hg_a, g.att);              // {128,D/4,h/4,w/4}, replaces conv4
    if (!trace_att.empty()) tr(trace_att, a.hg_a);
    conv3(a.hg_c2, a.hg_c1, g.redir2, Act::None);            // redir2(c2) {64,D/2,h/2,w/2}
    deconv(a.hg_a, a.hg_c5, g.conv5, Act::ReLU, &a.hg_c1);   // ReLU(conv5(a) + redir2(c2))
    conv3(x, out, g.redir1, Act::None);                      // redir1(x) {32,D,h,w}, into out
    deconv(a.hg_c5, out, g.conv6, Act::ReLU, &out);          // ReLU(conv6(c5) + redir1(x)), in place
  }
};

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

ShapeList expected_weights() {
  Loader l(nullptr, nullptr);
  l.network();
  return l.expected;
}

NetWeights load_network(rt::Context& ctx, const WeightMap& weights, const std::string& file) {
  check_weight_names(weights, expected_weights(), file);
  Loader l(&ctx, &weights);
  return l.network();
}

Plan plan(int H, int W, int maxdisp, bool want_probability, bool trace, bool half, bool features_only) {
  const int h = H / 4, w = W / 4, D = maxdisp / 4;
  const Phase P = Phase::Persistent, F = Phase::Features, V = Phase::Volumes;
#define SLOT(field, shape, phase) Slot{#field, shape, phase, &Activations::field, rt::DType::F32, 0}
#define SHAPE(...) std::vector<int>{__VA_ARGS__}
  Plan p = {
      SLOT(left, SHAPE(3, H, W), P), SLOT(right, SHAPE(3, H, W), P),
      SLOT(full_a, SHAPE(32, H, W), F), SLOT(full_b, SHAPE(32, H, W), F),
      SLOT(half_a, SHAPE(32, H / 2, W / 2), F), SLOT(half_b, SHAPE(32, H / 2, W / 2), F),
      SLOT(half_dw, SHAPE(32, H / 2, W / 2), F), SLOT(half_e192, SHAPE(192, H / 2, W / 2), F),
      SLOT(se32, SHAPE(32), F), SLOT(se192, SHAPE(192), F), SLOT(se384, SHAPE(384), F), SLOT(se768, SHAPE(768), F),
      SLOT(q_dw192, SHAPE(192, h, w), F), SLOT(q_e192, SHAPE(192, h, w), F),
      SLOT(q_e384, SHAPE(384, h, w), F), SLOT(q_dw384, SHAPE(384, h, w), F),
      SLOT(q_e768, SHAPE(768, h, w), F), SLOT(q_dw768, SHAPE(768, h, w), F),
      SLOT(fe_l2, SHAPE(64, h, w), F), SLOT(q_a, SHAPE(128, h, w), F), SLOT(q_b, SHAPE(128, h, w), F),
      SLOT(d_a, SHAPE(64, h, w), F), SLOT(d_b, SHAPE(64, h, w), F), SLOT(d_c, SHAPE(32, h, w), F), SLOT(d_d, SHAPE(32, h, w), F),
      SLOT(feat_l, SHAPE(128, h, w), P), SLOT(feat_r, SHAPE(128, h, w), P),
      SLOT(fatt, SHAPE(32, h, w), P), SLOT(chatt, SHAPE(32, h, w), P),
      SLOT(vA, SHAPE(32, D, h, w), V), SLOT(vB, SHAPE(32, D, h, w), V), SLOT(cagg, SHAPE(32, D, h, w), V),
      SLOT(hg_c1, SHAPE(64, D / 2, h / 2, w / 2), V), SLOT(hg_c2, SHAPE(64, D / 2, h / 2, w / 2), V),
      SLOT(hg_c5, SHAPE(64, D / 2, h / 2, w / 2), V),
      SLOT(hg_c3, SHAPE(128, D / 4, h / 4, w / 4), V), SLOT(hg_c4, SHAPE(128, D / 4, h / 4, w / 4), V),
      SLOT(hg_a, SHAPE(128, D / 4, h / 4, w / 4), V),
      SLOT(att, SHAPE(1, D, h, w), V), SLOT(logits, SHAPE(1, D, h, w), V),
      SLOT(disp, SHAPE(H, W), P), SLOT(depth, SHAPE(H, W), P), SLOT(conf, SHAPE(H, W), P),
      SLOT(se_given, SHAPE(kSEChannels), P), SLOT(se_share, SHAPE(kSEChannels), P),
  };
  {
    // The 1x1 convolutions' packed input on CPUs (src/ops/conv2d.cpp): at most the largest 1x1 input,
    // {768, H/4 * W/4} or {32, H/2 * W/2}, pixels rounded up to a tile of at most 64.
    const uint64_t px4 = (uint64_t(H / 4) * (W / 4) + 63) / 64 * 64, px2 = (uint64_t(H / 2) * (W / 2) + 63) / 64 * 64;
    p.push_back(768 * px4 >= 32 * px2 ? SLOT(pack, SHAPE(768, int(px4)), F) : SLOT(pack, SHAPE(32, int(px2)), F));
  }
  if (want_probability) p.push_back(SLOT(prob, SHAPE(maxdisp, H, W), P));
  if (trace) p.push_back(SLOT(trace_volume_diff, SHAPE(32, D, h, w), P));
#undef SHAPE
#undef SLOT
  if (features_only) {
    // The feature extraction alone (TileRun::features_only): its scratch gets buffers of its own.
    const std::vector<std::string> out3d = {"chatt", "disp", "depth", "conf", "prob", "trace_volume_diff"};
    p.erase(std::remove_if(p.begin(), p.end(), [&](const Slot& s) {
              return s.phase == V || std::find(out3d.begin(), out3d.end(), s.name) != out3d.end();
            }), p.end());
  }
  // Overlays of the feature scratch (Slot::overlay): in the order of Fwd::features / depth_branch,
  // at most one slot of each group is live at a time.
  for (Slot& s : p) {
    if (s.name == "full_a" || s.name == "half_e192" || s.name == "q_e192" || s.name == "q_e384" || s.name == "q_e768")
      s.overlay = 1;
    if (s.name == "full_b" || s.name == "half_dw" || s.name == "q_dw192" || s.name == "q_dw384" || s.name == "q_dw768")
      s.overlay = 2;
    // l1.0's output until l2.0, l3.0's output (l3, l4), then depth_l1.0's and depth_l2.0's.
    if (s.name == "half_a" || s.name == "q_a" || s.name == "d_a" || s.name == "d_c") s.overlay = 3;
    if (s.name == "half_b" || s.name == "q_b" || s.name == "d_b" || s.name == "d_d") s.overlay = 4;
    if (half && (s.phase == V || s.name == "trace_volume_diff")) s.dtype = rt::DType::F16;
  }
  return p;
}

uint64_t Slot::bytes() const {
  uint64_t n = rt::elem_size(dtype);
  for (int d : shape) n *= uint64_t(d);
  return n;
}

std::vector<Placement> pack(const Plan& p, uint64_t align) {
  if (align == 0) align = 1;
  std::vector<Placement> out(p.size());
  // Free space left in each volume buffer (first-fit, largest feature slots first).
  std::vector<std::pair<int, uint64_t>> hosts;  // (slot index, bytes used)
  for (size_t i = 0; i < p.size(); ++i)
    if (p[i].phase == Phase::Volumes) hosts.push_back({int(i), 0});
  // The feature slots, an overlay group as one item of its largest member's size (the leader).
  std::vector<size_t> feats;
  std::map<int, size_t> leader;
  for (size_t i = 0; i < p.size(); ++i) {
    if (p[i].phase != Phase::Features) continue;
    if (p[i].overlay == 0) {
      feats.push_back(i);
    } else if (!leader.count(p[i].overlay) || p[i].bytes() > p[leader[p[i].overlay]].bytes()) {
      leader[p[i].overlay] = i;
    }
  }
  for (const auto& g : leader) feats.push_back(g.second);
  std::stable_sort(feats.begin(), feats.end(), [&](size_t a, size_t b) { return p[a].bytes() > p[b].bytes(); });
  for (size_t i : feats) {
    for (auto& h : hosts) {
      const uint64_t off = (h.second + align - 1) / align * align;
      if (off + p[i].bytes() <= p[h.first].bytes()) {
        out[i] = {h.first, off};
        h.second = off + p[i].bytes();
        break;
      }
    }
  }
  // The other members of a group: the leader's region (inside a volume, or the leader's own buffer).
  for (size_t i = 0; i < p.size(); ++i) {
    if (p[i].phase != Phase::Features || p[i].overlay == 0) continue;
    const size_t l = leader[p[i].overlay];
    if (i == l) continue;
    out[i] = out[l].parent >= 0 ? out[l] : Placement{int(l), 0};
  }
  return out;
}

uint64_t scratch_bytes(int H, int W, int maxdisp, bool half) {
  // Attention input {128, D/4, h/4, w/4} with h/4, w/4 padded to multiples of 4 (cl/attention.cl).
  const uint64_t d = maxdisp / 16, hh = H / 16, ww = W / 16, hp = (hh + 3) / 4 * 4, wp = (ww + 3) / 4 * 4;
  // The 1x1 convs' packed input on CPUs (src/ops/conv2d.cpp) is the workspace slot `pack` (lent to
  // the context as that scratch), not counted here.
  return (half ? 2 : 4) * (3 * 128 * d * hp * wp + 128 * d * hh * ww);
}

uint64_t plan_bytes(const Plan& p, uint64_t align) {
  const auto place = pack(p, align);
  uint64_t b = 0;
  for (size_t i = 0; i < p.size(); ++i)
    if (place[i].parent < 0) b += p[i].bytes();
  return b;
}

void Workspace::prepare(int height, int width, int maxdisp, bool want_probability, bool trace, bool features_only) {
  const std::string key = std::to_string(height) + "x" + std::to_string(width) + "/" + std::to_string(maxdisp) +
                          (want_probability ? "p" : "") + (trace ? "t" : "") + (features_only ? "f" : "");
  if (key == key_) return;
  clear();
  Plan p = plan(height, width, maxdisp, want_probability, trace, ctx_.settings().precision == Precision::FP16,
                features_only);
  const auto place = pack(p, ctx_.limits().base_align);
  // The buffers of their own first, then the regions inside them.
  for (size_t i = 0; i < p.size(); ++i)
    if (place[i].parent < 0) acts_.*p[i].field = ctx_.tensor(p[i].shape, "workspace '" + p[i].name + "'", p[i].dtype);
  for (size_t i = 0; i < p.size(); ++i) {
    if (place[i].parent < 0) continue;
    rt::Tensor& t = acts_.*p[i].field;
    t.shape = p[i].shape;
    t.dtype = p[i].dtype;
    t.buf = ctx_.sub_buffer((acts_.*p[place[i].parent].field).buf, place[i].offset, p[i].bytes(),
                            "workspace '" + p[i].name + "'");
  }
  // The packed-input scratch of the 1x1 convolutions, lent to the context (a region of the root buffer:
  // OpenCL has no sub-buffers of sub-buffers).
  for (size_t i = 0; i < p.size(); ++i) {
    if (p[i].field != &Activations::pack) continue;
    const bool own = place[i].parent < 0;
    const rt::Buffer& root = own ? acts_.pack.buf : (acts_.*p[place[i].parent].field).buf;
    ctx_.lend_scratch("conv2d.packed_input", ctx_.sub_buffer(root, own ? 0 : place[i].offset, p[i].bytes(),
                                                             "workspace 'pack' (lent)"));
  }
  plan_ = std::move(p);
  key_ = key;
}

void Workspace::clear() {
  ctx_.lend_scratch("conv2d.packed_input", rt::Buffer());
  acts_ = Activations{};
  plan_.clear();
  key_.clear();
}

rt::Tensor& Workspace::at(const std::string& slot) {
  for (const Slot& s : plan_)
    if (s.name == slot) return acts_.*s.field;
  throw DeviceError("internal: workspace slot '" + slot + "' is not planned");
}

rt::Tensor& hourglass_forward(rt::Context& ctx, const NetWeights& w, Workspace& ws, const std::string& which,
                              const TraceFn& trace) {
  Activations& a = ws.acts();
  const HourglassW* g = which == "volume_agg.4" ? &w.agg4 : which == "dres_att_dis.2" ? &w.dres_att2
                        : which == "dres1" ? &w.dres1 : nullptr;
  if (!g) throw InputError("hourglass_forward: no hourglass '" + which + "' (volume_agg.4, dres_att_dis.2, dres1)");
  Fwd f{ctx, a, trace, nullptr};
  f.hourglass(*g, a.vA, a.vB, trace ? "attention" : "");
  return a.vB;
}

ForwardOutputs forward(rt::Context& ctx, const NetWeights& w, Workspace& ws, int maxdisp, bool want_probability,
                       StageTimes* times, const TraceFn& trace, std::map<std::string, double>* layer_macs,
                       bool want_confidence, std::map<std::string, LayerCost>* layer_cost, const TileRun* tile) {
  Activations& a = ws.acts();
  if (want_probability && !a.prob.buf) throw DeviceError("internal: workspace slot 'prob' is not planned");
  if (trace && !a.trace_volume_diff.buf) throw DeviceError("internal: workspace slot 'trace_volume_diff' is not planned");
  Fwd f{ctx, a, trace, layer_macs, layer_cost, tile};
  const int h = a.feat_l.dim(1), wq = a.feat_l.dim(2), D = maxdisp / 4, H = a.left.dim(1), W = a.left.dim(2);
  auto t0 = std::chrono::steady_clock::now();
  auto stage_done = [&](const char* name) {
    if (!times) return;
    ctx.finish(name);
    (*times)[name] += ms_since(t0);
    t0 = std::chrono::steady_clock::now();
  };

  // 1. Features of both views ({128,h,w}) and the depth branch of the left view.
  f.features(a.left, a.feat_l, w, true);
  f.tr("features_left", a.feat_l);
  f.depth_branch(w, a.fatt);  // F_att {32,h,w}
  f.tr("fe_depth_l3", a.fatt);
  f.features(a.right, a.feat_r, w, false);
  f.tr("features_right", a.feat_r);
  if (f.se_offset != kSEChannels)
    throw DeviceError("internal: the SE blocks hold " + std::to_string(f.se_offset) + " channels, not kSEChannels");
  ForwardOutputs out;
  if (tile && tile->features_only) {
    stage_done("feature extraction");
    return out;
  }
  f.tally("channel_attention", cost::elementwise(double(a.fatt.numel()), 3));  // exp, add, divide
  ops::activation(ctx, a.fatt, a.chatt, Act::Sigmoid, "channel_attention");  // A {32,h,w}
  f.tr("channel_attention", a.chatt);
  f.tally("depth_regression", cost::depth_regression(a.fatt.dim(0), h, wq, H, W));
  ops::depth_regression(ctx, a.fatt, a.depth, tile ? tile->frame : ops::Frame{});  // Z {H,W}
  stage_done("feature extraction");

  // 2. Group-wise difference volume times the channel attention: V {32,D,h,w}.
  if (trace) {
    ops::diff_volume(ctx, a.feat_l, a.feat_r, nullptr, a.trace_volume_diff);
    f.tr("volume_diff", a.trace_volume_diff);
  }
  f.tally("diff_volume", cost::diff_volume(a.feat_l.dim(0), a.vA.dim(0), D, h, wq));
  ops::diff_volume(ctx, a.feat_l, a.feat_r, &a.chatt, a.vA);
  f.tr("volume_attended", a.vA);
  stage_done("volume");

  // 3. volume_agg: C_agg {32,D,h,w}. Three volume buffers serve the whole 3D part: vA, vB, cagg.
  f.conv3(a.vA, a.vB, w.agg0, Act::ReLU);
  f.conv3(a.vB, a.vA, w.agg2, Act::ReLU);
  f.hourglass(w.agg4, a.vA, a.vB, "volume_agg_4_attention_block");
  f.conv3(a.vB, a.vA, w.agg5, Act::ReLU);
  f.conv3(a.vA, a.vB, w.agg7, Act::ReLU);
  f.conv3(a.vB, a.cagg, w.agg9, Act::None);
  f.tr("volume_agg", a.cagg);

  // 4. Disparity attention logits att {1,D,h,w}.
  f.conv3(a.cagg, a.vA, w.dres_att0, Act::LeakyReLU);
  f.hourglass(w.dres_att2, a.vA, a.vB);
  f.conv3(a.vB, a.vA, w.dres_att3, Act::LeakyReLU);
  f.conv3(a.vA, a.vB, w.cls_att0, Act::ReLU);
  f.conv3(a.vB, a.att, w.cls_att2, Act::None);
  f.tr("classif_att_dis", a.att);

  // 5. C_tda = C_agg * softmax_d(att) {32,D,h,w}, in place.
  f.tally("C_tda", cost::softmax_multiply(a.cagg.dim(0), D, h, wq));
  ops::softmax_d_multiply(ctx, a.cagg, a.att, a.cagg, "C_tda");

  // 6. logits = classif0(dres1(dres0(C_tda))) {1,D,h,w}.
  f.conv3(a.cagg, a.vA, w.dres0[0], Act::ReLU);
  f.conv3(a.vA, a.vB, w.dres0[1], Act::ReLU);
  f.conv3(a.vB, a.vA, w.dres0[2], Act::ReLU);
  f.hourglass(w.dres1, a.vA, a.vB);
  f.tr("dres1", a.vB);
  f.conv3(a.vB, a.vA, w.cls0[0], Act::ReLU);
  f.conv3(a.vA, a.vB, w.cls0[1], Act::ReLU);
  f.conv3(a.vB, a.vA, w.cls0[2], Act::ReLU);
  f.conv3(a.vA, a.logits, w.cls0[3], Act::None);
  f.tr("classif0", a.logits);
  stage_done("aggregation");

  // 7. Trilinear upsampling to {maxdisp,H,W}, softmax over disparity, soft-argmin: disp {H,W}.
  out.probability = want_probability ? &a.prob : nullptr;
  out.confidence = want_confidence ? &a.conf : nullptr;
  f.tally("regression", cost::disparity_regression(D, h, wq, maxdisp, H, W));
  ops::disparity_regression(ctx, a.logits, maxdisp, a.disp, out.probability, "regression", out.confidence,
                            tile ? tile->frame : ops::Frame{});
  stage_done("regression");
  out.disparity = &a.disp;
  out.depth_norm = &a.depth;
  out.channel_attention = &a.chatt;
  return out;
}

}  // namespace dvanet::net
