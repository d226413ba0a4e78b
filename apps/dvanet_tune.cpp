// dvanet_tune: the autotuner. Times the candidate kernel parameters of every tunable op on layer
// shapes of the network, keeps the fastest, then times every path of every convolution shape class
// (the per-layer table, apps/dvanet_tune/layers.cpp), checks the chosen table on the self-test
// fixture, and writes it all to the device's tuning file next to the program cache
// (runtime/tuning.hpp), which every later Context on that device loads.
//
//   dvanet_tune [--device N] [--runs 3] [--quick] [--clblast | --clblast-json FILE] [--fraction 0.05]
//               [--size 256x512] [--maxdisp 192] [--no-layers] [--weights FILE] [--out FILE] [--dry-run]
//
// Per-layer table: each class at the size the network gives it for a --size / --maxdisp input; the
// winners are checked by running the self-test fixture of the bundled model (or --weights, which
// needs its NAME.selftest.bin) with them: when the disparity leaves the self-test's default-path
// limits, the winograd4 entries become winograd2 and it is checked again; when it still fails the
// table is not written (the built-in table of the device type stays in use). Without a bundled model
// (and no --weights) the winograd4 entries become winograd2 unchecked; a --weights model without its
// fixture is an input error (exit 2, nothing written, refused before any timing).
//
// Knobs and their layer shapes (full resolution at 128x256 / maxdisp 192 unless --quick):
//   conv3d_tile      direct conv3d (hourglass stride-2 32->64) + deconv3d (64->32), COB x XB
//   winograd_lws     Winograd conv3d 32->32, work-group size
//   conv2d_dense     first_conv 7x7 32->32, pixels per vector x vectors per work-item
//   conv2d_pointwise MBConv 1x1 128->768, same
//   clblast_xgemm    (--clblast) clblast::TuneXgemm at 512^3 over `fraction` of its search space, or
//                    (--clblast-json) the best result of a clblast_tuner_xgemm run (clblast-utils)
// Each candidate: a warm-up run (which also builds its program), then the median of --runs runs.
// --quick: small shapes and two candidates per knob (the default and one other), for tests.
// --clblast is slow on PoCL (every candidate is a program build; minutes even at --fraction 0.05).
// Exit status: 0 written, 2 usage, 3 device/runtime error (nothing written).
#include <unistd.h>

#include <clblast.h>
#include <sys/stat.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <initializer_list>
#include <iterator>
#include <unordered_map>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "cli_util.hpp"
#include "dvanet_tune/layers.hpp"
#include "model/self_test.hpp"
#include "ops/op_util.hpp"
#include "runtime/context.hpp"
#include "runtime/tuning.hpp"

namespace {

using dvanet::rt::Context;
using dvanet::rt::Tensor;
using dvanet::rt::Tuning;
namespace ops = dvanet::ops;

using dvanet::cli::randn;
using dvanet::tune::time_ms;

// The candidates of a two-parameter knob: {0, 0} (the built-in defaults) first, then with --quick
// only `quick_alt`, else every (a, b) of as x bs.
std::vector<std::pair<int, int>> candidates(bool quick, std::pair<int, int> quick_alt, std::initializer_list<int> as,
                                            std::initializer_list<int> bs) {
  std::vector<std::pair<int, int>> c = {{0, 0}};
  if (quick) {
    c.push_back(quick_alt);
    return c;
  }
  for (int a : as)
    for (int b : bs) c.push_back({a, b});
  return c;
}

struct Shapes {
  int D, H, W;       // full-resolution 3D volume {32, D, H, W}
  int h2d, w2d;      // 2D full resolution (first_conv)
  int hq, wq;        // quarter resolution (MBConv 1x1)
};

void usage() {
  std::puts(
      "usage: dvanet_tune [--device N] [--runs 3] [--quick] [--clblast | --clblast-json FILE] [--fraction 0.05]\n"
      "                   [--size 256x512] [--maxdisp 192] [--no-layers] [--weights FILE] [--out FILE] [--dry-run]\n"
      "Times candidate kernel parameters on this device and writes the fastest to its tuning file\n"
      "(default: <program cache dir>/tune-<device hash>.txt, loaded by every later run).\n"
      "Then times every path of every convolution layer class (Winograd F(2)/F(4)/chunked, direct tiles,\n"
      "CLBlast) at the layer sizes of a --size HxW / --maxdisp input and records the winners per layer,\n"
      "after checking them on the bundled model's self-test fixture (--weights: another model with its\n"
      "NAME.selftest.bin). --no-layers: global knobs only. Reset: delete the file (or DVANET_TUNING=off).");
}

}  // namespace

