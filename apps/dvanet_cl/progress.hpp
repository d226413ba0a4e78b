// dvanet_cl's progress bar on stderr (folder and video modes): a bar redrawn in place on a terminal,
// one line per item otherwise; error lines start on a fresh line.
#pragma once
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <string>

namespace dvanet::cl_app {

class Progress {
 public:
  // total 0: unknown (the bar shows the count only).
  Progress(size_t total, bool quiet) : total_(total), quiet_(quiet), tty_(::isatty(2) != 0) {}
  void done(size_t i, const std::string& name, double ms) {
    if (quiet_) return;
    if (tty_) {
      const int width = 30;
      const int filled = total_ ? std::min(width, int(double(i) / double(total_) * width)) : 0;
      std::string bar(size_t(filled), '#');
      bar.resize(width, '.');
      std::fprintf(stderr, "\r\033[K[%s] %zu/%s  %s  %.0f ms", bar.c_str(), i, of().c_str(), name.c_str(), ms);
      drawn_ = true;
    } else {
      std::fprintf(stderr, "[%zu/%s] %s: %.1f ms\n", i, of().c_str(), name.c_str(), ms);
    }
    std::fflush(stderr);
  }
  // An error line: starts on a fresh line when the bar is drawn.
  void error(const std::string& msg) {
    if (tty_ && drawn_) std::fprintf(stderr, "\r\033[K");
    std::fprintf(stderr, "dvanet_cl: %s\n", msg.c_str());
    std::fflush(stderr);
  }
  // A pair skipped by --skip-existing (one line when not on a terminal; the bar is not advanced).
  void skipped(size_t i, const std::string& name) {
    if (quiet_ || tty_) return;
    std::fprintf(stderr, "[%zu/%s] %s: skipped (outputs exist)\n", i, of().c_str(), name.c_str());
    std::fflush(stderr);
  }
  void finish() {
    if (tty_ && drawn_ && !quiet_) std::fprintf(stderr, "\n");
  }

 private:
  std::string of() const { return total_ ? std::to_string(total_) : std::string("?"); }
  size_t total_;
  bool quiet_, tty_, drawn_ = false;
};

}  // namespace dvanet::cl_app
