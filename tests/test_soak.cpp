// Soak (issue 19, label `soak`): hundreds of small pairs through one Model, the size changing on
// every pair (64x64, 96x64, 64x128 at maxdisp 64, so the buffers are re-planned each time), checking
// that every output is bit-identical to the first one of its size, that the live cl_mem count and
// the peak device bytes stay where they were after the first pass, and that the host's resident
// memory (/proc/self/statm) grows by less than kRssBoundMiB, and the malloc heap in use by less than
// kHeapBoundMiB, after the first pass. Runtime on PoCL,
// 2 cores: 95-105 s wall on this project's shared machine (about 35 s of CPU).
#include <malloc.h>
#include <unistd.h>

#include <cstring>
#include <fstream>

#include "dvanet/dvanet.hpp"
#include "runtime/context.hpp"
#include "test_util.hpp"

namespace {

constexpr int kPasses = 70;  // x 3 sizes = 210 pairs
// Measured growth after the first pass, 2026-12-18 (PoCL 3.1, Intel Xeon, 2 cores; the MESSAGE
// line): 1.5 MiB alone (158.2 -> 159.7 MiB), 3.0 MiB during the full ctest run (steps of 1.5 MiB:
// allocator arenas, not a per-pair growth); live cl_mem 281 throughout, peak device bytes unchanged.
// The bound is twice the larger figure: a leak of 30 KB a pair (a 64x64 disparity and depth map are
// 32 KB) would exceed it over the 209 pairs after the first pass.
constexpr double kRssBoundMiB = 6.0;
// Under AddressSanitizer (CI stage 2) freed blocks stay resident in ASan's quarantine (256 MB by
// default) and mallinfo reports nothing, so the host-memory bounds mean nothing there (measured:
// +164 MiB RSS); they are checked in the plain builds (stages 1 and 1b). Everything else is checked
// in every build.
#if defined(__SANITIZE_ADDRESS__)
constexpr bool kHostMemoryChecked = false;
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
constexpr bool kHostMemoryChecked = false;
#else
constexpr bool kHostMemoryChecked = true;
#endif
#else
constexpr bool kHostMemoryChecked = true;
#endif
// The malloc heap in use (mallinfo2) is the sharper test of a host leak: measured growth after the
// first pass 0.04 MiB (152.20 -> 152.24 MiB, same run as the 1.5 MiB RSS figure). Bound 0.25 MiB,
// above twice the measurement because other OpenCL runtimes allocate through malloc differently; a
// leak of 1.3 KB a pair exceeds it.
constexpr double kHeapBoundMiB = 0.25;

double rss_mib() {
  std::ifstream f("/proc/self/statm");
  long size = 0, resident = 0;
  f >> size >> resident;
  REQUIRE(f);
  return double(resident) * double(::sysconf(_SC_PAGESIZE)) / (1024.0 * 1024.0);
}

// Bytes of the malloc heap in use (glibc mallinfo2: small blocks + mmap'ed blocks), MiB.
double heap_mib() {
  const struct mallinfo2 mi = ::mallinfo2();
  return double(mi.uordblks + mi.hblkhd) / (1024.0 * 1024.0);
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
  double rss_first = 0, rss_max = 0, rss_mid = 0, heap_first = 0, heap_max = 0;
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
      heap_first = heap_mib();
    } else {
      heap_max = std::max(heap_max, heap_mib());
      if (live != mem_after_first) ++mem_changes;
      rss_max = std::max(rss_max, rss_mib());
      if (pass == kPasses / 2) rss_mid = rss_max;
    }
  }
  MESSAGE("soak: " << kPasses * 3 << " pairs; live cl_mem after pass 1 " << mem_after_first << ", at the end "
                   << dvanet::rt::live_mem_objects() << "; peak device bytes " << peak_after_first << " -> "
                   << m.peak_device_bytes() << "; RSS after pass 1 " << rss_first << " MiB, max by pass " << kPasses / 2 + 1 << " " << rss_mid << " MiB, max later " << rss_max
                   << " MiB (growth " << rss_max - rss_first << " MiB, bound " << kRssBoundMiB << "); malloc heap in use after pass 1 "
                   << heap_first << " MiB, max later " << heap_max << " MiB");
  CHECK(mismatches == 0);
  CHECK(mem_changes == 0);
  CHECK(m.peak_device_bytes() == peak_after_first);
  if (kHostMemoryChecked) {
    CHECK(rss_max - rss_first < kRssBoundMiB);
    CHECK(heap_max - heap_first < kHeapBoundMiB);
  } else {
    MESSAGE("AddressSanitizer build: host-memory bounds not applicable (quarantine), checked in the plain builds");
  }
}
