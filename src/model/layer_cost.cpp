// Layer costs and the roofline table (src/model/layer_cost.hpp, include/dvanet/roofline.hpp;
// docs/design.md, "Roofline"). All counts in double: the largest layers are ~1e11 FLOPs.
#include "model/layer_cost.hpp"

#include <algorithm>
#include <cstdio>
#include <sstream>

#include "dvanet/roofline.hpp"

namespace dvanet {
namespace net::cost {

namespace {
constexpr double F = 4;  // bytes per float
LayerCost make(const char* kind, double flops, double read, double written, double gemm = 0) {
  return LayerCost{kind, flops, gemm, read, written};
}
double ceil_div(double a, double b) { return double((long long)((a + b - 1) / b)); }
}  // namespace

LayerCost conv2d(int cin, int cout, int k, int groups, int ih, int iw, int oh, int ow, bool residual, bool scale) {
  const double out = double(cout) * oh * ow, taps = double(cin / groups) * k * k;
  const double read = F * (double(cin) * ih * iw + cout * taps + cout + (residual ? out : 0) + (scale ? cin : 0));
  const char* kind = k == 1 ? "MBConv pointwise" : groups > 1 ? "MBConv depthwise" : "first convs";
  return make(kind, 2 * out * taps, read, F * out);
}

LayerCost conv3d(int cin, int cout, int k, int D, int H, int W, int oD, int oH, int oW, bool residual, int wino_m,
                 int wino_cob) {
  const double out = double(cout) * oD * oH * oW, kkk = double(k) * k * k;
  const double flops = 2 * out * cin * kkk;
  const double in_bytes = F * (double(cin) * D * H * W + cout + (residual ? out : 0));
  if (wino_m > 0 && k == 3) {
    const double a = wino_m + 2, pos = a * a * a;
    const double coutp = ceil_div(cout, std::max(1, wino_cob)) * std::max(1, wino_cob);
    const double tiles = ceil_div(oD, wino_m) * ceil_div(oH, wino_m) * ceil_div(oW, wino_m);
    return make("Winograd 3x3x3", flops, in_bytes + F * pos * cin * coutp, F * out, 2 * tiles * pos * cin * coutp);
  }
  const char* kind = cout == 1 ? "32->1 heads" : k == 1 ? "conv3d 1x1x1" : oD < D ? "conv3d 3x3x3 stride 2"
                                                                                   : "conv3d 3x3x3 direct";
  return make(kind, flops, in_bytes + F * double(cout) * cin * kkk, F * out);
}

LayerCost deconv3d(int cin, int cout, int D, int H, int W, bool residual) {
  const double in = double(cin) * D * H * W, out = 8.0 * cout * D * H * W;
  return make("deconvolution", 2 * in * cout * 27, F * (in + 27.0 * cin * cout + cout + (residual ? out : 0)), F * out);
}

LayerCost attention(int c, double tokens) {
  const double C = c;
  return make("attention", 2 * tokens * (4 * C * C + 128 * C), F * (C * tokens + 4 * C * C + 4 * C), F * C * tokens);
}

LayerCost squeeze_excite(int c, int sq, int H, int W) {
  const double n = double(c) * H * W;
  return make("MBConv SE", n + 4.0 * c * sq, F * (n + 2.0 * c * sq + sq + c), F * c);
}

LayerCost diff_volume(int c, int groups, int D, int h, int w) {
  const double out = double(groups) * D * h * w, cpg = double(c / groups);
  return make("volume", out * (2 * cpg + 1), F * (2.0 * c * h * w + double(groups) * h * w), F * out);
}

LayerCost softmax_multiply(int c, int D, int h, int w) {
  const double cells = double(D) * h * w;
  return make("softmax/regression", cells * (4 + c), F * (c + 1) * cells, F * c * cells);
}

LayerCost disparity_regression(int D, int h, int w, int maxdisp, int H, int W) {
  return make("softmax/regression", 21.0 * maxdisp * H * W, F * double(D) * h * w, F * double(H) * W);
}

LayerCost elementwise(double n, double flops_per_value) { return make("other", n * flops_per_value, F * n, F * n); }

LayerCost depth_regression(int c, int h, int w, int H, int W) {
  return make("other", 13.0 * c * H * W, F * double(c) * h * w, F * double(H) * W);
}

void add(LayerCost& a, const LayerCost& b) {
  if (a.kind.empty()) a.kind = b.kind;
  a.flops += b.flops;
  a.gemm_flops += b.gemm_flops;
  a.bytes_read += b.bytes_read;
  a.bytes_written += b.bytes_written;
}

}  // namespace net::cost

namespace {

void finish(RooflineRow& r, double ceiling) {
  const double s = r.ms * 1e-3;
  r.gflops = s > 0 ? r.flops / s * 1e-9 : 0;
  r.gemm_gflops = s > 0 ? r.gemm_flops / s * 1e-9 : 0;
  const double real = r.gemm_flops > 0 ? r.gemm_gflops : r.gflops;
  r.pct_ceiling = ceiling > 0 ? 100 * real / ceiling : 0;
  const double bytes = r.bytes_read + r.bytes_written;
  r.intensity = bytes > 0 ? r.flops / bytes : 0;
}

void accumulate(RooflineRow& g, const RooflineRow& r) {
  g.ms += r.ms;
  g.flops += r.flops;
  // The gemm column of a mixed row counts every layer's executed arithmetic: the GEMM of the Winograd
  // layers, the nominal FLOPs of the others.
  g.gemm_flops += r.gemm_flops;
  g.bytes_read += r.bytes_read;
  g.bytes_written += r.bytes_written;
}

std::string esc(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\';
    o += c;
  }
  return o;
}

void row_json(std::ostringstream& o, const RooflineRow& r, double ceiling, double bandwidth) {
  o << "{\"name\": \"" << esc(r.name) << "\", \"kind\": \"" << esc(r.kind) << "\", \"layers\": " << r.layers
    << ", \"ms\": " << r.ms << ", \"flops\": " << r.flops << ", \"gemm_flops\": " << r.gemm_flops
    << ", \"bytes_read\": " << r.bytes_read << ", \"bytes_written\": " << r.bytes_written << ", \"gflops\": " << r.gflops
    << ", \"gemm_gflops\": " << r.gemm_gflops << ", \"pct_ceiling\": " << r.pct_ceiling
    << ", \"flops_per_byte\": " << r.intensity;
  if (bandwidth > 0) {
    const RooflineBound b = roofline_bound(r, ceiling, bandwidth);
    o << ", \"gbs\": " << b.gbs << ", \"pct_bandwidth\": " << b.pct_bandwidth
      << ", \"memory_bound\": " << (b.memory_bound ? "true" : "false") << ", \"pct_roof\": " << b.pct_roof;
  }
  o << "}";
}

}  // namespace

