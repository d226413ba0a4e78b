// Roofline counting (src/model/layer_cost.hpp, include/dvanet/roofline.hpp; docs/design.md, "Roofline"):
// FLOPs and bytes of a few layers computed by hand (derivation beside each), the table's rates,
// percentages, classes and totals on made-up times, and a profiled run whose costs agree with the
// network's own multiply-accumulate counts. Counts are integers below 2^53, so they are compared
// exactly (measured error 0); rates are quotients: |a-b| <= 0 + 1e-12*|b| (measured 0 to 2e-16).
#include <cmath>
#include <string>

#include "dvanet/roofline.hpp"
#include "model/layer_cost.hpp"
#include "test_util.hpp"

namespace cost = dvanet::net::cost;

namespace {
void check_rel(double a, double b) {
  INFO(a << " vs " << b);
  CHECK(std::abs(a - b) <= 1e-12 * std::abs(b));
}
}  // namespace

TEST_CASE("layer costs: conv2d, hand-computed") {
  // first_conv.0-like: 3 -> 32, 9x9, 8x16 -> 8x16. FLOPs 2*32*128*(3*81) = 1,990,656; read
  // 4*(3*128 input + 32*243 weights + 32 bias) = 32,768; written 4*32*128 = 16,384.
  auto c = cost::conv2d(3, 32, 9, 1, 8, 16, 8, 16, false, false);
  CHECK(c.kind == "first convs");
  CHECK(c.flops == 1990656.0);
  CHECK(c.gemm_flops == 0.0);
  CHECK(c.bytes_read == 32768.0);
  CHECK(c.bytes_written == 16384.0);
  // Depthwise 192 ch 3x3 stride 2, 16x32 -> 8x16: 2*192*128*9 = 442,368; read 4*(192*512 + 192*9 + 192)
  // = 400,896; written 4*192*128 = 98,304.
  c = cost::conv2d(192, 192, 3, 192, 16, 32, 8, 16, false, false);
  CHECK(c.kind == "MBConv depthwise");
  CHECK(c.flops == 442368.0);
  CHECK(c.bytes_read == 400896.0);
  CHECK(c.bytes_written == 98304.0);
  // Project 1x1 192 -> 32 on 8x16 with residual and SE scale: 2*32*128*192 = 1,572,864; read
  // 4*(192*128 + 32*192 + 32 + 32*128 residual + 192 scale) = 140,160.
  c = cost::conv2d(192, 32, 1, 1, 8, 16, 8, 16, true, true);
  CHECK(c.kind == "MBConv pointwise");
  CHECK(c.flops == 1572864.0);
  CHECK(c.bytes_read == 140160.0);
  CHECK(c.bytes_written == 16384.0);
}

TEST_CASE("layer costs: conv3d Winograd and direct, deconvolution, hand-computed") {
  // 32 -> 32, 3x3x3 s1 on 5x6x7 (210 voxels). Nominal 2*32*210*32*27 = 11,612,160 FLOPs.
  // F(2): ceil(5/2)*ceil(6/2)*ceil(7/2) = 3*3*4 = 36 tiles x 64 positions x 32 x 32 -> GEMM
  // 2*36*64*1024 = 4,718,592; read 4*(32*210 input + 32 bias + 64*32*32 transformed weights) = 289,152.
  auto c = cost::conv3d(32, 32, 3, 5, 6, 7, 5, 6, 7, false, 2, 8);
  CHECK(c.kind == "Winograd 3x3x3");
  CHECK(c.flops == 11612160.0);
  CHECK(c.gemm_flops == 4718592.0);
  CHECK(c.bytes_read == 289152.0);
  CHECK(c.bytes_written == 26880.0);  // 4*32*210
  // 20 output channels padded to cob 8 -> 24: GEMM 2*36*64*32*24 = 3,538,944.
  CHECK(cost::conv3d(32, 20, 3, 5, 6, 7, 5, 6, 7, false, 2, 8).gemm_flops == 3538944.0);
  // F(4): 2*2*2 = 8 tiles x 216 positions x 32 x 32 -> 2*8*216*1024 = 3,538,944.
  CHECK(cost::conv3d(32, 32, 3, 5, 6, 7, 5, 6, 7, false, 4, 8).gemm_flops == 3538944.0);
  // The 32 -> 1 head on 4x5x6 (direct): 2*120*32*27 = 207,360; read 4*(32*120 + 1 + 32*27) = 18,820.
  c = cost::conv3d(32, 1, 3, 4, 5, 6, 4, 5, 6, false, 0, 0);
  CHECK(c.kind == "32->1 heads");
  CHECK(c.flops == 207360.0);
  CHECK(c.gemm_flops == 0.0);
  CHECK(c.bytes_read == 18820.0);
  CHECK(c.bytes_written == 480.0);
  CHECK(cost::conv3d(32, 64, 3, 4, 6, 8, 2, 3, 4, false, 0, 0).kind == "conv3d 3x3x3 stride 2");
  CHECK(cost::conv3d(32, 32, 1, 4, 6, 8, 4, 6, 8, true, 0, 0).kind == "conv3d 1x1x1");
  // Deconvolution 64 -> 32 on 2x3x4 (24 voxels) -> 4x6x8, accumulated onto a residual: 2*64*24*32*27 =
  // 2,654,208; output 8*32*24 = 6,144 values; read 4*(64*24 + 27*64*32 + 32 + 6144) = 252,032.
  c = cost::deconv3d(64, 32, 2, 3, 4, true);
  CHECK(c.kind == "deconvolution");
  CHECK(c.flops == 2654208.0);
  CHECK(c.bytes_read == 252032.0);
  CHECK(c.bytes_written == 24576.0);
}

