// End-to-end parity of the whole network against the reference outputs in tests/data/e2e:
// - official/: outputs of the ORIGINAL DVANet code (its weights.ckpt read by our C++ reader), with the
//   intermediates of its README, compared through the network's trace hook;
// - every other case folder: 8-bit RGB pairs run through the public Model API (padding to a multiple
//   of 32 and cropping inside the library), against the float64 answer of the PyTorch reference.
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>

#include "dvanet/dvanet.hpp"
#include "dvanet/weights.hpp"
#include "model/network.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;

namespace {

// The bar for the final disparity against the float64 answer: mean |err| <= 2e-3 px and
// max <= 0.1 px; the normalized depth map: max |err| <= 1e-4 (values in [0, 1]).
constexpr double kDispMean = 2e-3, kDispMax = 0.1, kDepthMax = 1e-4;

struct Err {
  double mean = 0, max = 0;
  size_t imax = 0;
  bool nan = false;
};
template <class A>
Err errors(const std::vector<A>& a, const std::vector<double>& b) {
  Err e;
  REQUIRE(a.size() == b.size());
  double s = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    if (std::isnan(double(a[i])) || std::isnan(b[i])) {
      e.nan = true;
      continue;
    }
    const double d = std::fabs(double(a[i]) - b[i]);
    s += d;
    if (d > e.max) {
      e.max = d;
      e.imax = i;
    }
  }
  e.mean = s / double(a.size());
  return e;
}

dvanet::ImageRGB8 load_rgb(const std::string& path) {
  cv::Mat bgr = cv::imread(path, cv::IMREAD_COLOR);
  REQUIRE_MESSAGE(!bgr.empty(), "cannot read " << path);
  cv::Mat rgb;
  cv::cvtColor(bgr, rgb, cv::COLOR_BGR2RGB);
  dvanet::ImageRGB8 im;
  im.width = rgb.cols;
  im.height = rgb.rows;
  im.data.assign(rgb.data, rgb.data + rgb.total() * 3);
  return im;
}

std::map<std::string, std::string> read_case(const std::string& path) {
  std::map<std::string, std::string> kv;
  std::ifstream f(path);
  std::string line;
  while (std::getline(f, line)) {
    auto p = line.find('=');
    if (p != std::string::npos) kv[line.substr(0, p)] = line.substr(p + 1);
  }
  return kv;
}

}  // namespace

TEST_CASE("official fixture: every intermediate and the outputs of the original code") {
  using namespace dvanet;
  const std::string dir = "e2e/official/";
  const std::string ckpt = dvt::data_path(dir + "weights.ckpt");
  auto& ctx = dvt::ctx();
  const WeightMap wm = load_weights(ckpt);
  const net::NetWeights w = net::load_network(ctx, wm, ckpt);

  std::vector<int64_t> shape;
  const auto left = io::read_npy_f32(dvt::data_path(dir + "input_left.npy"), &shape);
  const auto right = io::read_npy_f32(dvt::data_path(dir + "input_right.npy"));
  REQUIRE(shape.size() == 4);
  const int H = int(shape[2]), W = int(shape[3]), maxdisp = 64;

  net::Workspace ws(ctx);
  ws.prepare(H, W, maxdisp, false, true);
  ctx.upload(ws.at("left").buf, left.data(), left.size() * 4, "left");
  ctx.upload(ws.at("right").buf, right.data(), right.size() * 4, "right");

  std::map<std::string, std::vector<float>> traced;
  net::forward(ctx, w, ws, maxdisp, false, nullptr,
               [&](const std::string& name, const rt::Tensor& t) { traced[name] = ctx.to_host(t, name); });
  auto out_disp = ctx.to_host(ws.at("disp"));
  auto out_depth = ctx.to_host(ws.at("depth"));

  // Intermediates against the original float32 run: |a-b| <= 1e-3 + 1e-3*|b| on at least 99.9 % of
  // the elements (two float32 runs with different summation orders; deeper layers drift more).
  for (const std::string name : {"features_left", "features_right", "fe_l2", "fe_depth_l3", "channel_attention",
                                 "volume_diff", "volume_agg_4_attention_block", "classif_att_dis", "classif0"}) {
    const std::string file = dir + name + ".npy";
    if (!dvt::data_exists(file)) continue;  // only the intermediates committed to tests/data
    CAPTURE(name);
    auto ref = io::read_npy(dvt::data_path(file));
    REQUIRE(traced.count(name) == 1);
    auto r = dvt::allclose(traced[name], ref.data, 1e-3, 1e-3, 1e-3);
    MESSAGE(name << ": max |diff| " << r.max_abs << ", mean " << r.mean_abs << ", " << r.bad << " of "
                 << ref.data.size() << " outside; " << r.first);
    CHECK(r.ok);
  }

  // Final outputs against the float64 run of the original code.
  auto d64 = io::read_npy(dvt::data_path(dir + "disparity_fp64.npy"));
  auto z64 = io::read_npy(dvt::data_path(dir + "depth_norm_fp64.npy"));
  const Err ed = errors(out_disp, d64.data), ez = errors(out_depth, z64.data);
  MESSAGE("official disparity vs fp64: mean " << ed.mean << " px, max " << ed.max << " px at index " << ed.imax
                                              << "; depth_norm max " << ez.max);
  CHECK_FALSE(ed.nan);
  CHECK_FALSE(ez.nan);
  CHECK(ed.mean <= kDispMean);
  CHECK(ed.max <= kDispMax);
  CHECK(ez.max <= kDepthMax);
}

