// dvanet_tune, per-layer paths (layers.hpp). Each convolution shape class of the network (op, cin,
// cout, k, stride: the key of the tuning file's `layer` lines) is timed at the size the network gives
// it for the chosen input, once per path it can take:
//   conv3d k3 s1   winograd2, winograd4 (where its block fits), winograd2-chunked, direct (5 tiles; on the
//                  dominant 32 -> 32 layer also 4 work-groups LW x LC with the default tile), clblast
//   conv3d other   direct (5 tiles), clblast
//   deconv3d       direct (5 tiles; its only kernel)
//   conv2d dense   direct, clblast (k > 1 and the 1x1 layers; depthwise layers always run direct)
// A path whose launch does not run the kernel it names on this device (e.g. F(4) where its local
// memory block does not fit) is shown as "-" and never chosen; one whose first timed run is over
// twice the best so far is timed once only (shown as ">ms").
#include "dvanet_tune/layers.hpp"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <iterator>

#include "cli_util.hpp"
#include "model/model_access.hpp"
#include "model/self_test.hpp"
#include "ops/op_util.hpp"

namespace dvanet::tune {

using cli::randn;

namespace {

// The median of `runs` timed runs of fn after a warm-up (the one timing loop of the tuner). With a
// finite cap_ms (the per-layer search: twice the best so far), a candidate whose first timed run
// takes more than cap_ms is not run again: that run is its figure (printed with '>'; it cannot
// win); one whose warm-up takes over cap_ms + 10 s (program builds included) is not timed at all:
// the warm-up is its figure. `capped` says which.
double time_runs(rt::Context& ctx, int runs, double cap_ms, bool& capped, const std::function<void()>& fn) {
  const auto w0 = std::chrono::steady_clock::now();
  fn();
  ctx.finish("tune warm-up");
  const double warm = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - w0).count();
  capped = warm > cap_ms + 10000;
  if (capped) return warm;
  std::vector<double> t;
  for (int r = 0; r < runs; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    fn();
    ctx.finish("tune");
    t.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count());
    if (r == 0 && t[0] > cap_ms) {
      capped = true;
      break;
    }
  }
  return cli::median(t);
}

}  // namespace

double time_ms(rt::Context& ctx, int runs, const std::function<void()>& fn) {
  bool capped = false;
  return time_runs(ctx, runs, HUGE_VAL, capped, fn);
}

