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

#include <clblast.h>
#include <sys/wait.h>

#include <filesystem>
#include <unordered_map>

#include "io/outputs.hpp"
#include "model/self_test.hpp"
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

// dvanet_tune ARGS on the test device: its exit code and its output (stdout and stderr).
struct Tune {
  int rc = -1;
  std::string log;
};
Tune run_tune(const std::string& args, const std::string& dir) {
  const std::string cmd = std::string(DVANET_TUNE_EXE) + " --device " + std::to_string(dvt::test_device_index()) + " " + args +
                          " > " + dir + "/log.txt 2>&1";
  const int st = std::system(cmd.c_str());
  return {WIFEXITED(st) ? WEXITSTATUS(st) : -1, dvt::slurp(dir + "/log.txt")};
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
  t.layers[rt::layer_key("conv3d", 32, 32, 3, 1)] = {rt::LayerPath::Winograd4, 0, 0};
  t.layers[rt::layer_key("conv3d", 64, 64, 3, 1)] = {rt::LayerPath::Winograd2Chunked, 0, 0};
  t.layers[rt::layer_key("conv3d", 32, 1, 3, 1)] = {rt::LayerPath::Direct, 1, 8};
  t.layers[rt::layer_key("conv3d", 32, 64, 3, 2)] = {rt::LayerPath::CLBlast, 0, 0};
  t.layers[rt::layer_key("deconv3d", 64, 32, 3, 2)] = {rt::LayerPath::Direct, 8, 2};
  t.layers[rt::layer_key("conv2d", 128, 768, 1, 1)] = {rt::LayerPath::CLBlast, 0, 0};
  t.layers[rt::layer_key("conv2d", 32, 32, 7, 1)] = {rt::LayerPath::Direct, 0, 0};
  const std::string text = rt::format_tuning(t, "a comment\nover two lines");
  CHECK(text.rfind("dvanet-cl tuning 2\n", 0) == 0);
  CHECK(text.find("layer conv3d 32 32 3 1 winograd4\n") != std::string::npos);
  CHECK(text.find("layer conv3d 64 64 3 1 winograd2-chunked\n") != std::string::npos);
  CHECK(text.find("layer deconv3d 64 32 3 2 direct 8 2\n") != std::string::npos);
  CHECK(text.find("layer conv2d 32 32 7 1 direct\n") != std::string::npos);
  const rt::Tuning u = rt::parse_tuning(text, "mem");
  CHECK(u.conv3d_cob == 8);
  CHECK(u.conv3d_xb == 6);
  CHECK(u.conv2d_dense_vw == 4);
  CHECK(u.conv2d_dense_xv == 2);
  CHECK(u.conv2d_pw_vw == 8);
  CHECK(u.conv2d_pw_xv == 1);
  CHECK(u.winograd_lws == 64);
  CHECK(u.clblast_xgemm == t.clblast_xgemm);
  REQUIRE(u.layers.size() == 7);
  for (const auto& [key, c] : t.layers) {
    CAPTURE(key);
    REQUIRE(u.layers.count(key) == 1);
    CHECK(u.layers.at(key).path == c.path);
    CHECK(u.layers.at(key).cob == c.cob);
    CHECK(u.layers.at(key).xb == c.xb);
  }
  CHECK(rt::format_tuning(u, "a comment\nover two lines") == text);
  {
    // A conv3d direct layer with a local size: written as version 3, read back; versions 1 and 2 stay
    // readable (above and below).
    rt::Tuning v = t;
    v.layers[rt::layer_key("conv3d", 32, 32, 3, 1)] = {rt::LayerPath::Direct, 16, 4, 32, 2};
    const std::string t3 = rt::format_tuning(v, "");
    CHECK(t3.rfind("dvanet-cl tuning 3\n", 0) == 0);
    CHECK(t3.find("layer conv3d 32 32 3 1 direct 16 4 32 2\n") != std::string::npos);
    CHECK(t3.find("layer deconv3d 64 32 3 2 direct 8 2\n") != std::string::npos);
    const rt::Tuning w = rt::parse_tuning(t3, "mem3");
    const auto& c = w.layers.at(rt::layer_key("conv3d", 32, 32, 3, 1));
    CHECK(c.cob == 16);
    CHECK(c.xb == 4);
    CHECK(c.lw == 32);
    CHECK(c.lc == 2);
    CHECK(w.layers.at(rt::layer_key("conv3d", 32, 1, 3, 1)).lw == 0);
    CHECK(rt::format_tuning(w, "") == t3);
  }
  // Lookup: the file's table when it has entries, else the built-in table of the device type (CPU:
  // measured, every 2D layer direct; GPU: none), or nothing where the tuner turns that off.
  {
    rt::Tuning none;
    const rt::LayerChoice* c = rt::find_layer(none, true, "conv2d 32 32 7 1");
    REQUIRE(c != nullptr);
    CHECK(c->path == rt::LayerPath::Direct);
    CHECK(rt::find_layer(none, false, "conv2d 32 32 7 1") == nullptr);
    CHECK(rt::find_layer(none, true, "conv2d 5 5 7 1") == nullptr);
    none.use_builtin = false;
    CHECK(rt::find_layer(none, true, "conv2d 32 32 7 1") == nullptr);
    CHECK(rt::find_layer(u, true, "conv2d 32 32 7 1")->path == rt::LayerPath::Direct);  // the file's
    CHECK(rt::find_layer(u, true, "conv2d 32 32 5 1") == nullptr);  // not in the file: not the built-in
    CHECK(rt::find_layer(u, true, "conv3d 32 32 3 1")->path == rt::LayerPath::Winograd4);
  }
  // Version 1 files (no layer lines) are still read.
  CHECK(rt::parse_tuning("dvanet-cl tuning 1\nconv3d_tile 8 4\n", "v1").conv3d_cob == 8);
  CHECK(rt::parse_tuning("dvanet-cl tuning 1\nconv3d_tile 8 4\n", "v1").layers.empty());
  // An empty tuning (all defaults) is valid too.
  CHECK(rt::parse_tuning(rt::format_tuning(rt::Tuning{}, ""), "mem").conv3d_cob == 0);

  const std::string h = "dvanet-cl tuning 1\n", h2 = "dvanet-cl tuning 2\n", h3 = "dvanet-cl tuning 3\n";
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"", "empty"},
      {"dvanet-cl tuning 4\n", "line 1"},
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
      // Per-layer lines: version 2 only, strictly checked.
      {h + "layer conv3d 32 32 3 1 winograd2\n", "line 2: layer lines need the header 'dvanet-cl tuning 2'"},
      {h2 + "layer conv3d 32 32 3 1\n", "line 2: layer takes OP CIN COUT K S PATH"},
      {h2 + "layer conv4d 32 32 3 1 direct 16 4\n", "layer op 'conv4d' is not"},
      {h2 + "layer conv3d 0 32 3 1 clblast\n", "layer CIN: 0 is outside 1..4096"},
      {h2 + "layer conv3d 32 5000 3 1 clblast\n", "layer COUT: 5000 is outside"},
      {h2 + "layer conv3d 32 32 5 1 clblast\n", "conv3d K must be 1 or 3"},
      {h2 + "layer conv3d 32 32 3 3 clblast\n", "layer S: 3 is outside 1..2"},
      {h2 + "layer conv3d 32 32 3 2 winograd2\n", "winograd2 needs conv3d K 3 S 1"},
      {h2 + "layer conv3d 32 32 1 1 winograd4\n", "winograd4 needs conv3d K 3 S 1"},
      {h2 + "layer conv2d 32 32 3 1 winograd2\n", "needs conv3d K 3 S 1"},
      {h2 + "layer conv3d 32 32 3 1 fastest\n", "layer path 'fastest' is not"},
      {h2 + "layer conv3d 32 32 3 1 direct\n", "direct takes the tile COB XB"},
      {h2 + "layer conv3d 32 32 3 1 direct 12 4\n", "layer COB must be 1, 4, 8 or 16"},
      {h2 + "layer conv3d 32 32 3 1 direct 16 33\n", "layer XB: 33 is outside 1..32"},
      {h2 + "layer conv3d 32 32 3 1 clblast 16 4\n", "clblast takes no tile"},
      {h2 + "layer deconv3d 64 32 3 2 clblast\n", "deconv3d has only the direct path"},
      {h2 + "layer deconv3d 64 32 3 1 direct 16 4\n", "deconv3d must have K 3 and S 2"},
      {h2 + "layer deconv3d 64 32 3 2 direct 16 3\n", "deconv3d XB must be even"},
      {h2 + "layer deconv3d 64 32 3 2 direct 1 4\n", "layer COB must be 4, 8 or 16"},
      {h2 + "layer conv2d 32 32 4 1 direct\n", "conv2d K must be odd"},
      {h2 + "layer conv2d 32 32 3 1 direct 8 1\n", "direct takes no tile"},
      {h2 + "layer conv3d 32 32 3 1 clblast\nlayer conv3d 32 32 3 1 direct 16 4\n",
       "line 3: layer conv3d 32 32 3 1 appears twice"},
      {h2 + "layer conv3d +32 32 3 1 clblast\n", "not an integer"},
      // Local sizes (version 3, conv3d direct only).
      {h2 + "layer conv3d 32 32 3 1 direct 16 4 8 1\n", "line 2: layer local sizes LW LC need the header 'dvanet-cl tuning 3'"},
      {h3 + "layer conv3d 32 32 3 1 direct 16 4 0 1\n", "line 2: layer LW: 0 is outside 1..256"},
      {h3 + "layer conv3d 32 32 3 1 direct 16 4 8 65\n", "layer LC: 65 is outside 1..64"},
      {h3 + "layer conv3d 32 32 3 1 direct 16 4 8\n", "direct takes the tile COB XB [and the local size LW LC]"},
      {h3 + "layer conv3d 32 32 3 1 direct 16 4 8 1 1\n", "direct takes the tile COB XB [and the local size LW LC]"},
      {h3 + "layer deconv3d 64 32 3 2 direct 16 4 8 1\n", "deconv3d direct takes the tile COB XB"},
      {h3 + "layer conv3d 32 32 3 1 clblast 8 1\n", "clblast takes no tile"},
      {h2 + "layer conv3d 32 32 3 1 clblast\x7f\n", "layer path 'clblast\\x7f' is not"},
  };
  {
    // At most 256 layer lines.
    std::string many = h2;
    for (int c = 1; c <= 257; ++c) many += "layer conv2d " + std::to_string(c) + " 8 1 1 clblast\n";
    std::string what;
    try {
      (void)rt::parse_tuning(many, "/x/tune.txt");
    } catch (const dvanet::InputError& e) {
      what = e.what();
    }
    CHECK(what.find("line 258: more than 256 layer lines") != std::string::npos);
  }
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
    rt::Context probe(dvt::test_device_index(), tuned);
    path = probe.tuning_path();
    CHECK(path.rfind(dir + "/tune-", 0) == 0);
    CHECK(probe.tuning().source == "defaults");
  }
  // A valid file with non-default tiles: loaded, used for packing and launches, results exact.
  write_file(path, "dvanet-cl tuning 1\n# test\nconv3d_tile 8 6\nwinograd_lws 64\nconv2d_dense 4 2\n");
  {
    rt::Context ctx(dvt::test_device_index(), tuned);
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
    rt::Context ctx(dvt::test_device_index(), with_tuning(dir, "off"));
    CHECK(ctx.tuning().source == "defaults");
    CHECK(ctx.tuning().conv3d_cob == 0);
  }
  // tuning_file <file> (DVANET_TUNING=<file>): that file.
  {
    const std::string other = dir + "/other.txt";
    write_file(other, "dvanet-cl tuning 1\nconv3d_tile 4 2\n");
    rt::Context ctx(dvt::test_device_index(), with_tuning(dir, other));
    CHECK(ctx.tuning().source == other);
    CHECK(ops::detail3d::conv3d_tile(ctx, 32, false).cob == 4);
    check_conv3d_stride2(ctx);
  }
  // A corrupted file: defaults, no exception, results still right.
  write_file(path, "dvanet-cl tuning 1\nconv3d_tile 16 \xff\xfe\n");
  {
    std::unique_ptr<rt::Context> ctx;
    CHECK_NOTHROW(ctx = std::make_unique<rt::Context>(dvt::test_device_index(), tuned));
    CHECK(ctx->tuning().source == "defaults");
    CHECK(ctx->tuning().conv3d_cob == 0);
    check_conv3d_stride2(*ctx);
  }
  // Bad CLBlast parameters surface as a ClError naming OverrideParameters when set directly.
  {
    rt::Context ctx(dvt::test_device_index(), tuned);
    rt::Tuning t;
    t.clblast_xgemm = {{"NOT_A_PARAMETER", 1}};
    t.source = "test";
    std::string what;
    try {
      ctx.set_tuning(t);
    } catch (const dvanet::Error& e) {
      what = e.what();
    }
    // CLBlast checks the given names against the kernel's parameter list: a set that lacks the
    // real parameters is refused (measured: CLBlast 1.5.3), named as the call, and the Context
    // stays usable with its previous parameters.
    INFO("what(): " << what);
    REQUIRE_FALSE(what.empty());
    CHECK(what.find("OverrideParameters") != std::string::npos);
    CHECK(what.find("Xgemm parameters of test") != std::string::npos);
    check_conv3d_stride2(ctx);
  }
  std::remove(path.c_str());
  std::remove((dir + "/other.txt").c_str());
}