RooflineTable roofline(const std::map<std::string, double>& layer_ms, const std::map<std::string, LayerCost>& layer_cost,
                       double ceiling_gflops) {
  RooflineTable t;
  t.ceiling_gflops = ceiling_gflops > 0 ? ceiling_gflops : 0;
  std::map<std::string, RooflineRow> groups;
  t.total.name = t.total.kind = "total";
  t.total.layers = 0;
  for (const auto& [name, ms] : layer_ms) {
    RooflineRow r;
    r.name = name;
    r.ms = ms;
    auto it = layer_cost.find(name);
    if (it != layer_cost.end()) {
      r.kind = it->second.kind;
      r.flops = it->second.flops;
      r.gemm_flops = it->second.gemm_flops;
      r.bytes_read = it->second.bytes_read;
      r.bytes_written = it->second.bytes_written;
    } else {
      r.kind = "other";
    }
    finish(r, t.ceiling_gflops);
    t.layers.push_back(r);
    RooflineRow& g = groups[r.kind];
    if (g.name.empty()) {
      g.name = g.kind = r.kind;
      g.layers = 0;
    }
    ++g.layers;
    accumulate(g, r);
    ++t.total.layers;
    RooflineRow real = r;
    real.gemm_flops = r.gemm_flops > 0 ? r.gemm_flops : r.flops;
    accumulate(t.total, real);
  }
  for (auto& [k, g] : groups) {
    finish(g, t.ceiling_gflops);
    t.groups.push_back(g);
  }
  finish(t.total, t.ceiling_gflops);
  auto slowest = [](const RooflineRow& a, const RooflineRow& b) { return a.ms != b.ms ? a.ms > b.ms : a.name < b.name; };
  std::sort(t.layers.begin(), t.layers.end(), slowest);
  std::sort(t.groups.begin(), t.groups.end(), slowest);
  return t;
}

