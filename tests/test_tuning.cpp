// The autotuner's cache (runtime/tuning.hpp): parser (valid files round-trip, hostile or invalid
// files are refused naming the line), loading by a Context (tuned tiles are what the ops use, and
// results still match a CPU reference), a broken file ignored with the defaults, Settings::tuning_file
// ("off" or a file; DVANET_TUNING), and the dvanet_tune tool end to end on --quick shapes.
#include <doctest/doctest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "ops/op_util.hpp"
#include "runtime/context.hpp"
#include "runtime/tuning.hpp"
#include "reference_ops.hpp"
#include "test_util.hpp"

namespace rt = dvanet::rt;
namespace ops = dvanet::ops;

namespace {

using dvt::write_file;

// The test settings with the program cache in `dir` and the tuning file `tuning` ("" = the device's
// file in the cache directory; CTest's DVANET_TUNING=off is overridden here).
rt::Settings with_tuning(const std::string& dir, const std::string& tuning) {
  rt::Settings s = dvt::settings();
  if (!dir.empty()) s.cache_dir = dir;
  s.tuning_file = tuning;
  return s;
}

// conv3d 32 -> 32 k3 stride 2 (the direct kernel, whose tile the tuning sets) vs a double reference.
void check_conv3d_stride2(rt::Context& ctx) {
  const int cin = 16, cout = 20, D = 3, H = 5, W = 9;
  const auto x = dvt::randn(size_t(cin) * D * H * W, 41);
  const auto w = dvt::randn(size_t(cout) * cin * 27, 42, 0.2f);
  const auto b = dvt::randn(size_t(cout), 43, 0.3f);
  const int Do = ops::conv_out(D, 3, 2), Ho = ops::conv_out(H, 3, 2), Wo = ops::conv_out(W, 3, 2);
  const auto ref = dvt::conv3d_ref(x, cin, D, H, W, w, b, cout, 3, 2, ops::Act::None);
  auto cw = ops::conv3d_weights(ctx, w, b, cout, cin, 3, 2, "tuned.conv3d");
  auto tin = ctx.from_host(x, {cin, D, H, W}, "in");
  auto tout = ctx.tensor({cout, Do, Ho, Wo}, "out");
  ops::conv3d(ctx, tin, tout, cw, ops::Act::None);
  DVT_CHECK_CLOSE(ctx.to_host(tout), ref, 2e-5, 1e-4);
}

}  // namespace

TEST_CASE("tuning files: round trip and every kind of invalid file refused with its line") {
  rt::Tuning t;
  t.conv3d_cob = 8;
  t.conv3d_xb = 6;
  t.conv2d_dense_vw = 4;
  t.conv2d_dense_xv = 2;
  t.conv2d_pw_vw = 8;
  t.conv2d_pw_xv = 1;
  t.winograd_lws = 64;
  t.clblast_xgemm = {{"MWG", 32}, {"NWG", 64}, {"KWG", 16}};
  const std::string text = rt::format_tuning(t, "a comment\nover two lines");
  const rt::Tuning u = rt::parse_tuning(text, "mem");
  CHECK(u.conv3d_cob == 8);
  CHECK(u.conv3d_xb == 6);
  CHECK(u.conv2d_dense_vw == 4);
  CHECK(u.conv2d_dense_xv == 2);
  CHECK(u.conv2d_pw_vw == 8);
  CHECK(u.conv2d_pw_xv == 1);
  CHECK(u.winograd_lws == 64);
  CHECK(u.clblast_xgemm == t.clblast_xgemm);
  CHECK(rt::format_tuning(u, "a comment\nover two lines") == text);
  // An empty tuning (all defaults) is valid too.
  CHECK(rt::parse_tuning(rt::format_tuning(rt::Tuning{}, ""), "mem").conv3d_cob == 0);

  const std::string h = "dvanet-cl tuning 1\n";
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"", "empty"},
      {"dvanet-cl tuning 2\n", "line 1"},
      {"conv3d_tile 16 4\n", "line 1: expected the header"},
      {h + "conv3d_tile 16\n", "line 2: conv3d_tile takes 2"},
      {h + "conv3d_tile 12 4\n", "COB must be 4, 8 or 16"},
      {h + "conv3d_tile 16 5\n", "XB must be even"},
      {h + "conv3d_tile 16 -4\n", "not an integer"},
      {h + "conv3d_tile 16 99999999999999\n", "not an integer"},
      {h + "conv3d_tile 16 0x4\n", "not an integer"},
      {h + "conv2d_dense 3 1\n", "VW must be 1, 4 or 8"},
      {h + "conv2d_pointwise 8 9\n", "outside 1..8"},
      {h + "winograd_lws 96\n", "power of two"},
      {h + "winograd_lws 4096\n", "outside"},
      {h + "clblast_xgemm\n", "KEY=VALUE pairs"},
      {h + "clblast_xgemm MWG\n", "not KEY=VALUE"},
      {h + "clblast_xgemm mwg=4\n", "not [A-Z0-9_]"},
      {h + "clblast_xgemm MWG=1e3\n", "not an integer"},
      {h + "frobnicate 1\n", "unknown setting 'frobnicate'"},
      {h + std::string("conv3d_tile 16 4\x01\n"), "control byte"},
      {h + std::string("conv3d_tile 16\0 4\n", 17), "control byte"},
      {h + std::string(70000, '#'), "larger than 64 KB"},
  };
  for (const auto& [text2, msg] : bad) {
    INFO("file: " << text2.substr(0, 80));
    std::string what;
    try {
      (void)rt::parse_tuning(text2, "/x/tune.txt");
    } catch (const dvanet::InputError& e) {
      what = e.what();
    }
    CHECK_MESSAGE(what.find(msg) != std::string::npos, "message: '" << what << "', expected '" << msg << "'");
    if (!what.empty()) CHECK(what.find("/x/tune.txt") != std::string::npos);
  }
}