int main(int argc, char** argv) {
  int device = 0, runs = 3;
  bool quick = false, tune_clblast = false, dry = false, layers = true;
  double fraction = 0.05;
  std::string out, clblast_json, weights_opt;
  dvanet::tune::LayerOptions lo;
  bool size_given = false;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      auto value = [&]() -> std::string {
        if (i + 1 >= argc) throw dvanet::cli::UsageError(a + " needs a value");
        return argv[++i];
      };
      if (a == "--device") {
        device = dvanet::cli::parse_int(a, value());
      } else if (a == "--runs") {
        runs = dvanet::cli::parse_int(a, value());
        if (runs < 1 || runs > 100) throw dvanet::cli::UsageError("--runs must be 1..100");
      } else if (a == "--fraction") {
        fraction = dvanet::cli::parse_double(a, value());
        if (!(fraction > 0 && fraction <= 1)) throw dvanet::cli::UsageError("--fraction must be in (0, 1]");
      } else if (a == "--out") {
        out = value();
      } else if (a == "--quick") {
        quick = true;
      } else if (a == "--clblast-json") {
        clblast_json = value();
      } else if (a == "--clblast") {
        tune_clblast = true;
      } else if (a == "--dry-run") {
        dry = true;
      } else if (a == "--no-layers") {
        layers = false;
      } else if (a == "--weights") {
        weights_opt = value();
      } else if (a == "--size") {
        const std::string v = value();
        const auto x = v.find('x');
        if (x == std::string::npos) throw dvanet::cli::UsageError("--size '" + v + "': expected HxW, e.g. 256x512");
        lo.height = dvanet::cli::parse_int(a, v.substr(0, x));
        lo.width = dvanet::cli::parse_int(a, v.substr(x + 1));
        size_given = true;
        if (lo.height < 32 || lo.width < 32 || lo.height > 2048 || lo.width > 2048 || lo.height % 16 || lo.width % 16)
          throw dvanet::cli::UsageError("--size " + v + ": H and W must be multiples of 16 in 32..2048");
      } else if (a == "--maxdisp") {
        lo.maxdisp = dvanet::cli::parse_int(a, value());
        size_given = true;
        if (lo.maxdisp < 64 || lo.maxdisp > 1024 || lo.maxdisp % 64)
          throw dvanet::cli::UsageError("--maxdisp must be a multiple of 64 in 64..1024");
      } else if (a == "-h" || a == "--help") {
        usage();
        return 0;
      } else {
        throw dvanet::cli::UsageError("unknown option '" + a + "' (see --help)");
      }
    }
  } catch (const dvanet::cli::UsageError& e) {
    return dvanet::cli::error_exit("dvanet_tune", e.what(), 2);
  }
  try {
    // The cache directory (and Winograd m) of the environment, but tuned from the defaults: no
    // earlier tuning file, no tile or path override.
    dvanet::rt::Settings settings = dvanet::cli::device_settings(device);
    settings.tuning_file = "off";
    dvanet::rt::OpSettings ops;
    ops.winograd_m = settings.ops.winograd_m;
    settings.ops = ops;
    std::unordered_map<std::string, size_t> imported;
    if (!clblast_json.empty()) {  // read (and validate) before the slow part
      std::ifstream f(clblast_json, std::ios::binary);
      if (!f) throw dvanet::InputError("cannot read CLBlast tuner output " + clblast_json);
      std::string text((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
      imported = dvanet::rt::clblast_tuner_best(text, clblast_json);
    }
    // --weights and its self-test fixture, checked before the slow part (the fixture is read again
    // where the per-layer table is checked)
    if (!weights_opt.empty()) {
      (void)dvanet::cli::resolve_weights(weights_opt);  // InputError: missing, or a directory
      const std::string fp = dvanet::selftest::fixture_path_for(weights_opt);
      if (layers && !std::ifstream(fp, std::ios::binary)) throw dvanet::InputError("self-test fixture " + fp + ": cannot be read");
    }
    Context ctx(device, settings);
    const auto& lim = ctx.limits();
    if (out.empty()) out = ctx.tuning_path();
    if (out.empty() && !dry) {
      std::fprintf(stderr, "dvanet_tune: no cache directory (DVANET_CL_CACHE_DIR=off?): give --out FILE\n");
      return 2;
    }
    const Shapes s = quick ? Shapes{6, 8, 16, 24, 40, 8, 16} : Shapes{48, 32, 64, 128, 256, 32, 64};
    std::printf("device %d: %s (%s)\n", device, ctx.info().name.c_str(), ctx.info().platform.c_str());
    Tuning best;  // all zero: the defaults

    // --- conv3d_tile: hourglass conv1 (32 -> 64, stride 2) + conv6 (deconv 64 -> 32) ---
    {
      const auto x = randn(size_t(32) * s.D * s.H * s.W, 1, 1.0f);
      const auto wc = randn(size_t(64) * 32 * 27, 2, 0.05f), wd = randn(size_t(64) * 32 * 27, 3, 0.05f);
      const std::vector<float> b64(64, 0.1f), b32(32, 0.1f);
      Tensor tin = ctx.from_host(x, {32, s.D, s.H, s.W}, "tune.in");
      Tensor tmid = ctx.tensor({64, (s.D + 1) / 2, (s.H + 1) / 2, (s.W + 1) / 2}, "tune.mid");
      Tensor tup = ctx.tensor({32, 2 * ((s.D + 1) / 2), 2 * ((s.H + 1) / 2), 2 * ((s.W + 1) / 2)}, "tune.up");
      std::printf("conv3d_tile (conv3d 32->64 s2 + deconv3d 64->32 at {32,%d,%d,%d}):\n", s.D, s.H, s.W);
      double best_ms = 1e300, def_ms = 0;
      for (auto [cob, xb] : candidates(quick, {8, 4}, {4, 8, 16}, {2, 4, 6, 8})) {
        Tuning t;
        t.use_builtin = false;  // the global knob alone, not the built-in per-layer table
        t.conv3d_cob = cob;
        t.conv3d_xb = xb;
        ctx.set_tuning(t);
        const auto cw = ops::conv3d_weights(ctx, wc, b64, 64, 32, 3, 2, "tune.conv3d");
        const auto dw = ops::deconv3d_weights(ctx, wd, b32, 64, 32, "tune.deconv3d");
        const double ms = time_ms(ctx, runs, [&] {
          ops::conv3d(ctx, tin, tmid, cw, ops::Act::ReLU);
          ops::deconv3d(ctx, tmid, tup, dw, ops::Act::ReLU);
        });
        const ops::DirectPlan& eff = cw.plan.direct;  // the tile the layer was packed for and ran
        std::printf("  %-8s %2dx%-2d %9.2f ms\n", cob ? "" : "default", eff.cob, eff.xb, ms);
        if (!cob) def_ms = ms;
        if (ms < best_ms) {
          best_ms = ms;
          best.conv3d_cob = eff.cob;
          best.conv3d_xb = eff.xb % 2 ? eff.xb + 1 : eff.xb;
        }
      }
      std::printf("  -> %dx%d (%.2fx the default)\n", best.conv3d_cob, best.conv3d_xb, def_ms / best_ms);
    }

    // --- winograd_lws ---
    {
      const auto x = randn(size_t(32) * s.D * s.H * s.W, 4, 1.0f);
      const auto w = randn(size_t(32) * 32 * 27, 5, 0.05f);
      const std::vector<float> b(32, 0.1f);
      Tensor tin = ctx.from_host(x, {32, s.D, s.H, s.W}, "tune.in");
      Tensor tout = ctx.tensor({32, s.D, s.H, s.W}, "tune.out");
      std::printf("winograd_lws (conv3d 32->32 at {32,%d,%d,%d}):\n", s.D, s.H, s.W);
      double best_ms = 1e300, def_ms = 0;
      Tuning keep = best;
      const std::vector<int> lws_cands = quick ? std::vector<int>{0, 64} : std::vector<int>{0, 32, 64, 128, 256};
      for (int lws : lws_cands) {
        if (lws && lim.max_work_group && size_t(lws) > lim.max_work_group) continue;
        Tuning t;
        t.use_builtin = false;
        t.winograd_lws = lws;
        ctx.set_tuning(t);
        const auto cw = ops::conv3d_weights(ctx, w, b, 32, 32, 3, 1, "tune.winograd");
        const double ms = time_ms(ctx, runs, [&] { ops::conv3d(ctx, tin, tout, cw, ops::Act::ReLU); });
        std::printf("  %-8s %4d %9.2f ms\n", lws ? "" : "default", lws ? lws : (lim.is_cpu ? 128 : 64), ms);
        if (!lws) def_ms = ms;
        if (ms < best_ms) {
          best_ms = ms;
          keep.winograd_lws = lws ? lws : (lim.is_cpu ? 128 : 64);
        }
      }
      best.winograd_lws = keep.winograd_lws;
      std::printf("  -> %d (%.2fx the default)\n", best.winograd_lws, def_ms / best_ms);
    }

    // --- conv2d_dense / conv2d_pointwise ---
    for (int pw = 0; pw < 2; ++pw) {
      const int cin = pw ? 128 : 32, cout = pw ? 768 : 32, k = pw ? 1 : 7;
      const int H = pw ? s.hq : s.h2d, W = pw ? s.wq : s.w2d;
      const auto x = randn(size_t(cin) * H * W, 6, 1.0f);
      const auto w = randn(size_t(cout) * cin * k * k, 7, 0.05f);
      const std::vector<float> b(size_t(cout), 0.1f);
      Tensor tin = ctx.from_host(x, {cin, H, W}, "tune.in2d");
      Tensor tout = ctx.tensor({cout, H, W}, "tune.out2d");
      std::printf("%s (conv2d %d->%d k%d at %dx%d):\n", pw ? "conv2d_pointwise" : "conv2d_dense", cin, cout, k, H, W);
      double best_ms = 1e300, def_ms = 0;
      int bvw = 0, bxv = 0;
      for (auto [vw, xv] : candidates(quick, {4, 2}, {1, 4, 8}, {1, 2, 4})) {
        Tuning t;
        t.use_builtin = false;
        (pw ? t.conv2d_pw_vw : t.conv2d_dense_vw) = vw;
        (pw ? t.conv2d_pw_xv : t.conv2d_dense_xv) = xv;
        ctx.set_tuning(t);
        const auto cw = ops::conv2d_weights(ctx, w, b, cout, cin, k, 1, 1, "tune.conv2d");
        const double ms = time_ms(ctx, runs, [&] { ops::conv2d(ctx, tin, tout, cw, ops::Act::SiLU); });
        std::printf("  %-8s %d,%d %9.2f ms\n", vw ? "" : "default", vw, xv, ms);
        if (!vw) def_ms = ms;
        if (ms < best_ms) {
          best_ms = ms;
          bvw = vw;
          bxv = xv;
        }
      }
      // The default's values are not visible here: keep "default" (0) when it won.
      (pw ? best.conv2d_pw_vw : best.conv2d_dense_vw) = bvw;
      (pw ? best.conv2d_pw_xv : best.conv2d_dense_xv) = bxv;
      std::printf("  -> %s (%.2fx the default)\n", bvw ? (std::to_string(bvw) + "," + std::to_string(bxv)).c_str() : "default",
                  def_ms / best_ms);
    }

    // --- CLBlast Xgemm ---
    if (tune_clblast) {
      const size_t n = quick ? 128 : 512;
      std::printf("clblast_xgemm (clblast::TuneXgemm %zu^3, fraction %.3f) ...\n", n, fraction);
      std::fflush(stdout);
      std::unordered_map<std::string, size_t> p;
      const auto st = clblast::TuneXgemm<float>(ctx.queue_ptr(), n, n, n, fraction, p);
      if (st != clblast::StatusCode::kSuccess) throw dvanet::ClError("clblast::TuneXgemm", int(st), "dvanet_tune");
      p.erase("PRECISION");
      best.clblast_xgemm = p;
      std::printf("  -> %zu parameters (checked against the defaults below)\n", p.size());
    }

    if (!imported.empty()) best.clblast_xgemm = imported;
    // CLBlast parameters are kept only when they beat CLBlast's own defaults for this device on a
    // square SGEMM (a tuner run over a small sample, or at another size, can pick slower ones).
    if (!best.clblast_xgemm.empty()) {
      const size_t n = quick ? 256 : 1024;
      std::unordered_map<std::string, size_t> defaults;
      if (clblast::RetrieveParameters(ctx.device(), "Xgemm", clblast::Precision::kSingle, defaults) !=
          clblast::StatusCode::kSuccess)
        defaults.clear();
      Tensor A = ctx.from_host(randn(n * n, 8, 1.0f), {int(n), int(n)}, "tune.A");
      Tensor B = ctx.from_host(randn(n * n, 9, 1.0f), {int(n), int(n)}, "tune.B");
      Tensor Cm = ctx.tensor({int(n), int(n)}, "tune.C");
      auto gemm = [&] {
        const auto st = clblast::Gemm<float>(clblast::Layout::kRowMajor, clblast::Transpose::kNo,
                                             clblast::Transpose::kNo, n, n, n, 1.0f, A.mem(), 0, n, B.mem(), 0, n,
                                             0.0f, Cm.mem(), 0, n, ctx.queue_ptr());
        if (st != clblast::StatusCode::kSuccess) throw dvanet::ClError("clblast::Gemm", int(st), "dvanet_tune SGEMM");
      };
      const double t_def = time_ms(ctx, runs, gemm);
      Tuning with = best;
      ctx.set_tuning(with);  // installs them (or throws naming OverrideParameters)
      const double t_new = time_ms(ctx, runs, gemm);
      const double gf = 2.0 * double(n) * n * n * 1e-6;
      std::printf("clblast_xgemm (%s): SGEMM %zu^3 %.1f ms (%.2f GFLOP/s) vs CLBlast's defaults %.1f ms (%.2f GFLOP/s)",
                  imported.empty() ? "TuneXgemm" : clblast_json.c_str(), n, t_new, gf / t_new, t_def, gf / t_def);
      if (t_new < t_def) {
        std::printf(" -> kept\n");
      } else {
        std::printf(" -> dropped (slower than the defaults)\n");
        best.clblast_xgemm.clear();
        if (!defaults.empty()) clblast::OverrideParameters(ctx.device(), "Xgemm", clblast::Precision::kSingle, defaults);
      }
    }
    // --- per-layer paths (apps/dvanet_tune/layers.cpp), measured with the global knobs chosen above ---
    if (layers) {
      if (quick && !size_given) lo = {64, 128, 64, 1, true};
      lo.runs = runs;
      lo.quick = quick;
      Tuning base = best;
      base.use_builtin = false;
      Tuning cand = best;
      cand.layers = dvanet::tune::tune_layers(ctx, lo, base);
      const std::string weights = weights_opt.empty() ? dvanet::cli::find_bundled_model() : weights_opt;
      auto drop_f4 = [&] {
        bool any = false;
        for (auto& kv : cand.layers)
          if (kv.second.path == dvanet::rt::LayerPath::Winograd4) kv.second.path = dvanet::rt::LayerPath::Winograd2, any = true;
        return any;
      };
      bool ok = false;
      if (weights.empty()) {
        std::printf("per-layer table: no bundled model (%s) to check it on: winograd4 entries -> winograd2\n",
                    dvanet::cli::bundled_model_not_found().c_str());
        drop_f4();
        ok = true;
      }
      for (int attempt = 0; !ok && attempt < 2; ++attempt) {
        if (attempt == 1) {
          if (!drop_f4()) break;
          std::printf("per-layer table: checking again with winograd2 instead of winograd4\n");
        }
        char tmpl[] = "/tmp/dvanet_tune_check_XXXXXX";
        const int fd = ::mkstemp(tmpl);
        if (fd < 0) throw dvanet::DeviceError("dvanet_tune: cannot create a temporary file in /tmp");
        const std::string check = dvanet::rt::format_tuning(cand, "dvanet_tune check");
        const bool written = ::write(fd, check.data(), check.size()) == ssize_t(check.size());
        ::close(fd);
        std::string report;
        try {
          ok = written && dvanet::tune::validate_on_fixture(device, settings, weights, tmpl, report);
        } catch (...) {
          std::remove(tmpl);
          throw;
        }
        std::remove(tmpl);
        std::printf("per-layer table: %s -> %s\n", report.c_str(), ok ? "passed" : "FAILED");
      }
      if (ok) {
        best.layers = cand.layers;
      } else {
        std::printf("per-layer table: not written (the device keeps the built-in table of its type)\n");
      }
    }

    const std::string text =
        dvanet::rt::format_tuning(best, "written by dvanet_tune for " + ctx.info().name + " (" + ctx.info().platform +
                                            ", driver " + ctx.info().driver + ")" + (quick ? ", --quick shapes" : ""));
    // Validate what we write with the same parser every Context uses.
    (void)dvanet::rt::parse_tuning(text, out.empty() ? "(dry run)" : out);
    if (dry) {
      std::fputs(text.c_str(), stdout);
      return 0;
    }
    const std::string tmp = out + ".tmp." + std::to_string(::getpid());  // unique: tuners may run at once
    {
      std::ofstream f(tmp, std::ios::binary | std::ios::trunc);
      f << text;
      f.close();
      if (!f) {
        std::remove(tmp.c_str());
        std::fprintf(stderr, "dvanet_tune: cannot write %s\n", tmp.c_str());
        return 3;
      }
    }
    if (std::rename(tmp.c_str(), out.c_str()) != 0) {
      std::remove(tmp.c_str());
      std::fprintf(stderr, "dvanet_tune: cannot rename %s to %s: %s\n", tmp.c_str(), out.c_str(), std::strerror(errno));
      return 3;
    }
    std::printf("wrote %s\n%s", out.c_str(), text.c_str());
  } catch (const dvanet::InputError& e) {
    return dvanet::cli::error_exit("dvanet_tune", e.what(), 2);
  } catch (const std::exception& e) {
    return dvanet::cli::error_exit("dvanet_tune", e.what(), 3);
  }
  return 0;
}
