// Soak (issue 19, label `soak`): hundreds of small pairs through one Model, the size changing on
// every pair (64x64, 96x64, 64x128 at maxdisp 64, so the buffers are re-planned each time), checking
// that every output is bit-identical to the first one of its size, that the live cl_mem count and
// the peak device bytes stay where they were after the first pass, and that the host's resident
// memory (/proc/self/statm) grows by less than kRssBoundMiB after the first pass. Runtime about
// 75 s on PoCL, 2 cores (shared machine).
#include <unistd.h>

#include <cstring>
#include <fstream>

#include "dvanet/dvanet.hpp"
#include "runtime/context.hpp"
#include "test_util.hpp"

namespace {

constexpr int kPasses = 70;  // x 3 sizes = 210 pairs
// Measured growth after the first pass, 2026-12-18 (PoCL 3.1, Intel Xeon, 2 cores; the MESSAGE
// line): 1.5 MiB over 99 further passes (158.2 -> 159.7 MiB), live cl_mem 281 throughout, peak device
// bytes unchanged. The bound is about twice that.
constexpr double kRssBoundMiB = 3.0;

double rss_mib() {
  std::ifstream f("/proc/self/statm");
  long size = 0, resident = 0;
  f >> size >> resident;
  REQUIRE(f);
  return double(resident) * double(::sysconf(_SC_PAGESIZE)) / (1024.0 * 1024.0);
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0;
}

}  // namespace

TEST_CASE("soak: 210 pairs of alternating sizes through one Model: outputs bit-identical, device and host memory flat") {
  dvanet::ModelOptions o;
  o.device = dvt::test_device_index();
  o.weights = std::string(DVANET_TEST_DATA_DIR) + "/../../models/dvanet_synth.safetensors";
  o.maxdisp = 64;
  dvanet::Model m(o);
  struct Size {
    int w, h;
    dvanet::ImageRGB8 left, right;
    std::vector<float> disp, depth;
  };
  std::vector<Size> sizes = {{64, 64, {}, {}, {}, {}}, {96, 64, {}, {}, {}, {}}, {64, 128, {}, {}, {}, {}}};
  for (size_t k = 0; k < sizes.size(); ++k) {
    sizes[k].left = dvt::textured(sizes[k].w, sizes[k].h, 0, unsigned(k));
    sizes[k].right = dvt::textured(sizes[k].w, sizes[k].h, 4, unsigned(k));
  }
  long mem_after_first = 0;
  uint64_t peak_after_first = 0;
  double rss_first = 0, rss_max = 0;
  size_t mismatches = 0, mem_changes = 0;
  for (int pass = 0; pass < kPasses; ++pass) {
    for (auto& s : sizes) {
      const auto out = m.run(s.left, s.right);
      if (pass == 0) {
        s.disp = out.disparity;
        s.depth = out.depth_norm;
      } else if (!same_bits(out.disparity, s.disp) || !same_bits(out.depth_norm, s.depth)) {
        ++mismatches;
      }
    }
    const long live = dvanet::rt::live_mem_objects();
    if (pass == 0) {
      mem_after_first = live;
      peak_after_first = m.peak_device_bytes();
      rss_first = rss_mib();
    } else {
      if (live != mem_after_first) ++mem_changes;
      rss_max = std::max(rss_max, rss_mib());
    }
  }
  MESSAGE("soak: " << kPasses * 3 << " pairs; live cl_mem after pass 1 " << mem_after_first << ", at the end "
                   << dvanet::rt::live_mem_objects() << "; peak device bytes " << peak_after_first << " -> "
                   << m.peak_device_bytes() << "; RSS after pass 1 " << rss_first << " MiB, max later " << rss_max
                   << " MiB (growth " << rss_max - rss_first << " MiB, bound " << kRssBoundMiB << ")");
  CHECK(mismatches == 0);
  CHECK(mem_changes == 0);
  CHECK(m.peak_device_bytes() == peak_after_first);
  CHECK(rss_max - rss_first < kRssBoundMiB);
}
