// End-to-end parity of the whole network against the reference outputs in tests/data/e2e:
// - official/: outputs of the ORIGINAL DVANet code (its weights.ckpt read by our C++ reader), with the
//   intermediates of its README, compared through the network's trace hook;
// - every other case folder: 8-bit RGB pairs run through the public Model API (padding to a multiple
//   of 32 and cropping inside the library), against the float64 answer of the PyTorch reference.

#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <sstream>
#include <tuple>
#include <utility>

#include "dvanet/dvanet.hpp"
#include "dvanet/weights.hpp"
#include "io/image.hpp"
#include "model/model_access.hpp"
#include "model/network.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;

namespace {

// Parity bars of the default path (Winograd F(2) 3x3x3 convolutions, direct kernels elsewhere),
// per case, at about twice the error measured against the float64 answer. Measured 2026-12-15 on
// PoCL 3.1 (Debian), Intel Xeon (Sapphire Rapids class, AVX-512 + AMX), 2 cores, with this test's
// own MESSAGE output; the bias bars also cover Intel's OpenCL CPU runtime 2026.2 on the same
// machine (tools/intel_ocl.sh; there the 3D part runs the direct kernels), whose measured |bias|
// was larger on three cases (official 1.18e-5, crop_100x150 2.09e-5, mask_both 2.05e-5). On
// 2026-12-22 (AMD EPYC, AVX2, 2 cores, KVM; PoCL 3.1, Intel's runtime 2026.22) PoCL stayed inside every
// bar (largest share of a bias bar: mask_both -2.90e-5) and Intel's runtime measured official bias
// -2.72e-5 and md192_mask_both_90x84 bias 1.10e-4, above the Xeon's bars: those two bias bars are now
// twice those figures. For comparison PyTorch's own float32 run of the original code on the official
// case: mean 6.1e-4, max 0.029 px (tools/reference/check_official.py). `bias` bounds the signed mean
// error (a systematic shift such as a wrong constant in the regression shows there first); its bar is
// twice the measured |bias|, at least 1e-5 px. On 2026-12-23 (same AMD EPYC) the squeeze-excitation
// means on CPUs changed their summation order (float8 lanes over contiguous chunks, cl/se.cl
// CONTIG=2; slightly more accurate: simulated on 40 random 8192-element channels, mean relative error
// of the mean 3.4e-8 against 4.0e-8 before): PoCL's mask_both bias moved from -2.90e-5 to -4.15e-5
// (Intel's runtime: 1.82e-5 default, 2.76e-5 direct), so that bar is twice the new PoCL figure.
struct Bar {
  const char* name;
  double mean, max, bias, depth_max;
  const char* measured;  // mean / max / bias / depth max, as measured
};
constexpr Bar kBars[] = {
    {"official", 1.3e-3, 0.046, 5.4e-5, 6.4e-5, "6.62e-4 / 0.0228 / -2.40e-6 / 3.20e-5"},
    {"crop_100x150", 1.6e-3, 0.032, 4.2e-5, 1.2e-4, "7.87e-4 / 0.0158 / -1.14e-5 / 6.02e-5"},
    {"mask_both_96x96", 9.2e-4, 0.015, 8.3e-5, 7.8e-5, "4.78e-4 / 0.00733 / -4.15e-5 / 3.36e-5"},
    {"mask_padb_96x128", 8.0e-4, 0.018, 2.6e-4, 5.4e-5, "4.01e-4 / 0.00908 / 1.30e-4 / 2.71e-5"},
    {"mask_padr_128x96", 1.0e-3, 0.017, 1.2e-4, 5.3e-5, "5.21e-4 / 0.00855 / 5.90e-5 / 2.64e-5"},
    {"md192_64x128", 4.7e-4, 0.0032, 4.4e-4, 4.8e-5, "2.33e-4 / 0.00157 / 2.17e-4 / 2.38e-5"},
    {"md192_mask_both_90x84", 2.3e-4, 0.048, 2.2e-4, 5.7e-5, "1.15e-4 / 0.0241 / 4.39e-5 / 2.84e-5"},
};
const Bar& bar(const std::string& name) {
  for (const auto& b : kBars)
    if (name == b.name) return b;
  FAIL("no parity bar for case " << name << " (add its measured figures to kBars)");
  return kBars[0];
}

struct Err {
  double mean = 0, max = 0, bias = 0;
  size_t imax = 0;
  bool nan = false;
};
template <class A>
Err errors(const std::vector<A>& a, const std::vector<double>& b) {
  Err e;
  REQUIRE(a.size() == b.size());
  double s = 0, sb = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    if (!std::isfinite(double(a[i])) || !std::isfinite(b[i])) {
      e.nan = true;  // NaN or Inf on either side fails the case (checked by the caller)
      continue;
    }
    const double d = std::fabs(double(a[i]) - b[i]);
    s += d;
    sb += double(a[i]) - b[i];
    if (d > e.max) {
      e.max = d;
      e.imax = i;
    }
  }
  e.mean = s / double(a.size());
  e.bias = sb / double(a.size());
  return e;
}