TEST_CASE("end-to-end cases through the public API (padding, maxdisp 192, attention-mask cases)") {
  const fs::path root = fs::path(DVANET_TEST_DATA_DIR) / "e2e";
  REQUIRE_MESSAGE(fs::is_directory(root), "missing " << root << " (run tools/reference/export_fixtures.py)");
  const std::string ckpt = dvt::data_path("e2e/official/weights.ckpt");
  std::map<int, std::unique_ptr<dvanet::Model>> models;  // one per maxdisp
  std::map<int, uint64_t> needed;
  int cases = 0;
  std::vector<fs::path> dirs;
  for (auto& e : fs::directory_iterator(root))
    if (e.is_directory() && e.path().filename() != "official") dirs.push_back(e.path());
  std::sort(dirs.begin(), dirs.end());
  for (const auto& d : dirs) {
    const std::string name = d.filename().string();
    CAPTURE(name);
    auto kv = read_case((d / "case.txt").string());
    REQUIRE_MESSAGE(kv.count("maxdisp"), "case.txt of " << name << " has no maxdisp");
    const int maxdisp = std::stoi(kv["maxdisp"]);
    if (!models[maxdisp]) {
      dvanet::ModelOptions o;
      o.device = dvt::ctx().info().index;
      o.weights = ckpt;
      o.maxdisp = maxdisp;
      models[maxdisp] = std::make_unique<dvanet::Model>(o);
    }
    auto left = load_rgb((d / "left.png").string());
    auto right = load_rgb((d / "right.png").string());
    auto out = models[maxdisp]->run(left, right);
    auto d64 = dvanet::io::read_npy((d / "disparity_fp64.npy").string());
    auto z64 = dvanet::io::read_npy((d / "depth_norm_fp64.npy").string());
    REQUIRE(out.width == left.width);
    REQUIRE(out.height == left.height);
    const Err ed = errors(out.disparity, d64.data), ez = errors(out.depth_norm, z64.data);
    MESSAGE(name << " (" << left.width << "x" << left.height << ", maxdisp " << maxdisp << "): disparity vs fp64 mean "
                 << ed.mean << " px, max " << ed.max << " px at index " << ed.imax << "; depth_norm max " << ez.max);
    CHECK_FALSE(ed.nan);
    CHECK_FALSE(ez.nan);
    CHECK(ed.mean <= kDispMean);
    CHECK(ed.max <= kDispMax);
    CHECK(ez.max <= kDepthMax);
    // A second run at the same size allocates nothing more and gives bit-identical outputs.
    // The peak covers every size this model ran so far, hence the running maximum of the estimates.
    const uint64_t peak = models[maxdisp]->peak_device_bytes();
    needed[maxdisp] = std::max(needed[maxdisp], models[maxdisp]->memory_needed(left.width, left.height));
    CHECK(peak <= needed[maxdisp]);
    auto again = models[maxdisp]->run(left, right);
    CHECK(models[maxdisp]->peak_device_bytes() == peak);
    CHECK(again.disparity == out.disparity);
    ++cases;
  }
  CHECK(cases >= 3);
}

TEST_CASE("the network's weight list matches the original checkpoints' 513 names and shapes") {
  auto expected = dvanet::net::expected_weights();
  CHECK(expected.size() == 513);
  std::ifstream f(dvt::data_path("dvanet_state_dict.tsv"));
  std::string line;
  std::getline(f, line);  // header
  std::map<std::string, std::string> tsv;
  while (std::getline(f, line)) {
    std::istringstream s(line);
    std::string key, dtype, shape;
    s >> key >> dtype >> shape;
    tsv[key] = shape;
  }
  CHECK(tsv.size() == 513);
  for (const auto& e : expected) {
    CAPTURE(e.first);
    REQUIRE(tsv.count(e.first) == 1);
    std::string s;
    for (size_t i = 0; i < e.second.size(); ++i) s += (i ? "x" : "") + std::to_string(e.second[i]);
    CHECK((s.empty() ? std::string("scalar") : s) == tsv[e.first]);
  }
}
