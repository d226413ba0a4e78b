// dvanet_convert, run as a separate process: the original checkpoint converted to .safetensors
// (float32: bit-identical weights and a bit-identical network output; --fp16: every float value the
// round-to-nearest half of the original, and a network output within a measured bar), and its
// error cases (exit 2, the file named, no output left behind).

#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "dvanet/dvanet.hpp"
#include "dvanet/weights.hpp"
#include "io/image.hpp"
#include "test_util.hpp"

#ifndef DVANET_CONVERT_EXE
#error "DVANET_CONVERT_EXE must name the built dvanet_convert (tests/CMakeLists.txt sets it)"
#endif

namespace fs = std::filesystem;

namespace {

// dvanet_convert run with `args`, its output captured in t: its exit code, its stderr into *err.
int run(const dvt::TempDir& t, const std::vector<std::string>& args, std::string* err = nullptr) {
  const auto r = dvt::run_process(DVANET_CONVERT_EXE, args, t.path.string());
  if (err) *err = r.err;
  return r.rc;
}

// IEEE half round-to-nearest-even of a float, back as float (normal range; the weights have no
// values beyond it).
float to_half(float x) {
  if (x == 0.0f || !std::isfinite(x)) return x;
  int e;
  std::frexp(x, &e);                               // |x| in [2^(e-1), 2^e)
  const float ulp = std::ldexp(1.0f, std::max(e - 11, -24));  // 10 fraction bits; subnormals below 2^-14
  return std::nearbyint(x / ulp) * ulp;            // default rounding mode: to nearest even
}

dvanet::Outputs run_model(const std::string& weights) {
  dvanet::ModelOptions o;
  o.device = dvt::test_device_index();
  o.weights = weights;
  o.maxdisp = 64;
  return dvanet::Model(o).run(dvanet::io::load_image_rgb8(dvt::data_path("e2e/official/left.png")),
                              dvanet::io::load_image_rgb8(dvt::data_path("e2e/official/right.png")));
}

}  // namespace

TEST_CASE("dvanet_convert: ckpt -> safetensors (float32 and --fp16), weights and outputs") {
  dvt::TempDir t("dvanet_test_convert");
  const std::string ckpt = dvt::data_path("e2e/official/weights.ckpt");
  const fs::path f32 = t.path / "w32.safetensors", f16 = t.path / "w16.safetensors";
  REQUIRE(run(t, {ckpt, f32.string()}) == 0);
  REQUIRE(run(t, {ckpt, f16.string(), "--fp16"}) == 0);
  const auto w = dvanet::load_weights(ckpt), a = dvanet::load_weights(f32.string()),
             b = dvanet::load_weights(f16.string());
  REQUIRE(w.size() == 513);
  REQUIRE(a.size() == w.size());
  REQUIRE(b.size() == w.size());
  size_t floats = 0, off16 = 0;
  for (const auto& [k, v] : w) {
    CAPTURE(k);
    REQUIRE(a.count(k) == 1);
    REQUIRE(b.count(k) == 1);
    CHECK(a.at(k).shape == v.shape);
    CHECK(b.at(k).shape == v.shape);
    CHECK(a.at(k).i64 == v.i64);  // num_batches_tracked stays int64
    CHECK(b.at(k).i64 == v.i64);
    CHECK(a.at(k).f32 == v.f32);  // float32: bit for bit
    REQUIRE(b.at(k).f32.size() == v.f32.size());
    for (size_t i = 0; i < v.f32.size(); ++i, ++floats)
      if (b.at(k).f32[i] != to_half(v.f32[i])) ++off16;
    if (!v.f32.empty()) CHECK(b.at(k).source_dtype == dvanet::DType::F16);
  }
  CHECK(floats > 5000000);
  CHECK(off16 == 0);  // every value is exactly the half rounding of the original

  const auto o_ckpt = run_model(ckpt), o32 = run_model(f32.string()), o16 = run_model(f16.string());
  CHECK(o32.disparity == o_ckpt.disparity);
  CHECK(o32.depth_norm == o_ckpt.depth_norm);
  // float16 weights change the answer by a measured amount (2026-12-15, PoCL 3.1, Intel Xeon:
  // mean 0.526 px, max 20.9 px against the float32 weights' run: half precision is lossy for the
  // original checkpoint, which `--fp16`'s help text says); bars at twice that.
  double sum = 0, mx = 0;
  for (size_t i = 0; i < o16.disparity.size(); ++i) {
    const double d = std::fabs(double(o16.disparity[i]) - o_ckpt.disparity[i]);
    CHECK_MESSAGE(std::isfinite(d), "non-finite disparity at index " << i);
    sum += d;
    mx = std::max(mx, d);
  }
  const double mean = sum / double(o16.disparity.size());
  MESSAGE("fp16 weights vs float32 weights: disparity mean " << mean << " px, max " << mx << " px");
  CHECK(mean <= 1.05);
  CHECK(mx <= 42.0);
  CHECK(o16.disparity != o_ckpt.disparity);
}