namespace {

using rt::LayerChoice;
using rt::LayerPath;

struct Spec {
  const char* op;  // conv3d | deconv3d | conv2d
  int cin, cout, k, s;
  int level;   // 3D: the input's volume level (0 = {maxdisp/4, H/4, W/4}, 1, 2 = halved once, twice);
               // 2D: the input at H / 2^level
  int count;   // layers of this class in one forward pass (2D: per view)
  bool scale;  // 2D: the MBConv project convolution, which reads its input scaled by the SE
};

// The convolution shape classes of DVANet (src/model/network.cpp, Loader::network()).
const Spec kSpecs[] = {
    {"conv3d", 32, 32, 3, 1, 0, 14, false},  {"conv3d", 32, 1, 3, 1, 0, 2, false},
    {"conv3d", 32, 64, 3, 2, 0, 3, false},   {"conv3d", 64, 64, 3, 1, 1, 3, false},
    {"conv3d", 64, 128, 3, 2, 1, 3, false},  {"conv3d", 128, 128, 3, 1, 2, 3, false},
    {"conv3d", 32, 32, 1, 1, 0, 3, false},   {"conv3d", 64, 64, 1, 1, 1, 3, false},
    {"deconv3d", 128, 64, 3, 2, 2, 3, false}, {"deconv3d", 64, 32, 3, 2, 1, 3, false},
    {"conv2d", 3, 32, 9, 1, 0, 1, false},    {"conv2d", 32, 32, 7, 1, 0, 1, false},
    {"conv2d", 32, 32, 5, 1, 0, 1, false},   {"conv2d", 32, 32, 1, 1, 1, 2, true},
    {"conv2d", 32, 192, 1, 1, 2, 3, false},  {"conv2d", 192, 64, 1, 1, 2, 1, true},
    {"conv2d", 64, 384, 1, 1, 2, 4, false},  {"conv2d", 384, 128, 1, 1, 2, 1, true},
    {"conv2d", 128, 768, 1, 1, 2, 3, false}, {"conv2d", 768, 128, 1, 1, 2, 3, true},
    {"conv2d", 384, 64, 1, 1, 2, 2, true},   {"conv2d", 384, 32, 1, 1, 2, 1, true},
    {"conv2d", 192, 32, 1, 1, 2, 2, true},
};

struct Candidate {
  std::string label;  // as printed: winograd2, direct 16x4, ...
  LayerChoice choice;
  const char* marker;  // a substring of the launch's `where` that proves the path ran ("" = direct)
};

bool ran_as(const std::string& where, const Candidate& c) {
  if (*c.marker) {
    if (where.find(c.marker) == std::string::npos) return false;
    return c.choice.path != LayerPath::Winograd2 || where.find("chunked") == std::string::npos;
  }
  return where.find("winograd") == std::string::npos && where.find("bias_act") == std::string::npos &&
         where.find("im2col") == std::string::npos;
}

// Direct tiles to try: the device's default for the layer first (k3s1: a 3x3x3 stride-1 conv3d, whose
// CPU default is 16x5), then the others of the device type, the nearest widths first.
std::vector<std::pair<int, int>> tiles(const rt::Context& ctx, int cout, bool even, bool quick, bool k3s1) {
  std::vector<std::pair<int, int>> all;
  const auto d = ops::detail3d::conv3d_tile(ctx, cout, even, "", k3s1);
  all.push_back({d.cob, d.xb});
  std::vector<std::pair<int, int>> more;
  if (cout < 4)
    more = {{1, 4}, {1, 16}, {4, 8}, {4, 4}};
  else if (ctx.limits().is_cpu)
    more = {{16, 4}, {16, 5}, {8, 8}, {16, 2}, {8, 4}, {16, 6}, {4, 8}};
  else
    more = {{8, 2}, {4, 4}, {4, 8}, {16, 4}, {8, 8}};
  for (auto t : more) {
    if (even && (t.first == 1 || t.second % 2)) continue;
    if (std::find(all.begin(), all.end(), t) == all.end()) all.push_back(t);
  }
  if (quick && all.size() > 2) all.resize(2);
  if (!quick && all.size() > 5) all.resize(5);
  return all;
}

// Work-groups {LW, LC} to try on the dominant layer (DVANET_CONV3D_LOCAL's meaning: LW along x,
// LC along the channel blocks), besides the launcher's own.
std::vector<std::pair<int, int>> locals(const rt::Context& ctx, bool quick) {
  std::vector<std::pair<int, int>> l;
  if (ctx.limits().is_cpu)
    l = {{4, 1}, {16, 1}, {32, 1}, {8, 2}};
  else
    l = {{32, 1}, {32, 2}, {64, 1}, {16, 4}};
  if (quick) l.resize(1);
  return l;
}

std::vector<int> dims3d(const LayerOptions& o, int level) {
  std::vector<int> d = {o.maxdisp / 4, o.height / 4, o.width / 4};
  for (int l = 0; l < level; ++l)
    for (int& v : d) v = ops::conv_out(v, 3, 2);
  return d;
}

std::pair<int, int> dims2d(const LayerOptions& o, int level) {
  int h = o.height, w = o.width;
  for (int l = 0; l < level; ++l) {
    h = ops::conv_out(h, 3, 2);
    w = ops::conv_out(w, 3, 2);
  }
  return {h, w};
}

}  // namespace

