// Device profiles (src/runtime/device_profiles.hpp) and the program dump (program_dump.cpp):
//  * every built-in profile is a sane record; an unknown name is refused naming the known ones;
//  * a Context with a profile plans as that device (GPU type, its local-memory kind) with every
//    size capped by the real device's, and its launchers choose the GPU kernels: a 3x3x3 conv3d
//    takes the interleaved mapping instead of PoCL's row mapping, with results equal to the CPU
//    reference within the conv3d bars;
//  * DVANET_DUMP_PROGRAMS writes each program as the exact source its driver got and plan.json
//    naming the options, kernels, layers and work-groups; nothing is left half-written;
//  * the chunked Winograd kernel asks for sub-group size 16 under the Intel GPU profile only.
#include <doctest/doctest.h>

#include <algorithm>
#include <array>
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <unistd.h>

#include "dvanet/dvanet.hpp"
#include "ops/ops.hpp"
#include "reference_ops.hpp"
#include "runtime/device_profiles.hpp"
#include "runtime/embedded.hpp"
#include "test_util.hpp"

namespace rt = dvanet::rt;
namespace ops = dvanet::ops;
namespace fs = std::filesystem;

TEST_CASE("device profiles: every built-in record is complete and an unknown name is refused") {
  const auto& all = rt::device_profiles();
  std::set<std::string> names;
  for (const auto& p : all) {
    INFO(p.name);
    CHECK(names.insert(p.name).second);  // unique
    CHECK(p.local_mem >= 16 * 1024);
    CHECK(p.max_work_group >= 64);
    CHECK(p.max_work_item[0] >= 64);
    CHECK(p.preferred_multiple >= 1);
    CHECK(p.compute_units >= 1);
    CHECK(p.max_alloc <= p.global_mem);
    CHECK(p.max_alloc >= (uint64_t(1) << 30));
    CHECK(&rt::find_device_profile(p.name, "x") == &p);
  }
  for (const char* want : {"nvidia-h100", "nvidia-rtx4090", "amd-mi250", "amd-rx7900", "intel-arc-a770",
                           "arm-mali-g710", "pocl-cpu"})
    CHECK(names.count(want) == 1);
  const std::string e = dvt::error_of([] { rt::find_device_profile("nvidia-h1000", "DVANET_DEVICE_PROFILE"); });
  CHECK(e.find("DVANET_DEVICE_PROFILE='nvidia-h1000': unknown device profile (known: nvidia-h100,") == 0);
  CHECK(e.find("arm-mali-g710") != std::string::npos);
}

TEST_CASE("device profiles: a Context plans as the profile's device, capped by the real one") {
  const auto real = dvt::make_context()->limits();
  for (const auto& p : rt::device_profiles()) {
    INFO(p.name);
    auto s = dvt::settings();
    s.device_profile = p.name;
    auto c = dvt::make_context(s);
    const auto& l = c->limits();
    CHECK(l.profile == p.name);
    CHECK(l.is_cpu == p.is_cpu);
    CHECK(l.intel_cpu == p.intel_cpu);
    CHECK(l.local_mem_dedicated == p.local_mem_dedicated);
    CHECK(l.sub_group == p.sub_group);
    CHECK(l.local_mem == std::min<uint64_t>(real.local_mem, p.local_mem));
    CHECK(l.max_work_group == std::min(real.max_work_group, p.max_work_group));
    CHECK(l.global_mem == std::min(real.global_mem, p.global_mem));
    CHECK(l.max_alloc <= std::min(real.max_alloc, p.max_alloc));
    CHECK(l.compute_units == std::min<cl_uint>(real.compute_units, p.compute_units));
    REQUIRE(l.max_work_item_sizes.size() == real.max_work_item_sizes.size());
    for (size_t i = 0; i < l.max_work_item_sizes.size() && i < 3; ++i)
      CHECK(l.max_work_item_sizes[i] == std::min(real.max_work_item_sizes[i], p.max_work_item[i]));
  }
  // The environment variable reaches the settings.
  setenv("DVANET_DEVICE_PROFILE", "amd-mi250", 1);
  CHECK(dvt::settings().device_profile == "amd-mi250");
  setenv("DVANET_DEVICE_PROFILE", "gpu", 1);
  CHECK(dvt::error_of([] { dvt::settings(); }).find("DVANET_DEVICE_PROFILE='gpu': unknown device profile") == 0);
  unsetenv("DVANET_DEVICE_PROFILE");
  CHECK(dvt::settings().device_profile.empty());
}

