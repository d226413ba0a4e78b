// The plans of the 3D convolutions (ops/layer_plan.hpp): every decision of conv3d, deconv3d and the
// attention's 1x1x1 convolutions, taken once at weight upload. Precedence, for each decision: the
// settings (OpSettings: a global path, tile, work-group, mapping, staging, head), then the layer's
// entry of the per-layer table (the tuning file's, else the device type's built-in one; consulted
// where the global path is Auto), then the tuning file's global knobs, then the device-class
// defaults (runtime/device_class.cpp, where each default's reason is written).
#include <algorithm>
#include <sstream>

#include "ops/op_util.hpp"

namespace dvanet::ops {

namespace detail3d {

const rt::LayerChoice* layer_choice(const rt::Context& ctx, bool auto_path, const std::string& key) {
  if (!auto_path || key.empty()) return nullptr;
  return rt::find_layer(ctx.tuning(), defaults(ctx).cpu_layer_table, key);
}

Conv3dTile conv3d_tile(const rt::Context& ctx, int cout, bool even_xb, const std::string& key, bool k3s1) {
  Conv3dTile t;
  const auto& ops = ctx.settings().ops;
  // The table's tile applies whatever the global path (it tunes the direct kernel of that layer).
  const rt::LayerChoice* lc = layer_choice(ctx, true, key);
  if (ops.conv3d_cob) {
    t.cob = ops.conv3d_cob;  // the settings' override
    t.xb = ops.conv3d_xb;
  } else if (lc && lc->path == rt::LayerPath::Direct && lc->cob) {
    t.cob = lc->cob;  // this layer's entry of the per-layer table
    t.xb = lc->xb;
  } else if (ctx.tuning().conv3d_cob && cout >= 16) {
    t.cob = ctx.tuning().conv3d_cob;  // autotuned for this device (apps/dvanet_tune)
    t.xb = ctx.tuning().conv3d_xb;
  } else {
    // The device class's rule for this many channels (runtime/device_class.cpp says why).
    for (const rt::ClassTile& r : defaults(ctx).conv3d_tiles)
      if (cout >= r.min_cout) {
        t = {r.cob, k3s1 ? r.xb_k3s1 : r.xb};
        break;
      }
  }
  if (even_xb) {
    if (t.cob == 1) t.cob = 4;  // deconv3d has no scalar variant
    if (t.xb % 2) ++t.xb;
  }
  return t;
}

namespace {

// The interleaved mapping's work-group and staging (cl/conv3d_interleaved.cl): LW work-items along
// x (a GPU warp: 32; a CPU runtime's SIMD width: 8), LC channel blocks (all of them where LW*LC fits
// 256 work-items and the device, else the largest divisor of ncb that fits), and the input rows
// staged in local memory where it is the device's own (CL_LOCAL) and CIC channels' rows fit.
void interleaved_group(const rt::Context& ctx, DirectPlan& p, int ncb, int k, int stride, int lw_set, int lc_set) {
  const auto& ops = ctx.settings().ops;
  size_t cap = 256;
  if (ctx.limits().max_work_group) cap = std::min(cap, ctx.limits().max_work_group);
  const auto& mwi = ctx.limits().max_work_item_sizes;
  const size_t cap0 = mwi.size() > 0 ? std::min(cap, mwi[0]) : cap;
  const size_t cap1 = mwi.size() > 1 ? std::min(cap, mwi[1]) : cap;
  p.lw = lw_set ? lw_set : defaults(ctx).interleaved_lw;
  p.lw = int(std::max<size_t>(1, std::min<size_t>(size_t(p.lw), cap0)));
  const int want = lw_set ? lc_set : defaults(ctx).interleaved_all_blocks ? ncb : 1;
  p.lc = 1;
  for (int d = 1; d <= std::min(want, ncb); ++d)
    if (ncb % d == 0 && size_t(p.lw) * d <= cap && size_t(d) <= cap1) p.lc = d;
  p.cic = 0;
  if (rt::resolve(ops.conv3d_stage, ctx.limits().local_mem_dedicated)) {
    uint64_t lm = ctx.limits().local_mem;
    if (ops.local_mem_limit) lm = std::min<uint64_t>(lm, ops.local_mem_limit);
    const uint64_t avail = lm > 1024 ? lm - 1024 : 0;
    const uint64_t seg = uint64_t((p.lw * p.xb - 1) * stride + k);
    for (int c : {4, 2, 1})
      if (uint64_t(c) * k * k * seg * sizeof(float) <= avail) {
        p.cic = c;
        break;
      }
  }
}

}  // namespace

DirectPlan plan_direct3d(const rt::Context& ctx, int cout, int k, int stride, const std::string& key) {
  const auto& ops = ctx.settings().ops;
  const Conv3dTile t = conv3d_tile(ctx, cout, false, key, k == 3 && stride == 1);
  DirectPlan p;
  p.cob = t.cob;
  p.xb = t.xb;
  // The work-group {lw, lc}: the settings' (DVANET_CONV3D_LOCAL), else the layer's entry of the
  // per-layer table (tuning file version 3), else 0 = the mapping's own choice.
  int lw_set = ops.conv3d_lw, lc_set = ops.conv3d_lc;
  if (!lw_set) {
    const rt::LayerChoice* lc = layer_choice(ctx, true, key);
    if (lc && lc->path == rt::LayerPath::Direct && lc->lw) lw_set = lc->lw, lc_set = lc->lc;
  }
  // The Cout == 1 layers take conv3d_head where the device class says so (GPUs: lanes along x,
  // coalesced, Cin split over the work-group's second axis; Intel's CPU runtime, which maps
  // neighbouring work-items onto SIMD lanes), or where the settings force it: LW along x, LC
  // input-channel slices (a power of two), XB positions per work-item (the settings' tile, else 4).
  if (cout == 1 && t.cob == 1 && rt::resolve(ops.conv3d_head, defaults(ctx).conv3d_head)) {
    p.map = DirectMap::Head;
    p.xb = ops.conv3d_cob ? t.xb : 4;
    p.lw = lw_set ? lw_set : defaults(ctx).head_lw;
    p.lc = lw_set ? lc_set : defaults(ctx).head_lc;
    const auto& mwi = ctx.limits().max_work_item_sizes;
    if (mwi.size() > 1)
      p.lw = int(std::min<size_t>(size_t(p.lw), mwi[0])), p.lc = int(std::min<size_t>(size_t(p.lc), mwi[1]));
    int p2 = 1;
    while (p2 * 2 <= p.lc) p2 *= 2;
    p.lc = p2;
    return p;
  }
  // The interleaved mapping where the device class takes it (GPUs: coalesced loads and stores) or the
  // settings force it; else the row mapping (CPUs), or its linear form where the settings ask.
  const rt::Conv3dMap map = ops.conv3d_map;
  if (map == rt::Conv3dMap::Interleaved || (map == rt::Conv3dMap::Auto && defaults(ctx).conv3d_interleaved)) {
    p.map = DirectMap::Interleaved;
    interleaved_group(ctx, p, (cout + t.cob - 1) / t.cob, k, stride, lw_set, lc_set);
    return p;
  }
  p.map = map == rt::Conv3dMap::Linear ? DirectMap::Linear : DirectMap::Rows;
  p.lw = lw_set;
  p.lc = lc_set;
  return p;
}

std::string direct_options(const DirectPlan& p, int k, int stride, bool half) {
  std::ostringstream opt;
  opt << "-DK=" << k << " -DSTRIDE=" << stride << " -DCOB=" << p.cob << " -DXB=" << p.xb;
  switch (p.map) {
    case DirectMap::Head: opt << " -DLW=" << p.lw << " -DLC=" << p.lc; break;
    case DirectMap::Interleaved:
      opt << " -DLW=" << p.lw << " -DLC=" << p.lc << " -DLSTAGE=" << (p.cic ? 1 : 0);
      if (p.cic) opt << " -DCIC=" << p.cic;
      break;
    case DirectMap::Rows:
    case DirectMap::Linear: opt << " -DLINEAR=" << (p.map == DirectMap::Linear ? 1 : 0); break;
  }
  opt << half_opt(half);
  return opt.str();
}

Conv3dPlan plan_conv3d(const rt::Context& ctx, int cin, int cout, int k, int stride) {
  const auto& ops = ctx.settings().ops;
  Conv3dPlan p;
  p.key = rt::layer_key("conv3d", cin, cout, k, stride);
  p.direct = plan_direct3d(ctx, cout, k, stride, p.key);
  const Conv3dPath gp = ops.conv3d_path;
  // Auto: the layer's entry of the per-layer table (tuning file, else the device type's built-in one).
  const rt::LayerChoice* lc = layer_choice(ctx, gp == Conv3dPath::Auto, p.key);
  if (gp == Conv3dPath::CLBlast || (lc && lc->path == rt::LayerPath::CLBlast)) {
    p.route = Conv3dRoute::CLBlast;
    p.gemm_copy = true;
    return p;
  }
  // Without a table entry, Auto: Winograd for the k3 s1 layers with at least 16 output channels
  // (below that the padded channel block wastes most of the products; the network's 32 -> 1
  // classifiers stay direct unless the table says otherwise). F(4) where the table says winograd4,
  // F(2) for its other Winograd entries, else the settings' m.
  const bool wino = lc ? lc->path == rt::LayerPath::Winograd2 || lc->path == rt::LayerPath::Winograd4 ||
                             lc->path == rt::LayerPath::Winograd2Chunked
                       : gp == Conv3dPath::Winograd || (gp == Conv3dPath::Auto && cout >= 16);
  if (wino && k == 3 && stride == 1) {
    const int want = lc ? (lc->path == rt::LayerPath::Winograd4 ? 4 : 2) : ops.winograd_m;
    p.wino = wino_plan(ctx, cin, cout, want, lc && lc->path == rt::LayerPath::Winograd2Chunked);
    if (p.wino.m) p.route = Conv3dRoute::Winograd;
  }
  return p;
}

// deconv3d's tile: the settings' override (OpSettings::conv3d_cob/xb) or the layer's entry of the
// per-layer table as for conv3d (conv3d_tile), else this kernel's own default: on CPUs 8 channels x
// 8 positions (PoCL and Intel, AMD EPYC: 64->32 and 128->64 at 256x512/192, 47-61 GFLOP per
// CPU-second vs 41-57 for conv3d's 16 x 4; bench/RESULTS_ARCHIVE.md), on GPUs conv3d's (8 x 4, or
// narrower below 8 channels). The conv3d tile of a tuning file is not used here: it was measured on
// the conv3d kernel.
DirectPlan plan_deconv3d(const rt::Context& ctx, int cin, int cout) {
  const std::string key = rt::layer_key("deconv3d", cin, cout, 3, 2);
  const rt::LayerChoice* lc = layer_choice(ctx, true, key);
  const bool chosen = ctx.settings().ops.conv3d_cob || (lc && lc->path == rt::LayerPath::Direct && lc->cob);
  const auto& own = defaults(ctx).deconv3d_tiles;
  Conv3dTile t;
  if (chosen || !own[0].cob)
    t = conv3d_tile(ctx, cout, true, key);
  else
    t = cout >= own[0].min_cout ? Conv3dTile{own[0].cob, own[0].xb} : Conv3dTile{own[1].cob, own[1].xb};
  DirectPlan p;
  p.cob = t.cob;
  p.xb = t.xb;
  return p;
}

}  // namespace detail3d
}  // namespace dvanet::ops