std::map<std::string, LayerChoice> tune_layers(rt::Context& ctx, const LayerOptions& o, const rt::Tuning& base) {
  std::map<std::string, LayerChoice> winners;
  std::printf("per-layer paths at %dx%d / maxdisp %d (median of %d after a warm-up; ms per layer):\n", o.height,
              o.width, o.maxdisp, o.runs);
  const auto t_start = std::chrono::steady_clock::now();
  unsigned seed = 100;
  for (size_t si = 0; si < std::size(kSpecs); ++si) {
    // --quick (tests): one class of each kind.
    if (o.quick && si != 0 && si != 2 && si != 8 && si != 11 && si != 18) continue;
    const Spec& sp = kSpecs[si];
    const std::string op = sp.op;
    const std::string key = rt::layer_key(sp.op, sp.cin, sp.cout, sp.k, sp.s);
    std::vector<Candidate> cands;
    if (op == "conv3d" && sp.k == 3 && sp.s == 1) {
      cands.push_back({"winograd2", {LayerPath::Winograd2, 0, 0}, "winograd F(2)"});
      cands.push_back({"winograd4", {LayerPath::Winograd4, 0, 0}, "winograd F(4)"});
      cands.push_back({"winograd2-chunked", {LayerPath::Winograd2Chunked, 0, 0}, "chunked"});
    }
    if (op != "conv2d") {
      ctx.set_tuning(base);
      const auto ts = tiles(ctx, sp.cout, op == "deconv3d", o.quick, op == "conv3d" && sp.k == 3 && sp.s == 1);
      for (auto [cob, xb] : ts)
        cands.push_back({"direct " + std::to_string(cob) + "x" + std::to_string(xb), {LayerPath::Direct, cob, xb}, ""});
      // The dominant layer (32 -> 32 at full resolution, 14 per pass): the default tile with other
      // work-groups {LW, LC} too (recorded in the `layer` line, tuning file version 3).
      if (si == 0)
        for (auto [lw, lc] : locals(ctx, o.quick))
          cands.push_back({"direct " + std::to_string(ts[0].first) + "x" + std::to_string(ts[0].second) + " L" +
                               std::to_string(lw) + "x" + std::to_string(lc),
                           {LayerPath::Direct, ts[0].first, ts[0].second, lw, lc}, ""});
    } else {
      cands.push_back({"direct", {LayerPath::Direct, 0, 0}, ""});
    }
    if (op != "deconv3d") cands.push_back({"clblast", {LayerPath::CLBlast, 0, 0}, "bias_act"});

    // The layer's tensors and random weights (He-like scale: values stay O(1) through the layer).
    ++seed;
    std::vector<int> ishape, oshape;
    if (op == "conv2d") {
      const auto [h, w] = dims2d(o, sp.level);
      ishape = {sp.cin, h, w};
      oshape = {sp.cout, ops::conv_out(h, sp.k, sp.s), ops::conv_out(w, sp.k, sp.s)};
    } else {
      const auto d = dims3d(o, sp.level);
      ishape = {sp.cin, d[0], d[1], d[2]};
      if (op == "deconv3d")
        oshape = {sp.cout, 2 * d[0], 2 * d[1], 2 * d[2]};
      else
        oshape = {sp.cout, ops::conv_out(d[0], sp.k, sp.s), ops::conv_out(d[1], sp.k, sp.s), ops::conv_out(d[2], sp.k, sp.s)};
    }
    size_t in_n = 1;
    for (int v : ishape) in_n *= size_t(v);
    const size_t kk = op == "conv2d" ? size_t(sp.k) * sp.k : size_t(sp.k) * sp.k * sp.k;
    const auto wts = randn(size_t(sp.cin) * sp.cout * kk, seed, 1.0f / std::sqrt(float(sp.cin * kk)));
    const auto bias = randn(size_t(sp.cout), seed + 1, 0.1f);
    rt::Tensor tin = ctx.from_host(randn(in_n, seed + 2, 1.0f), ishape, "tune.layer.in");
    rt::Tensor tout = ctx.tensor(oshape, "tune.layer.out");
    std::vector<float> sc(size_t(sp.cin));
    for (size_t i = 0; i < sc.size(); ++i) sc[i] = 0.5f + 0.5f * float(i % 7) / 7.0f;
    rt::Tensor tscale = ctx.from_host(sc, {sp.cin}, "tune.layer.scale");

    std::printf("  %-20s in %-18s x%-2d", key.c_str(), rt::shape_str(ishape).c_str(), sp.count);
    std::fflush(stdout);
    double best_ms = 1e300;
    const Candidate* best = nullptr;
    double wino2_ms = 0;
    for (const Candidate& c : cands) {
      rt::Tuning t = base;
      t.layers = {{key, c.choice}};
      ctx.set_tuning(t);
      ops::ConvWeights cw;
      if (op == "conv3d")
        cw = ops::conv3d_weights(ctx, wts, bias, sp.cout, sp.cin, sp.k, sp.s, "tune." + key);
      else if (op == "deconv3d")
        cw = ops::deconv3d_weights(ctx, wts, bias, sp.cin, sp.cout, "tune." + key);
      else
        cw = ops::conv2d_weights(ctx, wts, bias, sp.cout, sp.cin, sp.k, sp.s, 1, "tune." + key);
      std::string where;
      bool capped = false;
      const double ms = time_runs(ctx, o.runs, 2 * best_ms, capped, [&] {
        if (op == "conv3d")
          ops::conv3d(ctx, tin, tout, cw, ops::Act::ReLU);
        else if (op == "deconv3d")
          ops::deconv3d(ctx, tin, tout, cw, ops::Act::ReLU);
        else
          ops::conv2d(ctx, tin, tout, cw, sp.scale ? ops::Act::None : ops::Act::SiLU, nullptr,
                      sp.scale ? &tscale : nullptr);
        where = ctx.last_launch();
      });
      const bool ok = ran_as(where, c);
      if (ok)
        std::printf("  %s %s%.1f", c.label.c_str(), capped ? ">" : "", ms);
      else
        std::printf("  %s -", c.label.c_str());
      std::fflush(stdout);
      if (!ok) continue;
      if (c.choice.path == LayerPath::Winograd2) wino2_ms = ms;
      if (ms < best_ms) {
        best_ms = ms;
        best = &c;
      }
    }
    if (!best) throw DeviceError("dvanet_tune: no path of layer " + key + " ran on this device");
    LayerChoice win = best->choice;
    // F(4) rounds more than F(2): within 3 % (this machine's run-to-run noise) F(2) is kept.
    if (win.path == LayerPath::Winograd4 && wino2_ms > 0 && wino2_ms <= best_ms * 1.03) win.path = LayerPath::Winograd2;
    winners[key] = win;
    std::printf("  -> %s", rt::to_string(win.path));
    if (win.cob) std::printf(" %dx%d", win.cob, win.xb);
    if (win.lw) std::printf(" L%dx%d", win.lw, win.lc);
    std::printf("\n");
  }
  ctx.set_tuning(base);
  std::printf("  (%.0f s)\n", std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count());
  return winners;
}