TEST_CASE("CLBlast tuner JSON: the fastest entry's parameters; malformed entries skipped; nothing valid refused") {
  const std::string json = R"({"kernel_family": "xgemm", "precision": "32", "results": [
    {"kernel": "Xgemm", "time": 12.5, "parameters": {"GEMMK": 0, "MWG": 16, "PRECISION": 32}},
    {"kernel": "Xgemm", "time": 3.25, "parameters": {"GEMMK": 0, "MWG": 64, "NWG": 32, "PRECISION": 32}},
    {"kernel": "Xgemm", "time": 1.0, "parameters": {"bad key": 1}},
    {"kernel": "Xgemm", "time": -1, "parameters": {"MWG": 8}},
    {"kernel": "Xgemm", "time": 0.5, "parameters": {"MWG": 99999999999}},
    {"kernel": "Xgemm", "time": 7.0, "parameters": {"MWG": 128}}
  ]})";
  const auto p = rt::clblast_tuner_best(json, "t.json");
  CHECK(p.size() == 3);
  CHECK(p.at("MWG") == 64);
  CHECK(p.at("NWG") == 32);
  CHECK(p.count("PRECISION") == 0);
  for (const std::string bad : {std::string(""), std::string("{\"time\": 1.0}"), std::string("\"time\":\"time\":"),
                                std::string("{\"time\": 2, \"parameters\": {\"MWG\": }}"),
                                std::string("\xff\xfe\"time\": 1e999, \"parameters\": {\"A\": 1}")}) {
    std::string what;
    try {
      (void)rt::clblast_tuner_best(bad, "bad.json");
    } catch (const dvanet::InputError& e) {
      what = e.what();
    }
    CHECK(what.find("bad.json") != std::string::npos);
  }
}