RooflineBound roofline_bound(const RooflineRow& r, double ceiling_gflops, double bandwidth_gbs) {
  RooflineBound b;
  const double s = r.ms * 1e-3, bytes = r.bytes_read + r.bytes_written;
  const double work = r.gemm_flops > 0 ? r.gemm_flops : r.flops;  // what the kernels execute
  b.gbs = s > 0 ? bytes / s * 1e-9 : 0;
  if (bandwidth_gbs <= 0) return b;
  b.pct_bandwidth = 100 * b.gbs / bandwidth_gbs;
  if (ceiling_gflops <= 0) return b;  // which ceiling bounds the row is unknown without the SGEMM one
  const double memory_roof = bytes > 0 ? work / bytes * bandwidth_gbs : 0;  // GFLOP/s the bytes allow
  b.memory_bound = bytes > 0 && memory_roof < ceiling_gflops;
  const double attainable = b.memory_bound ? memory_roof : ceiling_gflops;
  const double rate = s > 0 ? work / s * 1e-9 : 0;
  b.pct_roof = attainable > 0 ? 100 * rate / attainable : 0;
  return b;
}

std::string roofline_text(const RooflineTable& t) { return roofline_text(t, 0); }

std::string roofline_text(const RooflineTable& t, double bandwidth_gbs) {
  std::ostringstream o;
  char buf[640];
  const bool bw = bandwidth_gbs > 0;
  auto line = [&](const RooflineRow& r, const std::string& name) {
    std::snprintf(buf, sizeof buf, "  %-44s %-22s %9.2f %10.3f %10.3f %9.1f %9.1f %8.1f %8.1f %7.1f", name.c_str(),
                  r.kind.c_str(), r.ms, r.flops * 1e-9, r.gemm_flops * 1e-9, r.bytes_read / 1048576.0,
                  r.bytes_written / 1048576.0, r.gflops, r.gemm_gflops, r.pct_ceiling);
    o << buf;
    if (bw) {
      const RooflineBound b = roofline_bound(r, t.ceiling_gflops, bandwidth_gbs);
      const char* bound = t.ceiling_gflops <= 0 || r.bytes_read + r.bytes_written <= 0 ? "-" : b.memory_bound ? "mem" : "flop";
      std::snprintf(buf, sizeof buf, " %8.2f %6.1f %5s %6.1f", b.gbs, b.pct_bandwidth, bound, b.pct_roof);
      o << buf;
    }
    o << "\n";
  };
  std::snprintf(buf, sizeof buf, "  %-44s %-22s %9s %10s %10s %9s %9s %8s %8s %7s", "layer", "class", "ms", "GFLOP",
                "GEMM GFLOP", "MiB read", "MiB wrtn", "GFLOP/s", "GEMM/s", "%ceil");
  std::string head = buf;
  if (bw) {
    std::snprintf(buf, sizeof buf, " %8s %6s %5s %6s", "GB/s", "%bw", "bound", "%roof");
    head += buf;
  }
  head += "\n";
  std::snprintf(buf, sizeof buf, "roofline (SGEMM ceiling %.1f GFLOP/s; %%ceil = GEMM rate for Winograd, nominal for the rest", t.ceiling_gflops);
  o << buf;
  if (bw) {
    std::snprintf(buf, sizeof buf, "; bandwidth ceiling %.1f GB/s: bound = the ceiling that limits the layer at its "
                  "FLOPs per byte, %%roof = its share of that roof", bandwidth_gbs);
    o << buf;
  }
  o << ")\n" << head;
  for (const auto& r : t.layers) line(r, r.name);
  o << "roofline per class\n" << head;
  for (const auto& g : t.groups) line(g, g.name + " (" + std::to_string(g.layers) + ")");
  line(t.total, "total (" + std::to_string(t.total.layers) + ")");
  return o.str();
}

std::string roofline_json(const RooflineTable& t) { return roofline_json(t, 0); }

std::string roofline_json(const RooflineTable& t, double bandwidth_gbs) {
  const double bw = bandwidth_gbs > 0 ? bandwidth_gbs : 0, c = t.ceiling_gflops;
  std::ostringstream o;
  o.precision(9);
  o << "{\"ceiling_gflops\": " << c;
  if (bw > 0) o << ", \"bandwidth_gbs\": " << bw;
  o << ", \"layers\": [";
  for (size_t i = 0; i < t.layers.size(); ++i) {
    if (i) o << ", ";
    row_json(o, t.layers[i], c, bw);
  }
  o << "], \"groups\": [";
  for (size_t i = 0; i < t.groups.size(); ++i) {
    if (i) o << ", ";
    row_json(o, t.groups[i], c, bw);
  }
  o << "], \"total\": ";
  row_json(o, t.total, c, bw);
  o << "}";
  return o.str();
}

}  // namespace dvanet