TEST_CASE("roofline table: rates, % of the ceiling, classes and totals") {
  std::map<std::string, dvanet::LayerCost> costs;
  auto lc = [](const char* kind, double flops, double gemm, double rd, double wr) {
    dvanet::LayerCost c;
    c.kind = kind;
    c.flops = flops;
    c.gemm_flops = gemm;
    c.bytes_read = rd;
    c.bytes_written = wr;
    return c;
  };
  costs["a"] = lc("Winograd 3x3x3", 3e9, 1e9, 1e6, 1e6);
  costs["b"] = lc("deconvolution", 1e9, 0, 3e6, 1e6);
  costs["c"] = lc("Winograd 3x3x3", 3e9, 1e9, 1e6, 1e6);
  const std::map<std::string, double> ms = {{"a", 2}, {"b", 4}, {"c", 8}, {"d", 1}};  // d: no cost entry
  const auto t = dvanet::roofline(ms, costs, 250);
  REQUIRE(t.layers.size() == 4);
  CHECK(t.layers[0].name == "c");  // slowest first
  CHECK(t.layers[3].name == "d");
  CHECK(t.layers[3].kind == "other");
  CHECK(t.layers[3].flops == 0.0);
  // a: 3e9 / 2 ms = 1500 GFLOP/s nominal, GEMM 1e9 / 2 ms = 500 -> 200 % of 250.
  const auto& a = t.layers[2];
  check_rel(a.gflops, 1500);
  check_rel(a.gemm_gflops, 500);
  check_rel(a.pct_ceiling, 200);
  check_rel(a.intensity, 1500);  // 3e9 FLOPs / 2e6 bytes
  // b: 1e9 / 4 ms = 250 GFLOP/s -> 100 % (nominal rate: no GEMM count).
  check_rel(t.layers[1].pct_ceiling, 100);
  // Classes: Winograd 2 layers, 10 ms, GEMM 2e9 -> 200 GFLOP/s -> 80 %; then deconvolution, other.
  REQUIRE(t.groups.size() == 3);
  CHECK(t.groups[0].name == "Winograd 3x3x3");
  CHECK(t.groups[0].layers == 2);
  check_rel(t.groups[0].ms, 10);
  check_rel(t.groups[0].pct_ceiling, 80);
  CHECK(t.groups[2].name == "other");
  // Total: 15 ms; executed arithmetic 2e9 (GEMM) + 1e9 (deconvolution) = 3e9 -> 200 GFLOP/s = 80 %.
  CHECK(t.total.layers == 4);
  check_rel(t.total.ms, 15);
  check_rel(t.total.flops, 7e9);
  check_rel(t.total.gemm_gflops, 200);
  check_rel(t.total.pct_ceiling, 80);
  // No ceiling: no percentages.
  CHECK(dvanet::roofline(ms, costs, 0).layers[0].pct_ceiling == 0.0);
  const std::string txt = dvanet::roofline_text(t), js = dvanet::roofline_json(t);
  CHECK(txt.find("Winograd 3x3x3 (2)") != std::string::npos);
  CHECK(txt.find("total (4)") != std::string::npos);
  CHECK(js.find("\"name\": \"c\", \"kind\": \"Winograd 3x3x3\"") != std::string::npos);
  CHECK(js.find("\"ceiling_gflops\": 250") == 1);
}