TEST_CASE("a Context loads its device's tuning file; the ops use the tuned tiles; broken files are ignored") {
  const dvt::TempDir tmp("dvanet_tuning");
  const std::string dir = tmp.path.string();
  const rt::Settings tuned = with_tuning(dir, "");
  std::string path;
  {
    rt::Context probe(0, tuned);
    path = probe.tuning_path();
    CHECK(path.rfind(dir + "/tune-", 0) == 0);
    CHECK(probe.tuning().source == "defaults");
  }
  // A valid file with non-default tiles: loaded, used for packing and launches, results exact.
  write_file(path, "dvanet-cl tuning 1\n# test\nconv3d_tile 8 6\nwinograd_lws 64\nconv2d_dense 4 2\n");
  {
    rt::Context ctx(0, tuned);
    CHECK(ctx.tuning().source == path);
    CHECK(ctx.tuning().conv3d_cob == 8);
    const auto tile = ops::detail3d::conv3d_tile(ctx, 32, false);
    CHECK(tile.cob == 8);
    CHECK(tile.xb == 6);
    // Layers under 16 output channels keep their built-in tile.
    CHECK(ops::detail3d::conv3d_tile(ctx, 4, false).cob != 8);
    check_conv3d_stride2(ctx);
  }
  // tuning_file "off" (DVANET_TUNING=off): the file is not read.
  {
    rt::Context ctx(0, with_tuning(dir, "off"));
    CHECK(ctx.tuning().source == "defaults");
    CHECK(ctx.tuning().conv3d_cob == 0);
  }
  // tuning_file <file> (DVANET_TUNING=<file>): that file.
  {
    const std::string other = dir + "/other.txt";
    write_file(other, "dvanet-cl tuning 1\nconv3d_tile 4 2\n");
    rt::Context ctx(0, with_tuning(dir, other));
    CHECK(ctx.tuning().source == other);
    CHECK(ops::detail3d::conv3d_tile(ctx, 32, false).cob == 4);
    check_conv3d_stride2(ctx);
  }
  // A corrupted file: defaults, no exception, results still right.
  write_file(path, "dvanet-cl tuning 1\nconv3d_tile 16 \xff\xfe\n");
  {
    std::unique_ptr<rt::Context> ctx;
    CHECK_NOTHROW(ctx = std::make_unique<rt::Context>(0, tuned));
    CHECK(ctx->tuning().source == "defaults");
    CHECK(ctx->tuning().conv3d_cob == 0);
    check_conv3d_stride2(*ctx);
  }
  // Bad CLBlast parameters surface as a ClError naming OverrideParameters when set directly.
  {
    rt::Context ctx(0, tuned);
    rt::Tuning t;
    t.clblast_xgemm = {{"NOT_A_PARAMETER", 1}};
    t.source = "test";
    std::string what;
    try {
      ctx.set_tuning(t);
    } catch (const dvanet::Error& e) {
      what = e.what();
    }
    // CLBlast either rejects the unknown name or accepts it (it ignores extra keys in some
    // versions); either way the Context stays usable.
    if (!what.empty()) CHECK(what.find("OverrideParameters") != std::string::npos);
    check_conv3d_stride2(ctx);
  }
  std::remove(path.c_str());
  std::remove((dir + "/other.txt").c_str());
}

TEST_CASE("dvanet_tune --quick writes a tuning file that the next Context loads") {
  const dvt::TempDir tmp("dvanet_tuning");
  const std::string dir = tmp.path.string();
  const std::string out = dir + "/tune.txt";
  const std::string cmd = std::string("DVANET_CL_CACHE_DIR=") + dir + " " + DVANET_TUNE_EXE + " --quick --runs 1 --out " +
                          out + " > " + dir + "/log.txt 2>&1";
  const int rc = std::system(cmd.c_str());
  const std::string log = dvt::slurp(dir + "/log.txt");
  INFO("dvanet_tune output:\n" << log);
  REQUIRE(rc == 0);
  CHECK(log.find("conv3d_tile") != std::string::npos);
  CHECK(log.find("wrote " + out) != std::string::npos);
  const std::string text = dvt::slurp(out);
  const rt::Tuning t = rt::parse_tuning(text, out);
  CHECK(t.conv3d_cob != 0);
  CHECK(t.winograd_lws != 0);
  CHECK_FALSE(std::ifstream(out + ".tmp").good());
  rt::Context ctx(0, with_tuning("", out));
  CHECK(ctx.tuning().conv3d_cob == t.conv3d_cob);
  check_conv3d_stride2(ctx);
  // Usage errors: exit 2, nothing written.
  const std::string bad = std::string(DVANET_TUNE_EXE) + " --runs 0 --out " + dir + "/never.txt > /dev/null 2>&1";
  CHECK(WEXITSTATUS(std::system(bad.c_str())) == 2);
  CHECK_FALSE(std::ifstream(dir + "/never.txt").good());
  std::remove(out.c_str());
}