TEST_CASE("dvanet_convert: errors exit 2 naming the file, and leave no output") {
  dvt::TempDir t("dvanet_test_convert");
  std::string err;
  const fs::path out = t.path / "out.safetensors";
  CHECK(run(t, {(t.path / "missing.ckpt").string(), out.string()}, &err) == 2);
  CHECK(err.find("missing.ckpt") != std::string::npos);
  CHECK_FALSE(fs::exists(out));
  {
    std::ofstream f(t.path / "junk.ckpt", std::ios::binary);
    f << "PK\x03\x04 this is not a checkpoint";
  }
  CHECK(run(t, {(t.path / "junk.ckpt").string(), out.string()}, &err) == 2);
  CHECK(err.find("junk.ckpt") != std::string::npos);
  CHECK_FALSE(fs::exists(out));
  CHECK(run(t, {"only_one_argument"}, &err) == 2);
  CHECK(err.find("expected IN and OUT") != std::string::npos);
  CHECK(run(t, {"a", "b", "--bogus"}, &err) == 2);
  CHECK(err.find("unknown option") != std::string::npos);
  for (const auto& e : fs::directory_iterator(t.path)) CHECK(e.path().extension() != ".safetensors");
}

TEST_CASE("weights metadata: written, read back, and the model's own maxdisp used when none is asked for") {
  dvt::TempDir t("dvanet_test_convert");
  const std::string ckpt = dvt::data_path("e2e/official/weights.ckpt");
  dvanet::WeightMetadata none;
  const auto w = dvanet::load_weights(ckpt, &none);
  CHECK(none.empty());  // a checkpoint carries none
  CHECK(dvanet::model_maxdisp(none, ckpt) == 192);
  const fs::path p = (t.path / "meta.safetensors");
  const dvanet::WeightMetadata meta = {{"maxdisp", "128"}, {"trained_on", "synthetic \"scenes\" \\ tabs\t"},
                                       {"input", "rgb, normalised (x/255-0.5)/0.5"}, {"note", "caf\xc3\xa9"}};
  dvanet::save_safetensors(p.string(), w, false, meta);
  dvanet::WeightMetadata back;
  dvanet::load_weights(p.string(), &back);
  auto want = meta;
  want["format"] = "pt";
  CHECK(back == want);
  CHECK(dvanet::model_maxdisp(back, p.string()) == 128);
  for (const char* bad : {"100", "0", "-64", "2048", "64.0", "", "1e2", "99999999999"}) {
    CAPTURE(bad);
    try {
      dvanet::model_maxdisp({{"maxdisp", bad}}, "m.safetensors");
      FAIL("accepted");
    } catch (const dvanet::Error& e) {
      CHECK(std::string(e.what()).find("m.safetensors") != std::string::npos);
      CHECK(std::string(e.what()).find("maxdisp") != std::string::npos);
    }
  }
  dvanet::ModelOptions o;
  o.device = dvt::test_device_index();
  o.weights = p.string();
  CHECK(o.maxdisp == 0);
  CHECK(dvanet::Model(o).maxdisp() == 128);  // the file's own
  o.maxdisp = 64;
  CHECK(dvanet::Model(o).maxdisp() == 64);  // asked for
  o.maxdisp = 0;
  o.weights = ckpt;
  dvanet::Model m(o);
  CHECK(m.maxdisp() == 192);  // the paper's, for an original checkpoint
  CHECK(m.metadata().empty());
}

TEST_CASE("dvanet_convert --maxdisp / --note write the metadata, carried over by a second conversion") {
  dvt::TempDir t("dvanet_test_convert");
  const std::string ckpt = dvt::data_path("e2e/official/weights.ckpt");
  const fs::path a = t.path / "a.safetensors", b = t.path / "b.safetensors";
  REQUIRE(run(t, {ckpt, a.string(), "--maxdisp", "128", "--note", "sceneflow, converted"}) == 0);
  dvanet::WeightMetadata m;
  dvanet::load_weights(a.string(), &m);
  CHECK(m.at("maxdisp") == "128");
  CHECK(m.at("note") == "sceneflow, converted");
  REQUIRE(run(t, {a.string(), b.string(), "--fp16"}) == 0);
  dvanet::WeightMetadata mb;
  dvanet::load_weights(b.string(), &mb);
  CHECK(mb == m);  // carried over
  std::string err;
  CHECK(run(t, {ckpt, (t.path / "c.safetensors").string(), "--maxdisp", "100"}, &err) == 2);
  CHECK(err.find("--maxdisp 100") != std::string::npos);
  CHECK_FALSE(fs::exists(t.path / "c.safetensors"));
  CHECK(run(t, {ckpt, (t.path / "c.safetensors").string(), "--note"}, &err) == 2);
  CHECK(err.find("--note needs a value") != std::string::npos);
}