// Checks one case's outputs against its bars and prints the measured figures.
void check_bars(const std::string& name, const Err& ed, const Err& ez, const Bar& b) {
  MESSAGE(name << ": disparity vs fp64 mean " << ed.mean << " px (bar " << b.mean << "), max " << ed.max
               << " px at index " << ed.imax << " (bar " << b.max << "), bias " << ed.bias << " (bar " << b.bias
               << "); depth_norm max " << ez.max << " (bar " << b.depth_max << "); measured when set: "
               << std::string(b.measured));
  CHECK_FALSE(ed.nan);
  CHECK_FALSE(ez.nan);
  CHECK(ed.mean <= b.mean);
  CHECK(ed.max <= b.max);
  CHECK(std::fabs(ed.bias) <= b.bias);
  CHECK(ez.max <= b.depth_max);
}

// The library's own image reader (what the CLI uses): 8-bit RGB.
dvanet::ImageRGB8 load_rgb(const std::string& path) { return dvanet::io::load_image_rgb8(path); }

std::string describe(const dvanet::PlannedLaunch& l) {
  auto dims = [](const std::vector<size_t>& v) {
    std::string s;
    for (size_t x : v) s += (s.empty() ? "" : "x") + std::to_string(x);
    return s.empty() ? std::string("-") : s;
  };
  return "[" + l.layer + "] " + l.program + "/" + l.kernel + " '" + l.options + "' global " + dims(l.global) +
         " local " + dims(l.local) + " (" + l.where + ")";
}

// Model::plan (nothing built or run) lists exactly the launches a run enqueued, in order: layer,
// program, kernel, build options, global and local sizes and the launcher's description. `what`
// names the plan in the messages; the first difference is printed with its index.
void check_plan_equals_run(const std::vector<dvanet::PlannedLaunch>& ran, const dvanet::RunPlan& plan,
                           const std::string& what) {
  CAPTURE(what);
  REQUIRE(!ran.empty());
  CHECK(ran.size() == plan.launches.size());
  const size_t n = std::min(ran.size(), plan.launches.size());
  for (size_t i = 0; i < n; ++i) {
    const auto& a = ran[i];
    const auto& b = plan.launches[i];
    if (a.layer != b.layer || a.program != b.program || a.kernel != b.kernel || a.options != b.options ||
        a.global != b.global || a.local != b.local || a.where != b.where) {
      FAIL_CHECK("launch " << i << " of " << ran.size() << ": ran " << describe(a) << ", planned " << describe(b));
      return;
    }
  }
  if (ran.size() != plan.launches.size())
    FAIL_CHECK("the first " << n << " launches agree; then " << (ran.size() > n ? "ran " + describe(ran[n])
                                                                               : "planned " + describe(plan.launches[n])));
}

// The cost report counts the path each 3D convolution took: a layer is costed as Winograd exactly
// when its launches include the Winograd kernel. Returns the number of Winograd-costed layers.
int check_costs_follow_launches(const dvanet::RunPlan& plan, const std::string& what) {
  CAPTURE(what);
  std::set<std::string> wino_layers;
  for (const auto& l : plan.launches)
    if (l.program == "conv3d_winograd") wino_layers.insert(l.layer);
  int costed = 0;
  for (const auto& [layer, c] : plan.layer_cost) {
    const bool costed_wino = c.kind == "Winograd 3x3x3";
    costed += costed_wino;
    if (costed_wino != bool(wino_layers.count(layer)))
      FAIL_CHECK(layer << ": costed as '" << c.kind << "' but its launches " << std::string(costed_wino ? "have no" : "have a")
                       << " Winograd kernel");
  }
  CHECK(size_t(costed) == wino_layers.size());
  return costed;
}

