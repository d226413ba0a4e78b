// One hourglass of the network (docs/design.md, "Hourglass"), run alone with the original
// checkpoint's dres1 weights on the fixture tests/data/ops/hourglass_dres1_ckpt (x {32,16,8,4}: its
// attention plane 4x2x1 is padded to 4x4 with the mask on), against the float64 answer of the
// PyTorch reference: the attention block's output and the hourglass output.
#include "dvanet/weights.hpp"
#include "io/npy.hpp"
#include "model/network.hpp"
#include "test_util.hpp"

TEST_CASE("hourglass dres1 with the checkpoint's weights against the PyTorch fixture") {
  using namespace dvanet;
  const std::string dir = "ops/hourglass_dres1_ckpt/";
  const std::string params = dvt::data_path(dir + "params.txt");
  REQUIRE(dvt::param(params, "op") == "hourglass");
  REQUIRE(dvt::param(params, "prefix") == "dres1.");
  const int D = std::stoi(dvt::param(params, "D")), h = std::stoi(dvt::param(params, "H")),
            w = std::stoi(dvt::param(params, "W"));
  REQUIRE(std::stoi(dvt::param(params, "channels")) == 32);
  auto& ctx = dvt::ctx();
  const std::string ckpt = dvt::data_path("e2e/official/weights.ckpt");
  const net::NetWeights nw = net::load_network(ctx, load_weights(ckpt), ckpt);
  net::Workspace ws(ctx);
  ws.prepare(4 * h, 4 * w, 4 * D, false, false);  // a network input whose 3D part is {32,D,h,w}
  rt::Tensor& x = ws.at("vA");
  REQUIRE(x.shape == std::vector<int>({32, D, h, w}));
  const auto xin = io::read_npy_f32(dvt::data_path(dir + "x.npy"));
  ctx.upload(x.buf, xin.data(), xin.size() * 4, "x");
  std::vector<float> att;
  rt::Tensor& out = net::hourglass_forward(ctx, nw, ws, "dres1", [&](const std::string& name, const rt::Tensor& t) {
    if (name == "attention") att = ctx.to_host(t, name);
  });
  const auto want_att = io::read_npy(dvt::data_path(dir + "attention_out.npy"));
  const auto want = io::read_npy(dvt::data_path(dir + "out.npy"));
  // Bars: twice the measured error (2026-12-15, PoCL 3.1, Intel Xeon): attention block max |diff| 4.40e-7, output 3.17e-6.
  auto ra = dvt::allclose(att, want_att.data, 8.8e-7, 0.0);
  auto ro = dvt::allclose(ctx.to_host(out), want.data, 6.4e-6, 0.0);
  MESSAGE("attention block: max |diff| " << ra.max_abs << ", mean " << ra.mean_abs << "; " << ra.first);
  MESSAGE("hourglass output: max |diff| " << ro.max_abs << ", mean " << ro.mean_abs << "; " << ro.first);
  CHECK(ra.ok);
  CHECK(ro.ok);
  CHECK_THROWS_AS(net::hourglass_forward(ctx, nw, ws, "dres9"), InputError);
}