// The bandwidth ceiling (issue 32): GB/s, % of the bandwidth, which ceiling bounds a row, % of its roof.
TEST_CASE("roofline bound: GB/s, % of the bandwidth, memory- or compute-bound, % of the attainable rate") {
  dvanet::RooflineRow m;  // 1e9 FLOPs over 0.5e9 bytes in 10 ms: 50 GB/s, 100 GFLOP/s, 2 FLOPs per byte
  m.ms = 10;
  m.flops = 1e9;
  m.bytes_read = 0.4e9;
  m.bytes_written = 0.1e9;
  // Bandwidth 100 GB/s: the bytes allow 200 GFLOP/s < 250 -> memory-bound, 100 / 200 = 50 % of its roof.
  auto b = dvanet::roofline_bound(m, 250, 100);
  check_rel(b.gbs, 50);
  check_rel(b.pct_bandwidth, 50);
  CHECK(b.memory_bound);
  check_rel(b.pct_roof, 50);
  // Bandwidth 200 GB/s: 400 GFLOP/s allowed > 250 -> compute-bound, 100 / 250 = 40 %.
  b = dvanet::roofline_bound(m, 250, 200);
  check_rel(b.pct_bandwidth, 25);
  CHECK_FALSE(b.memory_bound);
  check_rel(b.pct_roof, 40);
  // A Winograd row is judged on its GEMM FLOPs: 0.25e9 / 0.5e9 bytes x 100 GB/s = 50 GFLOP/s allowed,
  // 25 GFLOP/s run -> memory-bound at 50 %.
  dvanet::RooflineRow w = m;
  w.gemm_flops = 0.25e9;
  b = dvanet::roofline_bound(w, 250, 100);
  CHECK(b.memory_bound);
  check_rel(b.pct_roof, 50);
  // No SGEMM ceiling: the share of the bandwidth, but no bound.
  b = dvanet::roofline_bound(m, 0, 100);
  check_rel(b.pct_bandwidth, 50);
  CHECK((!b.memory_bound && b.pct_roof == 0.0));
  // No bandwidth: only the GB/s; no bytes (a layer without a cost entry): nothing bound.
  b = dvanet::roofline_bound(m, 250, 0);
  check_rel(b.gbs, 50);
  CHECK((b.pct_bandwidth == 0.0 && !b.memory_bound && b.pct_roof == 0.0));
  dvanet::RooflineRow none;
  none.ms = 3;
  b = dvanet::roofline_bound(none, 250, 100);
  CHECK((b.gbs == 0.0 && !b.memory_bound && b.pct_roof == 0.0));
  // In the table's text and JSON.
  std::map<std::string, dvanet::LayerCost> costs;
  costs["v"].kind = "volume";
  costs["v"].flops = 1e9;
  costs["v"].bytes_read = 0.4e9;
  costs["v"].bytes_written = 0.1e9;
  const auto t = dvanet::roofline({{"v", 10.0}}, costs, 250);
  const std::string txt = dvanet::roofline_text(t, 100), js = dvanet::roofline_json(t, 100);
  INFO(txt);
  CHECK(txt.find("bandwidth ceiling 100.0 GB/s") != std::string::npos);
  CHECK(txt.find("   50.00   50.0   mem   50.0\n") != std::string::npos);
  CHECK(dvanet::roofline_text(t).find("GB/s") == std::string::npos);
  CHECK(dvanet::roofline_text(t, 0) == dvanet::roofline_text(t));
  INFO(js);
  CHECK(js.find("\"bandwidth_gbs\": 100, ") != std::string::npos);
  CHECK(js.find("\"gbs\": 50, \"pct_bandwidth\": 50, \"memory_bound\": true, \"pct_roof\": 50}") != std::string::npos);
  CHECK(dvanet::roofline_json(t).find("gbs") == std::string::npos);
}

TEST_CASE("roofline of a profiled run: every timed layer has a cost, convolutions agree with layer_macs") {
  dvanet::ModelOptions o;
  o.device = dvt::ctx().info().index;
  o.weights = dvt::data_path("e2e/official/weights.ckpt");
  o.maxdisp = 64;
  o.profiling = true;
  dvanet::Model m(o);
  const auto l = dvt::textured(128, 64, 0), r = dvt::textured(128, 64, 3);
  const auto out = m.run(l, r);
  REQUIRE(!out.layer_ms.empty());
  for (const auto& [name, t] : out.layer_ms) {
    CAPTURE(name);
    CHECK(out.layer_cost.count(name) == 1);
  }
  int wino = 0;
  for (const auto& [name, macs] : out.layer_macs) {
    CAPTURE(name);
    REQUIRE(out.layer_cost.count(name) == 1);
    const auto& c = out.layer_cost.at(name);
    CHECK(c.flops == 2 * macs);  // both 2 x the same integer sums (exact)
    CHECK(c.bytes_read > 0);
    CHECK(c.bytes_written > 0);
    if (c.kind == "Winograd 3x3x3") {
      ++wino;
      // F(2) (default) on the full-resolution 32 -> 32 layers {32,16,16,32}: 8*8*16 tiles x 64 x 32 x 32,
      // i.e. 64/216 of the nominal multiplies (the volume's sides are multiples of 2).
      CHECK(c.gemm_flops == c.flops * 64.0 / 216.0);
    }
  }
  // 14 full-resolution 32 -> 32 layers + conv2 and conv4 of the three hourglasses (PoCL: 20); a device
  // whose local memory holds no Winograd block for 128 -> 128 runs conv4 direct.
  CHECK(wino >= 14);
  CHECK(wino <= 20);
  const auto t = dvanet::roofline(out.layer_ms, out.layer_cost, 100);
  CHECK(t.total.layers == int(out.layer_ms.size()));
  CHECK(t.total.flops > 0);
}