// The launches of one run of `m` on (l, r), recorded.
std::vector<dvanet::PlannedLaunch> launches_of_run(dvanet::Model& m, const dvanet::ImageRGB8& l,
                                                   const dvanet::ImageRGB8& r, dvanet::Outputs* out = nullptr) {
  dvanet::ModelAccess::record_launches(m, true);
  dvanet::Outputs o = m.run(l, r);
  auto v = dvanet::ModelAccess::launches(m);
  dvanet::ModelAccess::record_launches(m, false);
  if (out) *out = std::move(o);
  return v;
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

  // Intermediates against the original float32 run (two float32 runs with different summation
  // orders; deeper layers drift more): EVERY element within |a-b| <= atol + 1e-3*|b| (atol 1e-3;
  // classif0, the logits at the end of the 3D part, 2e-3: its worst element against that bound was
  // |diff| 1.02e-3 at |b| = 0.021 on PoCL, 2026-12-23, AMD EPYC, after the SE summation order change
  // above), and the largest difference within twice the one measured (2026-12-15, PoCL 3.1, Intel
  // Xeon; in brackets; 2026-12-23 AMD EPYC: classif0 5.22e-3 PoCL, 6.40e-3 Intel's runtime).
  struct Inter {
    const char* name;
    double max;
    double atol = 1e-3;
  };
  const Inter inters[] = {{"features_left", 6.5e-4 /* 3.23e-4 */},
                          {"features_right", 8.7e-4 /* 4.35e-4 */},
                          {"fe_l2", 1.3e-4 /* 6.25e-5 */},
                          {"fe_depth_l3", 1.2e-3 /* 5.68e-4 */},
                          {"channel_attention", 2.9e-4 /* 1.41e-4 */},
                          {"volume_diff", 4.2e-4 /* 2.06e-4 */},
                          {"volume_agg_4_attention_block", 6.3e-5 /* 3.13e-5 */},
                          {"classif_att_dis", 6.5e-4 /* 3.24e-4 */},
                          {"classif0", 0.012 /* 5.79e-3 */, 2e-3}};
  for (const auto& in : inters) {
    const std::string name = in.name;
    CAPTURE(name);
    auto ref = io::read_npy(dvt::data_path(dir + name + ".npy"));  // fails when a fixture is missing
    REQUIRE(traced.count(name) == 1);
    auto r = dvt::allclose(traced[name], ref.data, in.atol, 1e-3, 0.0);
    MESSAGE(name << ": max |diff| " << r.max_abs << " (bar " << in.max << "), mean " << r.mean_abs << ", " << r.bad
                 << " of " << ref.data.size() << " outside; " << r.first);
    CHECK(r.ok);
    CHECK(r.max_abs <= in.max);
  }

  // Final outputs against the float64 run of the original code.
  auto d64 = io::read_npy(dvt::data_path(dir + "disparity_fp64.npy"));
  auto z64 = io::read_npy(dvt::data_path(dir + "depth_norm_fp64.npy"));
  check_bars("official", errors(out_disp, d64.data), errors(out_depth, z64.data), bar("official"));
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
  // Exactly the committed cases, each with its bar: a missing or an unexpected folder fails.
  std::vector<std::string> names, expected;
  for (const auto& d : dirs) names.push_back(d.filename().string());
  for (const auto& b : kBars)
    if (std::string(b.name) != "official") expected.push_back(b.name);
  std::sort(expected.begin(), expected.end());
  CHECK(names == expected);
  // DVANET_TEST_E2E_CASES=a,b: only those cases (each must exist), for slow implementations (rusticl).
  if (const char* only = std::getenv("DVANET_TEST_E2E_CASES"); only && *only) {
    std::vector<fs::path> some;
    std::vector<std::string> want;
    std::stringstream list(only);
    for (std::string n; std::getline(list, n, ',');) {
      REQUIRE_MESSAGE(std::find(names.begin(), names.end(), n) != names.end(),
                      "DVANET_TEST_E2E_CASES names '" << n << "', which is not a case of " << root);
      some.push_back(root / n);
      want.push_back(n);
    }
    dirs = some;
    expected = want;
  }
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
    dvanet::Outputs out;
    const auto ran = launches_of_run(*models[maxdisp], left, right, &out);
    {
      // The plan of this pair (made as Model(o) makes its settings: DVANET_DEVICE_PROFILE and the
      // other overrides of the ctest variants apply) is what ran; under a device profile, the
      // profile's own device (no OpenCL device, limits uncapped) plans the same launches here,
      // where the driver gave every kernel the device's maximum work-group (PoCL, Intel's runtime;
      // not Mesa's rusticl, which narrows kernels with barriers: the profile alone cannot know that).
      dvanet::ModelOptions o;
      o.device = dvt::ctx().info().index;
      o.weights = ckpt;
      o.maxdisp = maxdisp;
      check_plan_equals_run(ran, dvanet::Model::plan(o, left.width, left.height), name + " plan");
      const bool narrowed = dvanet::ModelAccess::kernels_narrowed(*models[maxdisp]);
      if (narrowed) MESSAGE(name << ": this driver narrowed some kernels' work-groups: no profile-alone comparison");
      if (dvt::ctx().info().platform != "rusticl") CHECK_FALSE(narrowed);  // the comparison is not skipped elsewhere
      if (const char* prof = std::getenv("DVANET_DEVICE_PROFILE"); prof && !narrowed)
        check_plan_equals_run(ran, dvanet::Model::plan(o, left.width, left.height, {}, {prof, ""}),
                              name + " plan of profile " + prof + " alone");
    }
    auto d64 = dvanet::io::read_npy((d / "disparity_fp64.npy").string());
    auto z64 = dvanet::io::read_npy((d / "depth_norm_fp64.npy").string());
    REQUIRE(out.width == left.width);
    REQUIRE(out.height == left.height);
    MESSAGE(name << ": " << left.width << "x" << left.height << ", maxdisp " << maxdisp);
    check_bars(name, errors(out.disparity, d64.data), errors(out.depth_norm, z64.data), bar(name));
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
  CHECK(cases == int(expected.size()));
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

TEST_CASE("public API on the official pair: channel attention equals the original's, the probability volume is a "
          "distribution whose expectation is the disparity") {
  const std::string dir = "e2e/official/";
  dvanet::ModelOptions o;
  o.device = dvt::test_device_index();
  o.weights = dvt::data_path(dir + "weights.ckpt");
  o.maxdisp = 64;
  dvanet::Model m(o);
  const auto left = load_rgb(dvt::data_path(dir + "left.png")), right = load_rgb(dvt::data_path(dir + "right.png"));
  dvanet::RunOptions ro;
  ro.channel_attention = true;
  ro.probability = true;
  const dvanet::Outputs out = m.run(left, right, ro);
  const int H = out.height, W = out.width, D = o.maxdisp;
  REQUIRE(H == 128);
  REQUIRE(W == 256);

  // Channel attention: 32 x H/4 x W/4 (no padding at 128x256), against the original float32 run;
  // measured max |diff| 1.41e-4 through the trace hook (same bar as the intermediates above).
  auto ca = dvanet::io::read_npy(dvt::data_path(dir + "channel_attention.npy"));
  REQUIRE(out.att_height == 32);
  REQUIRE(out.att_width == 64);
  auto r = dvt::allclose(out.channel_attention, ca.data, 1e-3, 1e-3, 0.0);
  MESSAGE("channel_attention via RunOptions: max |diff| " << r.max_abs << "; " << r.first);
  CHECK(r.ok);
  CHECK(r.max_abs <= 2.9e-4);

  // The output disparity is the same with and without the extra outputs.
  const dvanet::Outputs plain = m.run(left, right);
  CHECK(plain.disparity == out.disparity);

  // Probability: D x H x W, non-negative, sums to 1 per pixel, and sum_d d P(d) is the disparity
  // (the regression computes exactly this; float32 sums over 64 terms: measured max 1.06e-6 on the
  // sum and 1.35e-5 px on the expectation, 2026-12-15, PoCL 3.1, Intel Xeon).
  REQUIRE(out.probability.size() == size_t(D) * H * W);
  double worst_sum = 0, worst_exp = 0;
  size_t at_sum = 0, at_exp = 0;
  bool negative = false;
  for (size_t p = 0; p < size_t(H) * W; ++p) {
    double s = 0, e = 0;
    for (int d = 0; d < D; ++d) {
      const double v = out.probability[size_t(d) * H * W + p];
      negative |= !(v >= 0.0);
      s += v;
      e += d * v;
    }
    if (std::fabs(s - 1.0) > worst_sum) worst_sum = std::fabs(s - 1.0), at_sum = p;
    if (std::fabs(e - out.disparity[p]) > worst_exp) worst_exp = std::fabs(e - out.disparity[p]), at_exp = p;
  }
  MESSAGE("probability: max |sum - 1| " << worst_sum << " at pixel " << at_sum << ", max |E[d] - disparity| "
                                        << worst_exp << " px at pixel " << at_exp);
  CHECK_FALSE(negative);
  CHECK(worst_sum <= 2.2e-6);
  CHECK(worst_exp <= 2.8e-5);
}

// The opt-in kernel paths, each through the whole network on two cases (the official pair and the
// padded crop_100x150), against the float64 answer, with bars at twice the error measured on each
// path (2026-12-15, PoCL 3.1, Intel Xeon; measured mean / max in the comments).
TEST_CASE("opt-in paths through the whole network: direct conv3d, CLBlast conv3d and conv2d, Winograd F(4)") {
  struct Path {
    const char* name;
    void (*set)(dvanet::ModelOptions&);  // the ModelOptions field that selects it
    double mean[2], max[2];              // official, crop_100x150
  };
  using MO = dvanet::ModelOptions;
  const Path paths[] = {
      {"direct conv3d", [](MO& o) { o.conv3d_path = dvanet::Conv3dPath::Direct; }, {1.4e-3, 1.6e-3}, {0.042, 0.035}},  // 6.76e-4 / 0.0210, 7.98e-4 / 0.0171
      {"CLBlast conv3d", [](MO& o) { o.conv3d_path = dvanet::Conv3dPath::CLBlast; }, {1.4e-3, 1.6e-3}, {0.042, 0.035}},  // as direct (bit-identical here)
      {"CLBlast conv2d", [](MO& o) { o.conv2d_path = dvanet::Conv2dPath::CLBlast; }, {1.3e-3, 1.6e-3}, {0.047, 0.034}},  // 6.55e-4 / 0.0233, 8.04e-4 / 0.0166
      {"Winograd F(4x4x4)", [](MO& o) { o.winograd_m = 4; }, {1.9e-3, 2.1e-3}, {0.056, 0.044}},  // 9.36e-4 / 0.0281, 1.05e-3 / 0.0220
  };
  const char* cases[2] = {"official", "crop_100x150"};
  // A path proves that it ran by the launches its run recorded (which are also its plan, launch by
  // launch: Model::plan made with the same options): every 3D convolution on the direct kernels; CLBlast
  // GEMMs in every 3D (resp. every non-depthwise 2D) layer; every Winograd launch with WM=4.
  const auto off_l = load_rgb(dvt::data_path("e2e/official/left.png")),
             off_r = load_rgb(dvt::data_path("e2e/official/right.png"));
  for (const auto& p : paths) {
    const std::string name = p.name;
    CAPTURE(name);
    dvanet::ModelOptions o;
    o.device = dvt::test_device_index();
    o.weights = dvt::data_path("e2e/official/weights.ckpt");
    o.maxdisp = 64;
    p.set(o);
    dvanet::Model m(o);
    const auto ran = launches_of_run(m, off_l, off_r);
    const dvanet::RunPlan plan = dvanet::Model::plan(o, off_l.width, off_l.height);
    check_plan_equals_run(ran, plan, name + " plan");
    check_costs_follow_launches(plan, name + " plan");
    CHECK(m.peak_device_bytes() == plan.device_bytes);  // the same buffers, weights and scratch included
    int wino = 0, wino4 = 0, gemm3 = 0, gemm2 = 0, direct3 = 0;
    for (const auto& l : ran) {
      const bool is3d = l.where.find("conv3d ") != std::string::npos;
      if (l.program == "conv3d_winograd") ++wino, wino4 += l.options.find("-DWM=4") != std::string::npos;
      if (l.program == "clblast") ++(is3d ? gemm3 : gemm2);
      if (l.program == "conv3d_rows" || l.program == "conv3d_interleaved" || l.program == "conv3d_head") ++direct3;
    }
    MESSAGE(name << ": " << ran.size() << " launches; Winograd " << wino << " (F(4) " << wino4 << "), CLBlast GEMMs "
                 << gemm3 << " in 3D / " << gemm2 << " in 2D layers, direct conv3d " << direct3);
    if (name == "direct conv3d") CHECK((wino == 0 && gemm3 == 0 && direct3 > 0));
    if (name == "CLBlast conv3d") CHECK((wino == 0 && gemm3 > 0));
    if (name == "CLBlast conv2d") CHECK(gemm2 > 0);
    if (name == "Winograd F(4x4x4)") {
      // F(4) where its block fits the local memory, else F(2) (conv3d_winograd.cpp): every layer
      // where the largest (64 -> 64 channels: 216 x 4 x 128 floats) fits, at least the 32 -> 32 ones
      // otherwise (Intel's CPU runtime: 256 KiB, 14 of the 20 Winograd launches).
      const bool all_fit = dvt::ctx().limits().local_mem >= 216 * 4 * 128 * 4 + 1024;
      CHECK(wino4 > 0);
      if (all_fit) CHECK(wino4 == wino);
    }
    for (int c = 0; c < 2; ++c) {
      const std::string cname = cases[c], d = "e2e/" + cname + "/";
      const auto out = m.run(load_rgb(dvt::data_path(d + "left.png")), load_rgb(dvt::data_path(d + "right.png")));
      const Err e = errors(out.disparity, dvanet::io::read_npy(dvt::data_path(d + "disparity_fp64.npy")).data);
      MESSAGE(name << " on " << cname << ": disparity vs fp64 mean " << e.mean << " (bar " << p.mean[c]
                     << "), max " << e.max << " at index " << e.imax << " (bar " << p.max[c] << ")");
      CHECK_FALSE(e.nan);
      CHECK(e.mean <= p.mean[c]);
      CHECK(e.max <= p.max[c]);
    }
  }
}

// A per-layer table (dvanet_tune's tuning-file format 2) that puts every layer class on another path
// than the default: Winograd F(4) for the 32 -> 32 layers, chunked F(2), CLBlast for 3D and 2D
// layers, other direct tiles. The network keeps the issue-3 parity (mean <= 2e-3, max <= 0.1 px vs
// float64); bars at about twice the error measured (2026-12-18, PoCL 3.1 / Intel 2026.2, Intel
// Xeon; figures in the comment) and below the issue-3 limits.
TEST_CASE("a tuned per-layer table keeps parity through the whole network (official fixture)") {
  const dvt::TempDir tmp("dvanet_tuned_net");
  const std::string table = tmp.path.string() + "/tune.txt";
  {
    std::ofstream f(table);
    f << "dvanet-cl tuning 2\n"
         "layer conv3d 32 32 3 1 winograd4\n"
         "layer conv3d 32 1 3 1 winograd2\n"
         "layer conv3d 64 64 3 1 winograd2-chunked\n"
         "layer conv3d 128 128 3 1 clblast\n"
         "layer conv3d 32 64 3 2 clblast\n"
         "layer conv3d 64 128 3 2 direct 8 4\n"
         "layer conv3d 32 32 1 1 clblast\n"
         "layer conv3d 64 64 1 1 direct 8 8\n"
         "layer deconv3d 128 64 3 2 direct 8 2\n"
         "layer deconv3d 64 32 3 2 direct 16 2\n"
         "layer conv2d 32 32 7 1 clblast\n"
         "layer conv2d 128 768 1 1 clblast\n"
         "layer conv2d 768 128 1 1 clblast\n";
  }
  dvanet::ModelOptions o;
  o.device = dvt::test_device_index();
  o.weights = dvt::data_path("e2e/official/weights.ckpt");
  o.maxdisp = 64;
  const auto l = load_rgb(dvt::data_path("e2e/official/left.png")), r = load_rgb(dvt::data_path("e2e/official/right.png"));
  dvanet::rt::Settings s = dvanet::rt::settings_for(o);  // CTest's DVANET_TUNING=off, replaced here
  s.tuning_file = "off";
  const auto plain = dvanet::ModelAccess::make(o, s).run(l, r).disparity;
  s.tuning_file = table;
  dvanet::Model m = dvanet::ModelAccess::make(o, s);
  dvanet::Outputs tuned;
  const auto ran = launches_of_run(m, l, r, &tuned);
  const auto& disp = tuned.disparity;
  CHECK(disp != plain);  // the table changed the arithmetic (F(4) rounds differently)
  // The table's paths are what ran and what the plan and the cost report say: the 32 -> 1 heads on
  // Winograd F(2) (a layer the default leaves direct), F(4) and chunked F(2), CLBlast GEMMs.
  const dvanet::RunPlan plan = dvanet::ModelAccess::plan(o, s, l.width, l.height, {});
  check_plan_equals_run(ran, plan, "tuned table plan");
  const int wino = check_costs_follow_launches(plan, "tuned table plan");
  int heads_wino = 0, f4 = 0, chunked = 0, gemm = 0;
  for (const auto& x : ran) {
    heads_wino += x.program == "conv3d_winograd" && x.where.find(" -> 1x") != std::string::npos;
    f4 += x.options.find("-DWM=4") != std::string::npos;
    chunked += x.kernel == "conv3d_wino_chunked";
    gemm += x.program == "clblast";
  }
  MESSAGE("tuned table: " << wino << " Winograd-costed layers, " << heads_wino << " Winograd 32->1 launches, " << f4
                          << " F(4), " << chunked << " chunked, " << gemm << " CLBlast GEMMs");
  CHECK(heads_wino > 0);
  CHECK(f4 > 0);
  CHECK(chunked > 0);
  CHECK(gemm > 0);
  const char* cases[2] = {"official", "crop_100x150"};
  // measured mean / max, official: PoCL 8.61e-4 / 0.0284, Intel 8.41e-4 / 0.0226; crop_100x150: PoCL
  // 1.02e-3 / 0.0190, Intel 1.03e-3 / 0.0177 (the crop's mean bar is capped at the issue-3 limit)
  const double mean_bar[2] = {1.8e-3, 2.0e-3}, max_bar[2] = {0.057, 0.04};
  for (int c = 0; c < 2; ++c) {
    const std::string d = std::string("e2e/") + cases[c] + "/";
    const auto out = m.run(load_rgb(dvt::data_path(d + "left.png")), load_rgb(dvt::data_path(d + "right.png")));
    const Err e = errors(out.disparity, dvanet::io::read_npy(dvt::data_path(d + "disparity_fp64.npy")).data);
    MESSAGE("tuned table on " << std::string(cases[c]) << ": disparity vs fp64 mean " << e.mean << " (bar " << mean_bar[c] << "), max "
                              << e.max << " (bar " << max_bar[c] << ")");
    CHECK_FALSE(e.nan);
    CHECK(e.mean <= mean_bar[c]);
    CHECK(e.max <= max_bar[c]);
  }
}

TEST_CASE("profiling outputs: stage times, per-layer times and MACs present and consistent") {
  dvanet::ModelOptions o;
  o.device = dvt::test_device_index();
  o.weights = dvt::data_path("e2e/official/weights.ckpt");
  o.maxdisp = 64;
  o.profiling = true;
  dvanet::Model m(o);
  const auto out = m.run(load_rgb(dvt::data_path("e2e/official/left.png")),
                         load_rgb(dvt::data_path("e2e/official/right.png")));
  // the four stages, each timed, adding up to no more than the whole run
  std::vector<std::string> stages;
  double sum = 0;
  for (const auto& [k, v] : out.stage_ms) {
    stages.push_back(k);
    CHECK(v >= 0.0);
    sum += v;
  }
  MESSAGE("stages: " << out.stage_ms.size() << ", sum " << sum << " ms, total " << out.total_ms << " ms");
  CHECK(out.stage_ms.size() == 4);
  CHECK(sum <= out.total_ms * 1.001 + 0.01);
  // every counted layer has a kernel time, every MAC count is positive, and the total is the count
  // of docs/design.md "Cost" for 128x256 / maxdisp 64: 25.96 GMAC
  REQUIRE_FALSE(out.layer_macs.empty());
  double macs = 0;
  for (const auto& [k, v] : out.layer_macs) {
    CAPTURE(k);
    CHECK(v > 0.0);
    CHECK(out.layer_ms.count(k) == 1);
    macs += v;
  }
  for (const auto& [k, v] : out.layer_ms) CHECK(v >= 0.0);
  MESSAGE("layers timed: " << out.layer_ms.size() << ", with MACs: " << out.layer_macs.size() << ", total "
                           << macs / 1e9 << " GMAC");
  CHECK(macs / 1e9 == doctest::Approx(25.96).epsilon(0.001));
  // without profiling no layer times are kept, MACs still are
  o.profiling = false;
  dvanet::Model q(o);
  const auto plain = q.run(load_rgb(dvt::data_path("e2e/official/left.png")),
                           load_rgb(dvt::data_path("e2e/official/right.png")));
  CHECK(plain.layer_ms.empty());
  CHECK(plain.layer_macs == out.layer_macs);
  CHECK(plain.disparity == out.disparity);  // profiling does not change the answer
}