namespace {
// One 3x3x3 stride-1 conv3d (cin -> cout channels, an odd volume) on a context with `s`, checked
// against the CPU reference (test_conv3d's bars); the output and the launch description.
struct Conv3dRun {
  std::vector<float> out;
  std::string launch;
  unsigned sub_group = 0;  // the context's DeviceLimits::sub_group
};
Conv3dRun conv3d_run(const rt::Settings& s, int cin, int cout, ops::Act act, uint64_t seed) {
  auto c = dvt::make_context(s);
  const int D = 3, H = 5, W = 37;
  const auto in = dvt::randn(size_t(cin) * D * H * W, seed);
  const auto w = dvt::randn(size_t(cout) * cin * 27, seed + 1, 0.2f);
  const auto b = dvt::randn(size_t(cout), seed + 2, 0.5f);
  int Do, Ho, Wo;
  const auto ref = dvt::conv3d_ref(in, cin, D, H, W, w, b, cout, 3, 1, act, nullptr, Do, Ho, Wo);
  auto cw = ops::conv3d_weights(*c, w, b, cout, cin, 3, 1, "profile.conv3d");
  auto tin = c->from_host(in, {cin, D, H, W}, "in");
  auto tout = c->tensor({cout, Do, Ho, Wo}, "out");
  ops::conv3d(*c, tin, tout, cw, act, nullptr);
  Conv3dRun r{c->to_host(tout), c->last_launch(), c->limits().sub_group};
  DVT_CHECK_CLOSE(r.out, ref, 2e-5, 1e-4);
  return r;  // the Context writes its program dump (Settings::dump_programs) as it goes
}
std::string conv3d_on(const rt::Settings& s) { return conv3d_run(s, 16, 24, ops::Act::LeakyReLU, 7).launch; }
}  // namespace

TEST_CASE("device profiles: a GPU profile's plan runs the GPU kernels on this device, with the same results") {
  auto s = dvt::settings();
  s.ops.conv3d_path = rt::Conv3dPath::Direct;
  const std::string own = conv3d_on(s);
  s.device_profile = "nvidia-h100";
  const std::string gpu = conv3d_on(s);
  INFO("own: " << own << " | nvidia-h100: " << gpu);
  CHECK(gpu.find("interleaved") != std::string::npos);  // GPUs: the interleaved mapping
  if (dvt::make_context()->limits().is_cpu) CHECK(own.find("interleaved") == std::string::npos);
}

