// dvanet_cl --self-test [-d N] [-w FILE]: runs dvanet::self_test() and prints one line per kernel path
// (its error against the float64 answer, its limits, PASS / FAIL), then the device and its driver.
// Exit 0 when the default path passes, 3 when it fails (the device computes DVANet wrongly), 2 when
// the fixture is missing or damaged.
#include <cmath>
#include <cstdio>
#include <string>

#include "cli_util.hpp"
#include "dvanet_cl/dvanet_cl.hpp"

namespace dvanet::cl_app {

int self_test_cmd(const Args& a) {
  SelfTestOptions so;
  so.device = a.device;
  so.weights = cli::resolve_weights(a.weights);
  if (so.weights.empty()) throw InputError("--self-test: no weights: " + cli::bundled_model_not_found() + "; pass --weights FILE");
  if (!a.quiet) {
    std::printf("self-test: running every kernel path on a small fixture (the first run on a device compiles the kernels)\n");
    std::fflush(stdout);
  }
  const SelfTestReport r = self_test(so);
  if (!a.quiet) {
    std::printf("fixture %s: %dx%d, maxdisp %d, weights %s\n", r.fixture.c_str(), r.width, r.height, r.maxdisp,
                r.weights.c_str());
    std::printf("%-62s %10s %10s %21s  %s\n", "path", "mean|err|", "max|err|", "limits mean / max", "result");
  }
  for (const auto& p : r.paths) {
    if (a.quiet && p.pass) continue;
    const char* verdict = !p.ran ? "SKIPPED" : p.pass ? "PASS" : "FAIL";
    char errs[64];
    if (p.ran && p.note.empty())
      std::snprintf(errs, sizeof errs, "%10.2e %10.2e", p.mean_abs, p.max_abs);
    else
      std::snprintf(errs, sizeof errs, "%10s %10s", "-", "-");
    std::printf("%-62s %s %10.1e / %8.1e  %s (%.1f s)%s%s\n", p.name.c_str(), errs, p.mean_bar, p.max_bar, verdict, p.seconds,
                p.note.empty() ? "" : ": ", cli::one_line(p.note).c_str());
  }
  std::printf("device %d: %s (%s), driver %s, %s\n", r.device.index, r.device.name.c_str(), r.device.platform.c_str(),
              r.device.driver.c_str(), r.device.version.c_str());
  std::printf("self-test %s: the default path %s\n", r.default_pass ? "PASSED" : "FAILED",
              r.default_pass ? "computes DVANet within its limits on this device"
                             : "does NOT compute DVANet within its limits on this device");
  return r.default_pass ? 0 : 3;
}

}  // namespace dvanet::cl_app