bool validate_on_fixture(int device, const rt::Settings& settings, const std::string& weights,
                         const std::string& tuning_path, std::string& report) {
  const std::string fpath = selftest::fixture_path_for(weights);
  std::ifstream f(fpath, std::ios::binary);
  if (!f) throw InputError("self-test fixture " + fpath + ": cannot be read");
  const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  const selftest::Fixture fx = selftest::parse_fixture(bytes, fpath);
  ModelOptions mo;
  mo.device = device;
  mo.weights = weights;
  mo.maxdisp = fx.maxdisp;
  rt::Settings s = settings;
  s.tuning_file = tuning_path;
  Model m = ModelAccess::make(mo, s);
  const Outputs out = m.run(fx.left, fx.right);
  double sum = 0, mx = 0;
  bool finite = out.disparity.size() == fx.disparity.size();
  for (size_t i = 0; finite && i < out.disparity.size(); ++i) {
    const double e = std::fabs(double(out.disparity[i]) - fx.disparity[i]);
    if (!std::isfinite(e)) finite = false;
    sum += e;
    mx = std::max(mx, e);
  }
  const double mean = finite ? sum / double(out.disparity.size()) : NAN;
  const selftest::Bar bar = selftest::default_bar();
  char line[256];
  std::snprintf(line, sizeof line, "self-test fixture %dx%d/%d: mean %.3g px, max %.3g px (limits %.3g / %.3g)",
                fx.width, fx.height, fx.maxdisp, mean, mx, bar.mean, bar.max);
  report = line;
  return finite && mean <= bar.mean && mx <= bar.max;
}

}  // namespace dvanet::tune
