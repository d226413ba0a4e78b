// Determinism and the thread-safety rules of include/dvanet/dvanet.hpp:
//   - the same input gives bit-identical outputs across runs and across two Model instances;
//   - two threads, each with its own Model on the same device, give the same bits as one thread;
//   - list_devices() from several threads at once;
//   - several Contexts compiling the same programs at once share the on-disk program cache safely
//     (temporary file + rename; every entry left is valid and no temporary is left behind).
// The suite also runs in a ThreadSanitizer build (DVANET_TSAN=ON, see .ci/run and tests/tsan.supp).
#include <atomic>
#include <cstring>
#include <filesystem>
#include <functional>
#include <thread>

#include "dvanet/dvanet.hpp"
#include "runtime/context.hpp"
#include "test_util.hpp"

namespace fs = std::filesystem;
using namespace dvanet;

namespace {

constexpr int kMaxdisp = 64;

using dvt::textured;

ModelOptions options() {
  return {dvt::test_device_index(), dvt::data_path("e2e/official/weights.ckpt"), kMaxdisp, false};
}

bool same_bits(const std::vector<float>& a, const std::vector<float>& b) {
  return a.size() == b.size() && (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

bool same_outputs(const Outputs& a, const Outputs& b) {
  return same_bits(a.disparity, b.disparity) && same_bits(a.depth_norm, b.depth_norm) &&
         same_bits(a.channel_attention, b.channel_attention) && same_bits(a.probability, b.probability);
}

struct Pair {
  ImageRGB8 left, right;
};
const std::vector<Pair>& pairs() {
  static const std::vector<Pair> p = {{textured(64, 64, 0, 1), textured(64, 64, 5, 1)},
                                      {textured(96, 64, 0, 2), textured(96, 64, 3, 2)}};
  return p;
}

RunOptions all_outputs() {
  RunOptions o;
  o.channel_attention = true;
  o.probability = true;
  return o;
}

// Runs body(t, together) on n threads, t = 0 .. n-1, where together() returns once every thread has
// called it (what follows it overlaps across the threads). Returns each thread's exception message,
// "" for a thread that returned.
std::vector<std::string> on_threads(int n, const std::function<void(int, const std::function<void()>&)>& body) {
  std::vector<std::string> errors(n);
  std::atomic<int> ready{0};
  const std::function<void()> together = [&] {
    ready.fetch_add(1);
    while (ready.load() < n) std::this_thread::yield();
  };
  std::vector<std::thread> th;
  for (int t = 0; t < n; ++t)
    th.emplace_back([&, t] {
      try {
        body(t, together);
      } catch (const std::exception& e) {
        errors[t] = e.what();
      }
    });
  for (auto& x : th) x.join();
  return errors;
}

}  // namespace

TEST_CASE("determinism: bit-identical outputs across runs and across two Model instances") {
  Model a(options());
  const Outputs r1 = a.run(pairs()[0].left, pairs()[0].right, all_outputs());
  const Outputs r2 = a.run(pairs()[0].left, pairs()[0].right, all_outputs());
  CHECK(same_outputs(r1, r2));
  // another size in between re-plans the workspace; coming back must give the same bits
  a.run(pairs()[1].left, pairs()[1].right);
  const Outputs r3 = a.run(pairs()[0].left, pairs()[0].right, all_outputs());
  CHECK(same_outputs(r1, r3));
  Model b(options());
  const Outputs r4 = b.run(pairs()[0].left, pairs()[0].right, all_outputs());
  CHECK(same_outputs(r1, r4));
  CHECK(r1.disparity.size() == 64u * 64u);
  CHECK(r1.probability.size() == size_t(kMaxdisp) * 64u * 64u);
}

TEST_CASE("two threads, each with its own Model on the same device, give the same bits as one thread") {
  // References from this thread.
  std::vector<Outputs> ref;
  {
    Model m(options());
    for (const auto& p : pairs()) ref.push_back(m.run(p.left, p.right, all_outputs()));
  }
  constexpr int kThreads = 2, kRounds = 2;
  std::vector<std::vector<Outputs>> got(kThreads);
  const auto errors = on_threads(kThreads, [&](int t, const std::function<void()>& together) {
    Model m(options());  // constructed concurrently too
    together();          // overlap the runs
    for (int r = 0; r < kRounds; ++r)
      for (size_t i = 0; i < pairs().size(); ++i) {
        // the threads walk the pairs in opposite orders, so different sizes run at once
        const size_t k = t % 2 ? pairs().size() - 1 - i : i;
        got[t].push_back(m.run(pairs()[k].left, pairs()[k].right, all_outputs()));
      }
  });
  for (int t = 0; t < kThreads; ++t) {
    INFO("thread " << t << ": " << errors[t]);
    REQUIRE(errors[t].empty());
    REQUIRE(got[t].size() == size_t(kRounds) * pairs().size());
    for (size_t j = 0; j < got[t].size(); ++j) {
      const size_t i = j % pairs().size();
      const size_t k = t % 2 ? pairs().size() - 1 - i : i;
      INFO("run " << j << " (pair " << k << ")");
      CHECK(same_outputs(got[t][j], ref[k]));
    }
  }
}

TEST_CASE("list_devices from several threads at once") {
  const auto one = list_devices();
  std::vector<std::thread> th;
  std::atomic<int> bad{0};
  for (int t = 0; t < 4; ++t)
    th.emplace_back([&] {
      for (int i = 0; i < 5; ++i) {
        const auto d = list_devices();
        if (d.size() != one.size() || d.at(0).name != one.at(0).name) bad.fetch_add(1);
      }
    });
  for (auto& x : th) x.join();
  CHECK(bad.load() == 0);
}

TEST_CASE("Contexts compiling the same programs at once share the on-disk cache safely") {
  const dvt::TempDir tmp("dvanet_cache_threads");
  const fs::path dir = tmp.path;
  const int dev = dvt::ctx().info().index;
  rt::Settings settings = dvt::settings();
  settings.cache_dir = dir.string();
  constexpr int kThreads = 3;
  const char* opts[] = {"-DSCALE=11.0f", "-DSCALE=12.0f", "-DSCALE=13.0f"};
  const auto errors = on_threads(kThreads, [&](int, const std::function<void()>& together) {
    rt::Context c(dev, settings);
    c.add_programs(rt::test_program_sources());
    together();
    for (const char* o : opts) {
      cl_kernel k = c.kernel("runtime_test", "add_scaled", o);
      auto a = c.from_host(std::vector<float>(8, 1.0f), {8}, "a");
      auto b = c.from_host(std::vector<float>(8, 1.0f), {8}, "b");
      auto out = c.tensor({8}, "out");
      rt::set_args(k, "t", a, b, out, 8);
      c.launch(k, {8}, {}, "t");
      const float want = 1.0f + float(std::atof(o + 8));
      for (float v : c.to_host(out))
        if (v != want) throw std::runtime_error(std::string("wrong value with ") + o);
    }
  });
  for (int t = 0; t < kThreads; ++t) {
    INFO("thread " << t << ": " << errors[t]);
    CHECK(errors[t].empty());
  }
  // One valid entry per program, no temporaries: a new Context loads all three without compiling.
  int entries = 0, temps = 0;
  for (const auto& e : fs::directory_iterator(dir)) (e.path().filename().string().find(".tmp") != std::string::npos ? temps : entries)++;
  CHECK(entries == 3);
  CHECK(temps == 0);
  {
    rt::Context c(dev, settings);
    c.add_programs(rt::test_program_sources());
    for (const char* o : opts) c.kernel("runtime_test", "add_scaled", o);
    CHECK(c.programs_compiled() == 0);
  }
}