// The chunked Winograd kernel (32 -> 32 channels: its whole-block form needs 64 KB of local memory)
// under the NVIDIA and Intel GPU profiles: Intel's plan asks for sub-group size 16 (-DREQD_SG=16:
// IGC's own choice, SIMD8, is half as wide; tools/gpu/compile_matrix.py), NVIDIA's does not; the
// attribute changes nothing in the arithmetic, so both give the same bits, within the conv3d bars.
TEST_CASE("device profiles: the chunked Winograd kernel asks Intel GPUs for sub-group 16, with the same bits") {
  std::map<std::string, std::vector<float>> got;
  for (const char* prof : {"nvidia-h100", "intel-arc-a770"}) {
    INFO(prof);
    const bool intel = std::string(prof) == "intel-arc-a770";
    const fs::path dir = fs::temp_directory_path() / ("dvanet_sg_" + std::to_string(::getpid()) + "_" + prof);
    fs::remove_all(dir);
    auto s = dvt::settings();
    s.device_profile = prof;
    s.dump_programs = dir.string();
    s.ops.conv3d_path = rt::Conv3dPath::Winograd;
    const Conv3dRun r = conv3d_run(s, 32, 32, ops::Act::ReLU, 17);
    CHECK(r.sub_group == (intel ? 16u : 0u));
    CHECK(r.launch.find("winograd F(2) chunked") != std::string::npos);
    got[prof] = r.out;
    const std::string plan = dvt::slurp((dir / "plan.json").string());
    CHECK(plan.find("conv3d_wino_chunked") != std::string::npos);
    CHECK((plan.find("-DREQD_SG=16") != std::string::npos) == intel);
    fs::remove_all(dir);
  }
  CHECK(got["nvidia-h100"] == got["intel-arc-a770"]);
}

// The attention block under a GPU profile: its windows take the local-memory, one-key-at-a-time form
// (cl/attention.cl USE_LOCAL=1) on this device, held to test_kernels_small's attention bars; head
// dim 8 (the network's) masked and head dim 2 unmasked over two windows.
TEST_CASE("device profiles: the attention block's GPU form equals the CPU reference") {
  auto s = dvt::settings();
  s.device_profile = "amd-rx7900";
  const fs::path dump = fs::temp_directory_path() / ("dvanet_profile_attn_" + std::to_string(getpid()));
  s.dump_programs = dump.string();  // records the programs' options (kernel_uses)
  auto c = dvt::make_context(s);
  for (const std::array<int, 4> cs : {std::array<int, 4>{128, 4, 3, 2}, std::array<int, 4>{32, 4, 4, 6}}) {
    const int Cc = cs[0], D = cs[1], H = cs[2], W = cs[3];
    const auto x = dvt::randn(size_t(Cc) * D * H * W, 61 + W);
    const auto qw = dvt::randn(size_t(3) * Cc * Cc, 62, 0.12f), qb = dvt::randn(size_t(3) * Cc, 63, 0.3f);
    const auto fw = dvt::randn(size_t(Cc) * Cc, 64, 0.09f), fb = dvt::randn(size_t(Cc), 65, 0.2f);
    const auto aw = ops::attention_weights(*c, qw, qb, fw, fb, Cc, "att");
    auto tin = c->from_host(x, {Cc, D, H, W}, "in");
    auto tout = c->tensor({Cc, D, H, W}, "out");
    ops::attention_block(*c, tin, tout, aw);
    INFO("attention C " << Cc << " " << D << "x" << H << "x" << W);
    DVT_CHECK_CLOSE(c->to_host(tout), dvt::attention_ref(x, Cc, D, H, W, qw, qb, fw, fb), 2e-5, 1e-4);
  }
  int attention_programs = 0;
  for (const auto& kv : c->kernel_uses()) {
    if (kv.second.program != "attention") continue;
    ++attention_programs;
    CHECK(kv.second.options.find("-DUSE_LOCAL=1") != std::string::npos);
  }
  CHECK(attention_programs == 2);  // head dims 8 and 2
  c.reset();
  fs::remove_all(dump);
}

