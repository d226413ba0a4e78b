// The bundled model (models/dvanet_synth.safetensors), the one a user gets without --weights:
// loaded through the public API and run on two crops of the bundled example, against the float64
// answer of the reference computed from the same file (tests/data/bundled/, made by
// tools/reference/export_bundled_fixture.py). The file itself must be the one the fixture was made
// from (size and CRC-32 in case.txt): a byte flipped in the weights fails here.
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include <fstream>
#include <iterator>
#include <map>

#include "dvanet/dvanet.hpp"
#include "io/image.hpp"
#include "io/npy.hpp"
#include "test_util.hpp"

namespace {

const std::string kModel = std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.safetensors";

std::map<std::string, std::string> read_kv(const std::string& path) {
  std::map<std::string, std::string> kv;
  std::ifstream f(path);
  REQUIRE_MESSAGE(f, "cannot read " << path);
  std::string line;
  while (std::getline(f, line))
    if (auto p = line.find('='); p != std::string::npos) kv[line.substr(0, p)] = line.substr(p + 1);
  return kv;
}

}  // namespace

TEST_CASE("the bundled model file is the one the fixture was computed from") {
  std::ifstream f(kModel, std::ios::binary);
  REQUIRE_MESSAGE(f, "bundled model missing: " << kModel);
  const std::vector<uint8_t> bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  char hex[9];
  std::snprintf(hex, sizeof hex, "%08x", dvanet::io::png_crc32(bytes.data(), bytes.size()));
  for (const char* c : {"crop_128x96", "pad_100x80"}) {
    auto kv = read_kv(dvt::data_path(std::string("bundled/") + c + "/case.txt"));
    INFO("case " << c << " (rerun tools/reference/export_bundled_fixture.py after changing the model)");
    CHECK(std::to_string(bytes.size()) == kv["model_bytes"]);
    CHECK(std::string(hex) == kv["model_crc32"]);
  }
  // without a maxdisp the model runs at its own, the one its metadata states and the fixture used
  dvanet::ModelOptions o;
  o.device = dvt::test_device_index();
  o.weights = kModel;
  dvanet::Model m(o);
  CHECK(std::to_string(m.maxdisp()) == read_kv(dvt::data_path("bundled/crop_128x96/case.txt"))["maxdisp"]);
  CHECK(m.metadata().count("trained_on") == 1);
}

TEST_CASE("the bundled model on crops of the bundled example equals the float64 reference") {
  // Bars at twice the error measured on 2026-12-18 (PoCL 3.1 and Intel's CPU runtime 2026.2, Intel
  // Xeon, default path) with the stage-4 model (maxdisp 128 from its metadata; rerun after changing
  // the model):
  //   crop_128x96  mean 4.28e-6, max 8.33e-5, depth 4.1e-8;  pad_100x80  mean 4.07e-6, max 6.55e-5,
  //   depth 3.3e-8 (the reference's own float32 run: mean 4.1e-6 / 3.9e-6, max 5.6e-5 / 5.4e-5).
  struct Case {
    const char* name;
    double mean, max, depth_max;
  } cases[] = {{"crop_128x96", 8.6e-6, 1.7e-4, 8.3e-8}, {"pad_100x80", 8.2e-6, 1.3e-4, 6.6e-8}};
  std::map<int, std::unique_ptr<dvanet::Model>> models;
  for (const auto& c : cases) {
    const std::string dir = std::string("bundled/") + c.name + "/", name = c.name;
    CAPTURE(name);
    auto kv = read_kv(dvt::data_path(dir + "case.txt"));
    const int maxdisp = std::stoi(kv.at("maxdisp"));
    if (!models[maxdisp]) {
      dvanet::ModelOptions o;
      o.device = dvt::test_device_index();
      o.weights = kModel;
      o.maxdisp = maxdisp;
      models[maxdisp] = std::make_unique<dvanet::Model>(o);
    }
    const auto left = dvanet::io::load_image_rgb8(dvt::data_path(dir + "left.png"));
    const auto right = dvanet::io::load_image_rgb8(dvt::data_path(dir + "right.png"));
    const auto out = models[maxdisp]->run(left, right);
    const auto d64 = dvanet::io::read_npy(dvt::data_path(dir + "disparity_fp64.npy"));
    const auto z64 = dvanet::io::read_npy(dvt::data_path(dir + "depth_norm_fp64.npy"));
    REQUIRE(out.disparity.size() == d64.data.size());
    auto rd = dvt::allclose(out.disparity, d64.data, c.max, 0.0);
    auto rz = dvt::allclose(out.depth_norm, z64.data, c.depth_max, 0.0);
    MESSAGE(name << ": disparity vs fp64 mean " << rd.mean_abs << " (bar " << c.mean << "), max " << rd.max_abs
                 << " (bar " << c.max << "); depth_norm max " << rz.max_abs << "; " << rd.first);
    CHECK(rd.ok);  // every pixel within the max bar, NaN fails
    CHECK(rd.mean_abs <= c.mean);
    CHECK(rz.ok);
  }
}