TEST_CASE("dvanet_tune --quick writes a tuning file that the next Context loads") {
  const dvt::TempDir tmp("dvanet_tuning");
  const std::string dir = tmp.path.string();
  const std::string out = dir + "/tune.txt";
  // The environment's program cache (the suite's): the tuner's network programs are the ones the
  // other tests build (CI time; a cached binary is verified against its key, so it cannot change
  // what is measured or written).
  // On the test device (DVANET_TEST_DEVICE), which the tool names with its index.
  const int dev = dvt::test_device_index();
  const Tune r = run_tune("--quick --runs 1 --out " + out, dir);
  const std::string& log = r.log;
  INFO("dvanet_tune output:\n" << log);
  REQUIRE(r.rc == 0);
  {
    const rt::Context probe(dev, with_tuning("", "off"));
    CHECK(log.find("device " + std::to_string(dev) + ": " + probe.info().name + " (" + probe.info().platform + ")") !=
          std::string::npos);
  }
  CHECK(log.find("conv3d_tile") != std::string::npos);
  CHECK(log.find("wrote " + out) != std::string::npos);
  const std::string text = dvt::slurp(out);
  const rt::Tuning t = rt::parse_tuning(text, out);
  CHECK(t.conv3d_cob != 0);
  CHECK(t.winograd_lws != 0);
  // The per-layer part: a table row per measured class, the fixture check, the winners in the file.
  CHECK(log.find("per-layer paths at 64x128 / maxdisp 64") != std::string::npos);
  CHECK(log.find("conv3d 32 32 3 1") != std::string::npos);
  // The dominant layer's work-group candidate (CPU: 4 x 1, GPU: 32 x 1).
  CHECK((log.find(" L4x1 ") != std::string::npos || log.find(" L32x1 ") != std::string::npos));
  CHECK(log.find("per-layer table: self-test fixture") != std::string::npos);
  CHECK(log.find("-> passed") != std::string::npos);
  CHECK(t.layers.size() == 5);
  CHECK(t.layers.count("conv3d 32 32 3 1") == 1);
  CHECK(t.layers.count("deconv3d 128 64 3 2") == 1);
  CHECK(t.layers.count("conv2d 32 32 7 1") == 1);
  CHECK_FALSE(std::ifstream(out + ".tmp").good());
  rt::Context ctx(dvt::test_device_index(), with_tuning("", out));
  CHECK(ctx.tuning().conv3d_cob == t.conv3d_cob);
  check_conv3d_stride2(ctx);
  // Usage errors: exit 2, nothing written.
  const std::string bad = std::string(DVANET_TUNE_EXE) + " --runs 0 --out " + dir + "/never.txt > /dev/null 2>&1";
  CHECK(WEXITSTATUS(std::system(bad.c_str())) == 2);
  for (const char* opt : {"--size 30x64", "--size 256", "--size 100x200", "--maxdisp 100", "--maxdisp 0"}) {
    CAPTURE(opt);
    const std::string b = std::string(DVANET_TUNE_EXE) + " " + opt + " --out " + dir + "/never.txt > /dev/null 2>&1";
    CHECK(WEXITSTATUS(std::system(b.c_str())) == 2);
  }
  CHECK_FALSE(std::ifstream(dir + "/never.txt").good());
  std::remove(out.c_str());
}