TEST_CASE("program dump: every program as its driver got it, and plan.json naming options, kernels, layers") {
  const fs::path dir = fs::temp_directory_path() / ("dvanet_dump_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  auto s = dvt::settings();
  s.device_profile = "amd-rx7900";
  s.dump_programs = (dir / "sub").string();  // created on demand
  s.ops.conv3d_path = rt::Conv3dPath::Direct;
  conv3d_on(s);  // the Context writes the dump when it is destroyed
  const auto files = dvt::files_in(dir / "sub");
  REQUIRE(std::count(files.begin(), files.end(), "plan.json") == 1);
  const std::string plan = dvt::slurp((dir / "sub" / "plan.json").string());
  INFO(plan);
  CHECK(plan.find("\"profile\": \"amd-rx7900\"") != std::string::npos);
  CHECK(plan.find("\"max_work_group\": ") != std::string::npos);
  CHECK(plan.find("\"layers\": [\"profile.conv3d\"]") != std::string::npos);
  CHECK(plan.find("\"name\": \"conv3d\"") != std::string::npos);
  CHECK(plan.find("conv3d_interleaved") != std::string::npos);
  CHECK(plan.find("\"local_sizes\": [\"") != std::string::npos);
  int cl_files = 0;
  for (const auto& f : files) {
    CHECK(f.find(".tmp") == std::string::npos);  // nothing half-written
    if (f.size() < 3 || f.substr(f.size() - 3) != ".cl") continue;
    ++cl_files;
    CHECK(plan.find("\"file\": \"" + f + "\"") != std::string::npos);
    const std::string program = f.substr(0, f.rfind('-'));
    const auto it = rt::embedded_sources().find(program);
    REQUIRE(it != rt::embedded_sources().end());
    CHECK(dvt::slurp((dir / "sub" / f).string()) == it->second);
  }
  CHECK(cl_files >= 1);
  // A folder that cannot be made: a clear error from write_program_dump (the destructor warns).
  dvt::write_file((dir / "file").string(), "x");
  auto s2 = dvt::settings();
  s2.dump_programs = (dir / "file" / "sub").string();
  auto c = dvt::make_context(s2);
  std::string what;
  try {
    c->write_program_dump();
  } catch (const dvanet::DeviceError& e) {
    what = e.what();
  }
  CHECK(what.find("program dump: cannot create the folder") != std::string::npos);
  c.reset();  // its destructor only warns
  fs::remove_all(dir);
}

// The intel-gpu device class (src/runtime/device_class.cpp): the Intel GPU profile plans the register
// tiles that IGC compiles at SIMD16 for DG2 (tools/gpu/compile_matrix.py fails on a hot kernel at
// SIMD8): the direct conv3d 8 channels x 2 positions, deconv3d 4 x 4, the dense conv2d 1 pixel per
// work-item; NVIDIA's profile keeps the GPU record's 8 x 4, 8 x 4 and 4. Plans of the profiles alone
// (no device), each kernel's options read from every launch of it.
TEST_CASE("device profiles: the Intel GPU profile plans its SIMD16 register tiles, the NVIDIA one the GPU record's") {
  dvanet::ModelOptions o;
  o.weights = dvt::data_path("e2e/official/weights.ckpt");
  o.maxdisp = 192;
  for (const char* prof : {"intel-arc-a770", "nvidia-h100"}) {
    INFO(prof);
    const bool intel = std::string(prof) == "intel-arc-a770";
    const dvanet::RunPlan p = dvanet::Model::plan(o, 256, 128, {}, {prof, ""});
    CHECK(p.device_class == (intel ? "intel-gpu" : "gpu"));
    std::map<std::string, std::set<std::string>> opts;  // kernel -> its distinct options
    for (const auto& l : p.launches) opts[l.program + "/" + l.kernel].insert(l.options);
    const std::map<std::string, std::string> want = {
        {"conv3d_interleaved/conv3d", intel ? "-DCOB=8 -DXB=2 " : "-DCOB=8 -DXB=4 "},
        {"deconv3d/deconv3d", intel ? "-DCOB=4 -DXB=4" : "-DCOB=8 -DXB=4"},
        {"conv2d_dense/conv2d_dense", intel ? "-DXV=1 " : "-DXV=4 "}};
    for (const auto& [kernel, part] : want) {
      INFO(kernel << " must carry '" << part << "'");
      REQUIRE(opts.count(kernel));
      for (const auto& x : opts[kernel]) {
        INFO(x);
        CHECK(x.find(part) != std::string::npos);
      }
    }
  }
}