TEST_CASE("dvanet_tune --dry-run, --no-layers, --clblast-json, --weights, and the table dropped when the self-test fails") {
  namespace fs = std::filesystem;
  const dvt::TempDir tmp("dvanet_tune_opts");
  const std::string dir = tmp.path.string(), out = dir + "/tune.txt";
  // --dry-run --no-layers: the file's text on stdout, nothing written, no per-layer part
  Tune r = run_tune("--quick --runs 1 --no-layers --dry-run --out " + out, dir);
  INFO("dvanet_tune output:\n" << r.log);
  REQUIRE(r.rc == 0);
  CHECK_FALSE(fs::exists(out));
  CHECK(dvt::files_in(dir) == std::vector<std::string>{"log.txt"});  // no temporary either
  const size_t head = r.log.find("dvanet-cl tuning ");
  REQUIRE(head != std::string::npos);
  rt::Tuning t = rt::parse_tuning(r.log.substr(head), "dry run");
  CHECK(t.conv3d_cob != 0);
  CHECK(t.layers.empty());
  CHECK(r.log.find("per-layer") == std::string::npos);
  CHECK(r.log.find("wrote ") == std::string::npos);

  // --clblast-json: the tuner's best entry (here CLBlast's own parameters for this device), timed
  // against CLBlast's defaults: kept (written as the file's clblast_xgemm line) or dropped (no line),
  // and the tool says which
  {
    std::unordered_map<std::string, size_t> p;
    {
      rt::Context ctx(dvt::test_device_index(), with_tuning("", "off"));
      REQUIRE(clblast::RetrieveParameters(ctx.device(), "Xgemm", clblast::Precision::kSingle, p) == clblast::StatusCode::kSuccess);
    }
    p.erase("PRECISION");
    std::string js = R"({"kernel_family": "xgemm", "results": [{"kernel": "Xgemm", "time": 1.5, "parameters": {)";
    bool first = true;
    for (const auto& kv : p) {
      js += (first ? "\"" : ", \"") + kv.first + "\": " + std::to_string(kv.second);
      first = false;
    }
    dvt::write_file(dir + "/xgemm.json", js + "}}]}");
    r = run_tune("--quick --runs 1 --no-layers --clblast-json " + dir + "/xgemm.json --out " + out, dir);
    INFO("dvanet_tune --clblast-json output:\n" << r.log);
    REQUIRE(r.rc == 0);
    CHECK(r.log.find("clblast_xgemm (" + dir + "/xgemm.json): SGEMM 256^3") != std::string::npos);
    const bool kept = r.log.find("-> kept") != std::string::npos;
    MESSAGE("--clblast-json with CLBlast's own parameters: " << std::string(kept ? "kept" : "dropped") << " (timing decides)");
    CHECK(kept != (r.log.find("-> dropped (slower than the defaults)") != std::string::npos));
    t = rt::parse_tuning(dvt::slurp(out), out);
    if (kept) {
      CHECK(std::unordered_map<std::string, size_t>(t.clblast_xgemm.begin(), t.clblast_xgemm.end()) == p);
    } else {
      CHECK(t.clblast_xgemm.empty());
    }
    fs::remove(out);
    r = run_tune("--quick --no-layers --clblast-json " + dir + "/missing.json --out " + out, dir);
    CHECK(r.rc == 2);
    CHECK(r.log.find("cannot read CLBlast tuner output " + dir + "/missing.json") != std::string::npos);
    CHECK_FALSE(fs::exists(out));
  }

  // --weights: the table is checked on NAME.selftest.bin of that model. A copy of the bundled
  // model with its fixture passes; the same fixture with every expected disparity 1 px off fails
  // (mean 1 px, far above the self-test's default-path limits), so the table is not written (the
  // knobs are); a model without a fixture is an input error with nothing written.
  const std::string models = std::string(DVANET_TEST_DATA_DIR) + "/../../models/";
  fs::copy_file(models + "dvanet_synth.safetensors", dir + "/good.safetensors");
  fs::copy_file(models + "dvanet_synth.selftest.bin", dir + "/good.selftest.bin");
  fs::copy_file(models + "dvanet_synth.safetensors", dir + "/off.safetensors");
  fs::copy_file(models + "dvanet_synth.safetensors", dir + "/bare.safetensors");
  {
    const auto bytes = dvanet::io::read_file_bytes(models + "dvanet_synth.selftest.bin");
    dvanet::selftest::Fixture fx = dvanet::selftest::parse_fixture(bytes, "bundled fixture");
    for (double& d : fx.disparity) d += 1.0;
    dvt::write_bytes(dir + "/off.selftest.bin", dvanet::selftest::encode_fixture(fx));
  }
  r = run_tune("--quick --runs 1 --weights " + dir + "/good.safetensors --out " + out, dir);
  INFO("dvanet_tune --weights good output:\n" << r.log);
  REQUIRE(r.rc == 0);
  CHECK(r.log.find("-> passed") != std::string::npos);
  CHECK(rt::parse_tuning(dvt::slurp(out), out).layers.size() == 5);
  fs::remove(out);
  r = run_tune("--quick --runs 1 --weights " + dir + "/off.safetensors --out " + out, dir);
  INFO("dvanet_tune --weights off output:\n" << r.log);
  REQUIRE(r.rc == 0);
  CHECK(r.log.find("-> FAILED") != std::string::npos);
  CHECK(r.log.find("-> passed") == std::string::npos);
  CHECK(r.log.find("per-layer table: not written (the device keeps the built-in table of its type)") != std::string::npos);
  t = rt::parse_tuning(dvt::slurp(out), out);
  CHECK(t.layers.empty());
  CHECK(t.conv3d_cob != 0);
  fs::remove(out);
  // (both refused before any timing: nothing measured, no device line)
  r = run_tune("--quick --runs 1 --weights " + dir + "/bare.safetensors --out " + out, dir);
  CHECK(r.rc == 2);
  CHECK(r.log.find("self-test fixture " + dir + "/bare.selftest.bin: cannot be read") != std::string::npos);
  CHECK(r.log.find("device ") == std::string::npos);
  r = run_tune("--quick --runs 1 --weights " + dir + "/missing.safetensors --out " + out, dir);
  CHECK(r.rc == 2);
  CHECK(r.log.find("--weights " + dir + "/missing.safetensors: no such file") != std::string::npos);
  CHECK(r.log.find("device ") == std::string::npos);
  CHECK_FALSE(fs::exists(out));
}

// The per-layer table decides the kernels of exactly the layer it names, under the Auto settings,
// and an explicit global path still forces its kernel. Each variant is checked against the double
// reference, |a-b| <= atol (outputs of magnitude ~4): conv3d F(2), direct and CLBlast measured max
// |diff| 8.3e-6 (PoCL 3.1, 2026-12-18), bar 1.7e-5; F(4) 1.4e-4, bar 3e-4; deconv3d and conv2d
// 2.3e-6, bar 5e-6.
TEST_CASE("per-layer table: an entry changes the path of its layer (and only under Auto)") {
  rt::Context ctx(dvt::test_device_index(), with_tuning("", "off"));
  const int cin = 16, cout = 20, D = 4, H = 6, W = 10;
  const auto x = dvt::randn(size_t(cin) * D * H * W, 61);
  const auto w = dvt::randn(size_t(cout) * cin * 27, 62, 0.2f);
  const auto b = dvt::randn(size_t(cout), 63, 0.3f);
  const auto ref = dvt::conv3d_ref(x, cin, D, H, W, w, b, cout, 3, 1, ops::Act::ReLU);
  auto tin = ctx.from_host(x, {cin, D, H, W}, "in");
  auto tout = ctx.tensor({cout, D, H, W}, "out");
  const std::string key = rt::layer_key("conv3d", cin, cout, 3, 1);
  // Runs the layer with `table` (and the global conv3d path `gp`); returns the last launch's name.
  auto run = [&](const std::map<std::string, rt::LayerChoice>& table, rt::Conv3dPath gp) {
    rt::Tuning t;
    t.layers = table;
    ctx.set_tuning(t);
    rt::OpSettings ops = ctx.settings().ops;
    ops.conv3d_path = gp;
    ctx.set_op_settings(ops);
    const auto cw = ops::conv3d_weights(ctx, w, b, cout, cin, 3, 1, "tbl");
    ops::conv3d(ctx, tin, tout, cw, ops::Act::ReLU);
    const std::string where = ctx.last_launch();
    // F(4) rounds more (its transforms have entries up to 1/4 and 24): its own bar.
    const double atol = where.find("F(4)") != std::string::npos ? 3e-4 : 1.7e-5;
    const auto r = dvt::allclose(ctx.to_host(tout), ref, atol, 0.0);
    MESSAGE(where << ": max |diff| " << r.max_abs << " (bar " << atol << ")");
    CHECK(r.ok);
    return where;
  };
  using LP = rt::LayerPath;
  const auto A = rt::Conv3dPath::Auto;
  // No entry: the launcher's own rule (Winograd F(2) for >= 16 output channels where it fits).
  const std::string dflt = run({{rt::layer_key("conv3d", 99, 99, 3, 1), {LP::CLBlast, 0, 0}}}, A);
  CHECK(dflt.find("bias_act") == std::string::npos);
  CHECK(run({{key, {LP::CLBlast, 0, 0}}}, A).find("bias_act") != std::string::npos);
  CHECK(run({{key, {LP::Winograd2, 0, 0}}}, A).find("winograd F(2)") != std::string::npos);
  if (ctx.limits().local_mem >= 230000) {  // the F(4) block fits (PoCL, Intel): F(4) runs
    CHECK(run({{key, {LP::Winograd4, 0, 0}}}, A).find("winograd F(4)") != std::string::npos);
  }
  CHECK(run({{key, {LP::Winograd2Chunked, 0, 0}}}, A).find("winograd F(2) chunked") != std::string::npos);
  const std::string direct = run({{key, {LP::Direct, 4, 8}}}, A);
  CHECK(direct.find("winograd") == std::string::npos);
  CHECK(direct.find("bias_act") == std::string::npos);
  CHECK(ops::detail3d::conv3d_tile(ctx, cout, false, key).cob == 4);
  CHECK(ops::detail3d::conv3d_tile(ctx, cout, false, key).xb == 8);
  CHECK(ops::detail3d::conv3d_tile(ctx, cout, false).cob != 4);  // other layers: not this tile
  // A forced global path wins over the entry.
  CHECK(run({{key, {LP::CLBlast, 0, 0}}}, rt::Conv3dPath::Direct).find("bias_act") == std::string::npos);
  CHECK(run({{key, {LP::Direct, 16, 4}}}, rt::Conv3dPath::CLBlast).find("bias_act") != std::string::npos);
  CHECK(run({{key, {LP::Direct, 16, 4}}}, rt::Conv3dPath::Winograd).find("winograd F(2)") != std::string::npos);

  // deconv3d: the entry's tile packs and runs the layer.
  {
    const int ci = 12, co = 8, d = 2, h = 3, wd = 5;
    const auto dx = dvt::randn(size_t(ci) * d * h * wd, 64);
    const auto dw = dvt::randn(size_t(ci) * co * 27, 65, 0.2f);
    const auto db = dvt::randn(size_t(co), 66, 0.3f);
    const auto dref = dvt::deconv3d_ref(dx, ci, d, h, wd, dw, db, co, ops::Act::None);
    rt::Tuning t;
    const std::string dkey = rt::layer_key("deconv3d", ci, co, 3, 2);
    t.layers = {{dkey, {LP::Direct, 4, 6}}};
    ctx.set_tuning(t);
    CHECK(ops::detail3d::conv3d_tile(ctx, co, true, dkey).xb == 6);
    const auto cw = ops::deconv3d_weights(ctx, dw, db, ci, co, "tbl.deconv");
    auto din = ctx.from_host(dx, {ci, d, h, wd}, "din");
    auto dout = ctx.tensor({co, 2 * d, 2 * h, 2 * wd}, "dout");
    ops::deconv3d(ctx, din, dout, cw, ops::Act::None);
    DVT_CHECK_CLOSE(ctx.to_host(dout), dref, 5e-6, 0.0);
  }

  // conv2d: dense k3 and 1x1, direct vs CLBlast by entry; Direct forced wins.
  for (int k : {3, 1}) {
    CAPTURE(k);
    const int ci = 8, co = 12, h = 9, wd = 13;
    const auto cx = dvt::randn(size_t(ci) * h * wd, 67);
    const auto cwt = dvt::randn(size_t(co) * ci * k * k, 68, 0.3f);
    const auto cb = dvt::randn(size_t(co), 69, 0.3f);
    const auto cref = dvt::conv2d_ref(cx, ci, h, wd, cwt, cb, co, k, 1, 1, ops::Act::None);
    auto cin2 = ctx.from_host(cx, {ci, h, wd}, "cin");
    auto cout2 = ctx.tensor({co, h, wd}, "cout");
    const std::string ckey = rt::layer_key("conv2d", ci, co, k, 1);
    auto run2 = [&](LP p, rt::Conv2dPath gp) {
      rt::Tuning t;
      t.layers = {{ckey, {p, 0, 0}}};
      ctx.set_tuning(t);
      rt::OpSettings ops = ctx.settings().ops;
      ops.conv2d_path = gp;
      ctx.set_op_settings(ops);
      const auto cw = ops::conv2d_weights(ctx, cwt, cb, co, ci, k, 1, 1, "tbl.conv2d");
      ops::conv2d(ctx, cin2, cout2, cw, ops::Act::None);
      const std::string where = ctx.last_launch();
      DVT_CHECK_CLOSE(ctx.to_host(cout2), cref, 5e-6, 0.0);
      return where;
    };
    CHECK(run2(LP::CLBlast, rt::Conv2dPath::Auto).find("bias_act") != std::string::npos);
    CHECK(run2(LP::Direct, rt::Conv2dPath::Auto).find("bias_act") == std::string::npos);
    CHECK(run2(LP::CLBlast, rt::Conv2dPath::Direct).find("bias_act") == std::string::npos);
    CHECK(run2(LP::Direct, rt::Conv2dPath::CLBlast).find("bias_act") != std::string::npos);
  }
}
