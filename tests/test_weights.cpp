// Tests of the weights readers/writers: the official DVANet checkpoint, a small real torch.save file,
// safetensors round trips, and hostile inputs (generated here) with the expected error messages.
#include <doctest/doctest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <functional>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "dvanet/errors.hpp"
#include "dvanet/weights.hpp"
#include "weights/pickle_reader.hpp"
#include "weights/weights_internal.hpp"
#include "weights/zip_reader.hpp"
#include "test_util.hpp"

using dvanet::DType;
using dvanet::HostTensor;
using dvanet::WeightMap;
using dvanet::WeightsError;
using Bytes = std::vector<uint8_t>;

namespace {

// ---------------------------------------------------------------- helpers

const std::string kData = DVANET_TEST_DATA_DIR;

std::string official_ckpt() {
  const std::string p = kData + "/e2e/official/weights.ckpt";
  std::ifstream f(p);
  if (!f) FAIL("missing " << p << " (the official DVANet checkpoint; copy it from /work/shared/official_fixture/"
                                "weights.ckpt or check out tests/data)");
  return p;
}

using dvt::TempDir;
using dvt::write_bytes;

Bytes read_file(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  REQUIRE(f.good());
  return Bytes((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
}

Bytes from_hex(const char* h) {
  Bytes b;
  auto nib = [](char c) { return c <= '9' ? c - '0' : c - 'a' + 10; };
  for (; h[0] && h[1]; h += 2) b.push_back(uint8_t(nib(h[0]) << 4 | nib(h[1])));
  return b;
}

// Runs f, expects a WeightsError whose message holds every one of `parts`.
void expect_error(const std::function<void()>& f, const std::vector<std::string>& parts) {
  std::string msg;
  bool threw = false;
  try {
    f();
  } catch (const WeightsError& e) {
    threw = true;
    msg = e.what();
  } catch (const std::exception& e) {
    FAIL("expected a WeightsError, got another exception: " << e.what());
  }
  INFO("message: " << msg);
  REQUIRE_MESSAGE(threw, "no WeightsError; expected one mentioning '" << parts.at(0) << "'");
  for (const auto& p : parts) CHECK_MESSAGE(msg.find(p) != std::string::npos, "missing '" << p << "'");
  CHECK(msg.find('\n') == std::string::npos);
}

WeightMap ckpt(const Bytes& b) { return dvanet::load_checkpoint_from_memory(b, "mem.ckpt"); }
WeightMap st(const Bytes& b) { return dvanet::load_safetensors_from_memory(b, "mem.safetensors"); }
void expect_ckpt_error(const Bytes& b, std::vector<std::string> parts) {
  parts.push_back("mem.ckpt");
  expect_error([&] { ckpt(b); }, parts);
}
void expect_st_error(const Bytes& b, std::vector<std::string> parts) {
  parts.push_back("mem.safetensors");
  expect_error([&] { st(b); }, parts);
}

void put16(Bytes& b, uint32_t v) {
  b.push_back(uint8_t(v));
  b.push_back(uint8_t(v >> 8));
}
void put32(Bytes& b, uint32_t v) {
  put16(b, v & 0xffffu);
  put16(b, v >> 16);
}
void put64(Bytes& b, uint64_t v) {
  put32(b, uint32_t(v));
  put32(b, uint32_t(v >> 32));
}
void set16(Bytes& b, size_t at, uint32_t v) {
  b.at(at) = uint8_t(v);
  b.at(at + 1) = uint8_t(v >> 8);
}
void set32(Bytes& b, size_t at, uint32_t v) {
  set16(b, at, v & 0xffffu);
  set16(b, at + 2, v >> 16);
}
void set64(Bytes& b, size_t at, uint64_t v) {
  set32(b, at, uint32_t(v));
  set32(b, at + 4, uint32_t(v >> 32));
}
uint32_t get32(const Bytes& b, size_t at) {
  return uint32_t(b.at(at)) | uint32_t(b.at(at + 1)) << 8 | uint32_t(b.at(at + 2)) << 16 | uint32_t(b.at(at + 3)) << 24;
}
void append(Bytes& b, const std::string& s) { b.insert(b.end(), s.begin(), s.end()); }
void append(Bytes& b, const Bytes& s) { b.insert(b.end(), s.begin(), s.end()); }

// Bitwise CRC-32, independent of the library's table-driven one.
uint32_t slow_crc32(const Bytes& d) {
  uint32_t c = 0xffffffffu;
  for (uint8_t x : d) {
    c ^= x;
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xedb88320u & (0u - (c & 1u)));
  }
  return ~c;
}

Bytes f32_bytes(const std::vector<float>& v) {
  Bytes b;
  for (float f : v) {
    uint32_t u;
    std::memcpy(&u, &f, 4);
    put32(b, u);
  }
  return b;
}
Bytes i64_bytes(const std::vector<int64_t>& v) {
  Bytes b;
  for (int64_t x : v) put64(b, uint64_t(x));
  return b;
}

// ---------------------------------------------------------------- a zip writer shaped like torch.save's

struct ZipFile {
  std::string name;
  Bytes data;
  uint16_t method = 0;
};
struct ZipOptions {
  bool zip64 = true;       // ZIP64 end records (torch always writes them)
  bool descriptor = true;  // flag bit 3: zero CRC/sizes in the local header + data descriptor (torch)
  bool zip64_extra = false;  // central sizes as 0xffffffff + ZIP64 extra field
};
struct Zip {
  Bytes bytes;
  std::vector<size_t> local, central;  // header offsets
  std::vector<size_t> data;            // first data byte of each entry
  size_t cd = 0, eocd64 = 0, locator = 0, eocd = 0;
};

Zip build_zip(const std::vector<ZipFile>& files, const ZipOptions& o = {}) {
  Zip z;
  Bytes& b = z.bytes;
  const uint16_t flags = o.descriptor ? 0x0808 : 0x0800;
  for (const auto& f : files) {
    z.local.push_back(b.size());
    const uint32_t crc = slow_crc32(f.data);
    put32(b, 0x04034b50);
    put16(b, 0);
    put16(b, flags);
    put16(b, f.method);
    put32(b, 0);  // time, date
    put32(b, o.descriptor ? 0 : crc);
    put32(b, o.descriptor ? 0 : uint32_t(f.data.size()));
    put32(b, o.descriptor ? 0 : uint32_t(f.data.size()));
    put16(b, uint32_t(f.name.size()));
    // torch pads the local extra field ("FB" block) so that data starts on a 64-byte boundary
    const size_t base = b.size() + 2 + f.name.size();
    size_t pad = (64 - (base + 4) % 64) % 64;
    put16(b, uint32_t(4 + pad));
    append(b, f.name);
    append(b, "FB");
    put16(b, uint32_t(pad));
    b.insert(b.end(), pad, 'Z');
    z.data.push_back(b.size());
    append(b, f.data);
    if (o.descriptor) {
      put32(b, 0x08074b50);
      put32(b, crc);
      put32(b, uint32_t(f.data.size()));
      put32(b, uint32_t(f.data.size()));
    }
  }
  z.cd = b.size();
  for (size_t i = 0; i < files.size(); ++i) {
    const auto& f = files[i];
    z.central.push_back(b.size());
    put32(b, 0x02014b50);
    put16(b, 0);
    put16(b, 0);
    put16(b, flags);
    put16(b, f.method);
    put32(b, 0);
    put32(b, slow_crc32(f.data));
    put32(b, o.zip64_extra ? 0xffffffffu : uint32_t(f.data.size()));
    put32(b, o.zip64_extra ? 0xffffffffu : uint32_t(f.data.size()));
    put16(b, uint32_t(f.name.size()));
    put16(b, o.zip64_extra ? 4 + 24 : 0);
    put16(b, 0);  // comment
    put16(b, 0);  // disk
    put16(b, 0);
    put32(b, 0);
    put32(b, o.zip64_extra ? 0xffffffffu : uint32_t(z.local[i]));
    append(b, f.name);
    if (o.zip64_extra) {
      put16(b, 1);
      put16(b, 24);
      put64(b, f.data.size());
      put64(b, f.data.size());
      put64(b, z.local[i]);
    }
  }
  const size_t cd_size = b.size() - z.cd;
  if (o.zip64) {
    z.eocd64 = b.size();
    put32(b, 0x06064b50);
    put64(b, 44);
    put16(b, 0x1e);
    put16(b, 0x2d);
    put32(b, 0);
    put32(b, 0);
    put64(b, files.size());
    put64(b, files.size());
    put64(b, cd_size);
    put64(b, z.cd);
    z.locator = b.size();
    put32(b, 0x07064b50);
    put32(b, 0);
    put64(b, z.eocd64);
    put32(b, 1);
  }
  z.eocd = b.size();
  put32(b, 0x06054b50);
  put16(b, 0);
  put16(b, 0);
  put16(b, uint32_t(files.size()));
  put16(b, uint32_t(files.size()));
  put32(b, uint32_t(cd_size));
  put32(b, uint32_t(z.cd));
  put16(b, 0);
  return z;
}

// ---------------------------------------------------------------- a pickle writer shaped like torch.save's

struct Pickle {
  Bytes b;
  uint32_t memo = 0;
  Pickle& op(uint8_t c) {
    b.push_back(c);
    return *this;
  }
  Pickle& proto(int v = 2) { return op(0x80).op(uint8_t(v)); }
  Pickle& global(const std::string& mod, const std::string& name) {
    op('c');
    append(b, mod + "\n" + name + "\n");
    return *this;
  }
  Pickle& str(const std::string& s) {
    op('X');
    put32(b, uint32_t(s.size()));
    append(b, s);
    return *this;
  }
  Pickle& put() {  // BINPUT / LONG_BINPUT of the next memo slot
    if (memo < 256) {
      op('q').op(uint8_t(memo));
    } else {
      op('r');
      put32(b, memo);
    }
    ++memo;
    return *this;
  }
  Pickle& get(uint32_t i) {
    if (i < 256) return op('h').op(uint8_t(i));
    op('j');
    put32(b, i);
    return *this;
  }
  Pickle& integer(int64_t v) {
    if (v >= 0 && v < 256) return op('K').op(uint8_t(v));
    if (v >= 0 && v < 65536) {
      op('M');
      put16(b, uint32_t(v));
      return *this;
    }
    if (v >= INT32_MIN && v <= INT32_MAX) {
      op('J');
      put32(b, uint32_t(int32_t(v)));
      return *this;
    }
    op(0x8a).op(8);
    put64(b, uint64_t(v));
    return *this;
  }
  Pickle& mark() { return op('('); }
  Pickle& tuple() { return op('t'); }
  Pickle& reduce() { return op('R'); }
  Pickle& stop() { return op('.'); }
};

struct TSpec {
  std::string name;
  std::string storage = "FloatStorage";
  std::string key;
  int64_t numel = 0;
  int64_t offset = 0;
  std::vector<int64_t> size, stride;
};

// The opcode stream torch.save(state_dict) writes with pickle protocol 2.
Bytes torch_pickle(const std::vector<TSpec>& ts, bool metadata = true) {
  Pickle p;
  p.proto(2).global("collections", "OrderedDict").put();  // memo 0
  p.op(')').reduce().put().mark();
  for (const auto& t : ts) {
    p.str(t.name).put().global("torch._utils", "_rebuild_tensor_v2").put();
    p.mark().mark().str("storage").put().global("torch", t.storage).put().str(t.key).put().str("cuda:0").put();
    p.integer(t.numel).tuple().put().op('Q');
    p.integer(t.offset).mark();
    for (int64_t s : t.size) p.integer(s);
    p.tuple().put().mark();
    for (int64_t s : t.stride) p.integer(s);
    p.tuple().put().op(0x89).get(0).op(')').reduce().put().tuple().put().reduce().put();
  }
  p.op('u');
  if (metadata) {
    p.op('}').put().str("_metadata").put().get(0).op(')').reduce().put();
    p.mark().str("").put().op('}').put().str("version").put().integer(1).op('s').op('u').op('s').op('b');
  }
  p.stop();
  return p.b;
}

Bytes make_ckpt(const Bytes& pkl, const std::vector<std::pair<std::string, Bytes>>& storages,
                const ZipOptions& o = {}, const std::string& root = "archive") {
  std::vector<ZipFile> files;
  files.push_back({root + "/data.pkl", pkl});
  for (const auto& [k, d] : storages) files.push_back({root + "/data/" + k, d});
  files.push_back({root + "/version", Bytes{'3', '\n'}});
  return build_zip(files, o).bytes;
}

// A small valid checkpoint: conv.weight 2x3 (f32), conv.bias 2 (f32), bn.num_batches_tracked (int64 scalar).
std::vector<TSpec> small_specs() {
  return {{"conv.weight", "FloatStorage", "0", 6, 0, {2, 3}, {3, 1}},
          {"conv.bias", "FloatStorage", "1", 2, 0, {2}, {1}},
          {"bn.num_batches_tracked", "LongStorage", "2", 1, 0, {}, {}}};
}
std::vector<std::pair<std::string, Bytes>> small_storages() {
  return {{"0", f32_bytes({1, 2, 3, 4, 5, 6})}, {"1", f32_bytes({0.5f, -0.25f})}, {"2", i64_bytes({42})}};
}
Bytes small_ckpt(const ZipOptions& o = {}) { return make_ckpt(torch_pickle(small_specs()), small_storages(), o); }

// Checkpoint with one tensor described by `t` over storage bytes `data`.
Bytes one_tensor_ckpt(const TSpec& t, const Bytes& data) { return make_ckpt(torch_pickle({t}), {{t.key, data}}); }

// Pickle that reduces a global: the classic `os.system('...')` payload.
Bytes global_payload(const std::string& mod, const std::string& name) {
  Pickle p;
  p.proto(2).global(mod, name).str("echo pwned").op(0x85).reduce().stop();
  return p.b;
}

// ---------------------------------------------------------------- safetensors writer (for hostile headers)

Bytes make_st(const std::string& header, const Bytes& data, bool pad = true) {
  std::string h = header;
  if (pad)
    while ((8 + h.size()) % 8) h += ' ';
  Bytes b;
  put64(b, h.size());
  append(b, h);
  append(b, data);
  return b;
}

std::vector<std::pair<std::string, std::string>> read_tsv(const std::string& path) {
  std::ifstream f(path);
  REQUIRE_MESSAGE(f.good(), "missing " << path);
  std::vector<std::pair<std::string, std::string>> rows;
  std::string line;
  std::getline(f, line);  // header
  while (std::getline(f, line)) {
    if (line.empty()) continue;
    std::istringstream s(line);
    std::string key, dtype, shape;
    std::getline(s, key, '\t');
    std::getline(s, dtype, '\t');
    std::getline(s, shape, '\t');
    rows.emplace_back(key, dtype + "|" + shape);
  }
  return rows;
}

dvanet::ShapeList tsv_shapes(const std::vector<std::pair<std::string, std::string>>& rows) {
  dvanet::ShapeList out;
  for (const auto& [key, ds] : rows) {
    const std::string shape = ds.substr(ds.find('|') + 1);
    std::vector<int64_t> dims;
    if (shape != "scalar") {
      std::istringstream s(shape);
      std::string d;
      while (std::getline(s, d, 'x')) dims.push_back(std::stoll(d));
    }
    out.emplace_back(key, dims);
  }
  return out;
}

}  // namespace

// ======================================================================== conversions

TEST_CASE("float16 conversion is exact both ways for every half value") {
  for (uint32_t h = 0; h < 65536; ++h) {
    const float f = dvanet::detail::f16_to_f32(uint16_t(h));
    if (std::isnan(f)) {
      CHECK(std::isnan(dvanet::detail::f16_to_f32(dvanet::detail::f32_to_f16(f))));
      continue;
    }
    REQUIRE_MESSAGE(dvanet::detail::f32_to_f16(f) == h, "half 0x" << std::hex << h);
  }
  CHECK(dvanet::detail::f16_to_f32(0x3c00) == 1.0f);
  CHECK(dvanet::detail::f16_to_f32(0x0001) == std::ldexp(1.0f, -24));  // smallest subnormal
  CHECK(dvanet::detail::f16_to_f32(0x7bff) == 65504.0f);
  // round to nearest even, overflow, underflow
  CHECK(dvanet::detail::f32_to_f16(1.0f + std::ldexp(1.0f, -11)) == 0x3c00);  // tie -> even
  CHECK(dvanet::detail::f32_to_f16(1.0f + 3 * std::ldexp(1.0f, -11)) == 0x3c02);
  CHECK(dvanet::detail::f32_to_f16(65520.0f) == 0x7c00);
  CHECK(dvanet::detail::f32_to_f16(65519.0f) == 0x7bff);
  CHECK(dvanet::detail::f32_to_f16(std::ldexp(1.0f, -25)) == 0x0000);
  CHECK(dvanet::detail::f32_to_f16(std::ldexp(1.5f, -25)) == 0x0001);
  CHECK(dvanet::detail::f32_to_f16(-0.0f) == 0x8000);
  CHECK(dvanet::detail::bf16_to_f32(0x3f80) == 1.0f);
}

TEST_CASE("crc32 matches the bitwise reference") {
  std::mt19937 g(1);
  for (size_t n : {0, 1, 7, 8, 9, 63, 1000}) {
    Bytes d(n);
    for (auto& x : d) x = uint8_t(g());
    CHECK(dvanet::detail::crc32(d.data(), d.size()) == slow_crc32(d));
  }
  const std::string s = "123456789";
  CHECK(dvanet::detail::crc32(reinterpret_cast<const uint8_t*>(s.data()), s.size()) == 0xcbf43926u);
}

// ======================================================================== the official checkpoint

TEST_CASE("official DVANet checkpoint: exactly the names, shapes and dtypes of the state dict") {
  const std::string path = official_ckpt();
  const auto t0 = std::chrono::steady_clock::now();
  const WeightMap w = dvanet::load_checkpoint(path);
  const double secs = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  MESSAGE("load_checkpoint(official, 20 MB): " << secs * 1000 << " ms");
  WARN_MESSAGE(secs < 0.2, "loading took " << secs << " s (target < 0.2 s in an optimized build)");

  const auto rows = read_tsv(kData + "/dvanet_state_dict.tsv");
  REQUIRE(rows.size() == 513);
  CHECK(w.size() == 513);
  CHECK_NOTHROW(dvanet::check_weight_names(w, tsv_shapes(rows), path));
  int64_t total = 0;
  for (const auto& [key, ds] : rows) {
    auto it = w.find(key);
    REQUIRE_MESSAGE(it != w.end(), key);
    const HostTensor& t = it->second;
    const bool is_int = ds.rfind("int64|", 0) == 0;
    CHECK_MESSAGE((t.source_dtype == (is_int ? DType::I64 : DType::F32)), key);
    CHECK(size_t(t.numel()) == (is_int ? t.i64.size() : t.f32.size()));
    CHECK((is_int ? t.f32.empty() : t.i64.empty()));
    total += t.numel();
  }
  CHECK(total == 5148375);  // sum of numel over the state dict, from torch

  // Values printed once by:
  //   /usr/bin/python3 -c "import torch; sd = torch.load('weights.ckpt', map_location='cpu');
  //     t = sd[KEY].flatten(); print([repr(float(x)) for x in t[:3].tolist() + [t[-1].item()]])"
  // (torch 1.13; each float32 prints exactly as its shortest double repr)
  auto f = [&](const std::string& k) -> const std::vector<float>& { return w.at(k).f32; };
  const auto& c0 = f("feature_extraction.first_conv.0.0.weight");
  REQUIRE(c0.size() == 32 * 3 * 9 * 9);
  CHECK(c0[0] == 0.05471249669790268f);
  CHECK(c0[1] == -0.03478119149804115f);
  CHECK(c0[2] == -0.05234062671661377f);
  CHECK(c0.back() == 0.023387009277939796f);
  const auto& rv = f("feature_extraction.first_conv.0.1.running_var");
  CHECK(rv[0] == 0.027182534337043762f);
  CHECK(rv.back() == 0.02469952404499054f);
  const auto& cl = f("classif0.6.weight");
  CHECK(w.at("classif0.6.weight").shape == std::vector<int64_t>{1, 32, 3, 3, 3});
  CHECK(cl[0] == 0.0372852087020874f);
  CHECK(cl[2] == -0.030888140201568604f);
  CHECK(cl.back() == 0.044385507702827454f);
  const auto& bias = f("feature_extraction.depth_l3.1.block.1.1.bias");
  CHECK(bias.size() == 192);
  CHECK(bias[0] == -0.11201371252536774f);
  CHECK(bias.back() == -0.20399780571460724f);
  const HostTensor& nbt = w.at("feature_extraction.first_conv.0.1.num_batches_tracked");
  CHECK(nbt.shape.empty());
  CHECK(nbt.i64 == std::vector<int64_t>{2});

  // load_weights picks the same reader and finds no NaN / Inf.
  const WeightMap w2 = dvanet::load_weights(path);
  CHECK(w2.size() == 513);
  CHECK(w2.at("classif0.6.weight").f32 == cl);
}

TEST_CASE("official checkpoint: safetensors round trip, f32 exact and f16 within half precision") {
  const std::string path = official_ckpt();
  const WeightMap w = dvanet::load_checkpoint(path);
  TempDir dir;
  const std::string p32 = dir / "w32.safetensors", p16 = dir / "w16.safetensors";
  dvanet::save_safetensors(p32, w);
  dvanet::save_safetensors(p16, w, /*fp16=*/true);
  CHECK(dir.entries().size() == 2);  // no temporary files left behind

  const Bytes raw = read_file(p32);
  const uint64_t hlen = dvanet::detail::rd64(raw.data());
  CHECK((8 + hlen) % 8 == 0);
  const std::string header(raw.begin() + 8, raw.begin() + 8 + std::ptrdiff_t(hlen));
  CHECK(header.rfind("{\"__metadata__\":{\"format\":\"pt\"}", 0) == 0);
  CHECK(header.find("\"classif0.6.weight\":{\"dtype\":\"F32\",\"shape\":[1,32,3,3,3],") != std::string::npos);
  CHECK(header.find("\"feature_extraction.first_conv.0.1.num_batches_tracked\":{\"dtype\":\"I64\",\"shape\":[],")
        != std::string::npos);
  // keys in sorted order
  size_t last = 0;
  for (const auto& kv : w) {
    const size_t at = header.find("\"" + kv.first + "\":{");
    REQUIRE(at != std::string::npos);
    CHECK(at > last);
    last = at;
  }
  CHECK(raw.size() == 8 + hlen + 4 * (5148375 - 75) + 8 * 75);

  const WeightMap r32 = dvanet::load_weights(p32);
  REQUIRE(r32.size() == w.size());
  for (const auto& [k, t] : w) {
    const HostTensor& u = r32.at(k);
    CHECK(u.shape == t.shape);
    CHECK(u.source_dtype == t.source_dtype);
    CHECK_MESSAGE(u.f32 == t.f32, k);
    CHECK(u.i64 == t.i64);
  }

  const WeightMap r16 = dvanet::load_safetensors(p16);
  REQUIRE(r16.size() == w.size());
  CHECK(read_file(p16).size() < raw.size() / 2 + 100000);
  for (const auto& [k, t] : w) {
    const HostTensor& u = r16.at(k);
    CHECK(u.shape == t.shape);
    CHECK(u.i64 == t.i64);
    if (t.source_dtype == DType::I64) {
      CHECK(u.source_dtype == DType::I64);
      continue;
    }
    CHECK(u.source_dtype == DType::F16);
    REQUIRE(u.f32.size() == t.f32.size());
    size_t bad = 0;
    for (size_t i = 0; i < t.f32.size(); ++i) {
      // round to nearest: |error| <= half an ulp = 2^-11 relative, or 2^-25 absolute for subnormals
      const double tol = std::max(std::fabs(double(t.f32[i])) * std::ldexp(1.0, -11), std::ldexp(1.0, -25));
      if (std::fabs(double(u.f32[i]) - double(t.f32[i])) > tol) ++bad;
    }
    CHECK_MESSAGE(bad == 0, k);
  }

  // Writing again gives the same bytes, over the existing file.
  dvanet::save_safetensors(p32, r32);
  CHECK(read_file(p32) == raw);
  CHECK(dir.entries().size() == 2);
}

TEST_CASE("official checkpoint: every truncation point is refused with a message") {
  const Bytes full = read_file(official_ckpt());
  const size_t n = full.size();
  for (size_t cut : {size_t(0), size_t(1), size_t(4), size_t(21), size_t(22), size_t(100), size_t(84000), n / 2,
                     n - 200, n - 98, n - 23, n - 22, n - 21, n - 1}) {
    CAPTURE(cut);
    const Bytes b(full.begin(), full.begin() + std::ptrdiff_t(cut));
    expect_error([&] { dvanet::load_checkpoint_from_memory(b, "cut.ckpt"); }, {"cut.ckpt"});
    expect_error([&] { dvanet::load_weights_from_memory(b, "cut.ckpt"); }, {"cut.ckpt"});
  }
  // A corrupted byte inside a storage is caught by the CRC.
  Bytes b = full;
  b[200000] ^= 0x40;
  expect_error([&] { dvanet::load_checkpoint_from_memory(b, "flip.ckpt"); }, {"flip.ckpt", "CRC-32", "corrupt"});
}

// ======================================================================== a real torch.save file

// torch 1.13 (Debian), made by:
//   sd = OrderedDict(); sd['half'] = torch.arange(6, dtype=torch.float16).reshape(2,3)*0.5-1
//   sd['bf16_t'] = (torch.arange(6, dtype=torch.bfloat16).reshape(2,3)*0.25).t()
//   base = torch.arange(12.).reshape(3,4); sd['base'] = base; sd['view'] = base[1:,1:3]
//   sd['steps'] = torch.tensor(7); sd['longs'] = torch.tensor([-1, 2**40]); sd['empty'] = torch.zeros(0,3)
//   sd['expanded'] = torch.tensor([1.5,-2.]).expand(3,2); torch.save(sd, 't.ckpt')
const char* const kTorchCkpt =
    "504b0304000008080000000000000000000000000000000000000a001800742f646174612e706b6c464214005a5a5a5a5a5a"
    "5a5a5a5a5a5a5a5a5a5a5a5a5a5a800263636f6c6c656374696f6e730a4f726465726564446963740a710029527101285804"
    "00000068616c66710263746f7263682e5f7574696c730a5f72656275696c645f74656e736f725f76320a7103282858070000"
    "0073746f72616765710463746f7263680a48616c6653746f726167650a71055801000000307106580300000063707571074b"
    "06747108514b004b024b038671094b034b0186710a8968002952710b74710c52710d5806000000626631365f74710e680328"
    "28680463746f7263680a42466c6f6174313653746f726167650a710f580100000031711068074b06747111514b004b034b02"
    "8671124b014b0386711389680029527114747115527116580400000062617365711768032828680463746f7263680a466c6f"
    "617453746f726167650a7118580100000032711968074b0c74711a514b004b034b0486711b4b044b0186711c896800295271"
    "1d74711e52711f58040000007669657771206803282868046818681968074b0c747121514b054b024b028671224b044b0186"
    "71238968002952712474712552712658050000007374657073712768032828680463746f7263680a4c6f6e6753746f726167"
    "650a7128580100000033712968074b0174712a514b0029298968002952712b74712c52712d58050000006c6f6e6773712e68"
    "03282868046828580100000034712f68074b02747130514b004b028571314b01857132896800295271337471345271355805"
    "000000656d70747971366803282868046818580100000035713768074b00747138514b004b004b038671394b034b0186713a"
    "8968002952713b74713c52713d5808000000657870616e646564713e6803282868046818580100000036713f68074b027471"
    "40514b004b034b028671414b004b0186714289680029527143747144527145752e504b070838917aec9d0200009d02000050"
    "4b03040000080800000000000000000000000000000000000008002d00742f646174612f30464229005a5a5a5a5a5a5a5a5a"
    "5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a00bc00b800000038003c003e504b0708b6ba"
    "b9a00c0000000c000000504b03040000080800000000000000000000000000000000000008003e00742f646174612f314642"
    "3a005a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a"
    "5a5a5a5a5a5a5a5a5a5a0000803e003f403f803fa03f504b0708eca12ed30c0000000c000000504b03040000080800000000"
    "000000000000000000000000000008003e00742f646174612f3246423a005a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a"
    "5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a000000000000803f00000040"
    "00004040000080400000a0400000c0400000e04000000041000010410000204100003041504b0708787d663e300000003000"
    "0000504b03040000080800000000000000000000000000000000000008001a00742f646174612f33464216005a5a5a5a5a5a"
    "5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a0700000000000000504b070870d6e76f0800000008000000504b0304000008080000"
    "0000000000000000000000000000000008004200742f646174612f3446423e005a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a"
    "5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5affffffffffff"
    "ffff0000000000010000504b070858ac177a1000000010000000504b03040000000800000000000000000000000000000000"
    "000008003a00742f646174612f35464236005a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a"
    "5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a504b0304000008080000000000000000000000000000000000000800"
    "1a00742f646174612f36464216005a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a0000c03f000000c0504b07083a2c"
    "dfcc0800000008000000504b03040000080800000000000000000000000000000000000009004100742f76657273696f6e46"
    "423d005a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a5a"
    "5a5a5a5a5a5a5a5a5a5a5a5a5a5a330a504b0708d19e67550200000002000000504b01020000000008080000000000003891"
    "7aec9d0200009d0200000a0000000000000000000000000000000000742f646174612e706b6c504b01020000000008080000"
    "00000000b6bab9a00c0000000c0000000800000000000000000000000000ed020000742f646174612f30504b010200000000"
    "0808000000000000eca12ed30c0000000c00000008000000000000000000000000005c030000742f646174612f31504b0102"
    "000000000808000000000000787d663e30000000300000000800000000000000000000000000dc030000742f646174612f32"
    "504b010200000000080800000000000070d6e76f0800000008000000080000000000000000000000000080040000742f6461"
    "74612f33504b010200000000080800000000000058ac177a10000000100000000800000000000000000000000000d8040000"
    "742f646174612f34504b01020000000000080000000000000000000000000000000000000800000000000000000000000000"
    "60050000742f646174612f35504b01020000000008080000000000003a2cdfcc080000000800000008000000000000000000"
    "00000000c0050000742f646174612f36504b0102000000000808000000000000d19e67550200000002000000090000000000"
    "000000000000000018060000742f76657273696f6e504b06062c000000000000001e032d0000000000000000000900000000"
    "0000000900000000000000e9010000000000009206000000000000504b0607000000007b0800000000000001000000504b05"
    "060000000009000900e9010000920600000000";

TEST_CASE("real torch.save file: f16, bf16, strided views, shared storage, int64, empty") {
  const Bytes b = from_hex(kTorchCkpt);
  REQUIRE(b.size() == 2269);
  const WeightMap w = ckpt(b);
  REQUIRE(w.size() == 8);
  CHECK(w.at("half").source_dtype == DType::F16);
  CHECK(w.at("half").shape == std::vector<int64_t>{2, 3});
  CHECK(w.at("half").f32 == std::vector<float>{-1, -0.5f, 0, 0.5f, 1, 1.5f});
  CHECK(w.at("bf16_t").source_dtype == DType::BF16);
  CHECK(w.at("bf16_t").shape == std::vector<int64_t>{3, 2});
  CHECK(w.at("bf16_t").f32 == std::vector<float>{0, 0.75f, 0.25f, 1, 0.5f, 1.25f});  // transposed view, gathered
  CHECK(w.at("base").f32.size() == 12);
  CHECK(w.at("view").shape == std::vector<int64_t>{2, 2});
  CHECK(w.at("view").f32 == std::vector<float>{5, 6, 9, 10});  // offset 5, stride (4, 1) into base's storage
  CHECK(w.at("steps").source_dtype == DType::I64);
  CHECK(w.at("steps").shape.empty());
  CHECK(w.at("steps").i64 == std::vector<int64_t>{7});
  CHECK(w.at("longs").i64 == std::vector<int64_t>{-1, int64_t(1) << 40});
  CHECK(w.at("empty").shape == std::vector<int64_t>{0, 3});
  CHECK(w.at("empty").f32.empty());
  CHECK(w.at("expanded").f32 == std::vector<float>{1.5f, -2, 1.5f, -2, 1.5f, -2});  // stride 0
  CHECK(w.at("expanded").numel() == 6);

  // through safetensors and back
  const WeightMap r = st(dvanet::serialize_safetensors(w, false, "x"));
  CHECK(r.at("bf16_t").source_dtype == DType::F32);
  CHECK(r.at("bf16_t").f32 == w.at("bf16_t").f32);
  CHECK(r.at("empty").shape == std::vector<int64_t>{0, 3});
  CHECK(r.at("longs").i64 == w.at("longs").i64);
}

// ======================================================================== synthetic checkpoints

TEST_CASE("synthetic torch-like checkpoints load, with and without ZIP64 / data descriptors") {
  for (int variant = 0; variant < 4; ++variant) {
    ZipOptions o;
    o.zip64 = variant != 1;
    o.descriptor = variant != 2;
    o.zip64_extra = variant == 3;
    CAPTURE(variant);
    const WeightMap w = ckpt(small_ckpt(o));
    REQUIRE(w.size() == 3);
    CHECK(w.at("conv.weight").shape == std::vector<int64_t>{2, 3});
    CHECK(w.at("conv.weight").f32 == std::vector<float>{1, 2, 3, 4, 5, 6});
    CHECK(w.at("conv.bias").f32 == std::vector<float>{0.5f, -0.25f});
    CHECK(w.at("bn.num_batches_tracked").i64 == std::vector<int64_t>{42});
  }
  // no _metadata BUILD, any archive root name, byteorder entry, a _rebuild_parameter wrapper
  CHECK(ckpt(make_ckpt(torch_pickle(small_specs(), false), small_storages(), {}, "my model")).size() == 3);
  std::vector<ZipFile> files = {{"r/data.pkl", torch_pickle(small_specs())}, {"r/byteorder", Bytes{'l', 'i', 't', 't', 'l', 'e'}}};
  for (const auto& [k, d] : small_storages()) files.push_back({"r/data/" + k, d});
  CHECK(ckpt(build_zip(files).bytes).size() == 3);
  {
    // _rebuild_parameter(_rebuild_tensor_v2(storage, 0, (2,), (1,), False, OrderedDict()), True, OrderedDict())
    Pickle p;
    p.proto(2).op('}').str("w").global("torch._utils", "_rebuild_parameter");
    p.global("torch._utils", "_rebuild_tensor_v2");
    p.mark().mark().str("storage").global("torch", "HalfStorage").str("0").str("cpu").integer(2).tuple().op('Q');
    p.integer(0).integer(2).op(0x85).integer(1).op(0x85).op(0x89).op('}').tuple().reduce();
    p.op(0x88).op('}').op(0x87).reduce().op('s').stop();
    Bytes half;
    put16(half, 0x3c00);
    put16(half, 0xc000);
    const WeightMap w = ckpt(make_ckpt(p.b, {{"0", half}}));
    CHECK(w.at("w").f32 == std::vector<float>{1, -2});
    CHECK(w.at("w").source_dtype == DType::F16);
  }
  {
    // protocol 4 style: FRAME, SHORT_BINUNICODE, MEMOIZE, STACK_GLOBAL; a 7-argument _rebuild_tensor_v2 whose
    // metadata dict exercises LONG1, BININT, BINFLOAT, NEWTRUE, NONE, EMPTY_LIST, APPENDS, SETITEMS
    Pickle p;
    auto sstr = [&](const std::string& s) {
      p.op(0x8c).op(uint8_t(s.size()));
      append(p.b, s);
      p.op(0x94);
    };
    p.proto(4).op(0x95);
    put64(p.b, 0);
    sstr("collections");
    sstr("OrderedDict");
    p.op(0x93).op(0x94).op(')').reduce().op(0x94);
    sstr("x");
    sstr("torch._utils");
    sstr("_rebuild_tensor_v2");
    p.op(0x93).op(0x94).mark();
    p.mark();
    sstr("storage");
    sstr("torch");
    sstr("LongStorage");
    p.op(0x93).op(0x94);
    sstr("0");
    sstr("cpu");
    p.integer(1).tuple().op('Q').integer(0).op(')').op(')').op(0x89).op('}');
    p.op('}').mark();
    sstr("a");
    p.op(0x8a).op(0);  // LONG1 0
    sstr("b");
    p.op(0x8a).op(1).op(0xff);  // LONG1 -1
    sstr("c");
    p.op('J');
    put32(p.b, uint32_t(-5));
    sstr("d");
    p.op('G');
    for (uint8_t x : {0x3f, 0xf0, 0, 0, 0, 0, 0, 0}) p.op(x);  // BINFLOAT 1.0
    sstr("e");
    p.op(0x88);
    sstr("f");
    p.op('N');
    sstr("g");
    p.op(']').mark().integer(3).integer(4).op('e');
    p.op('u').tuple().reduce().op('s').stop();
    const WeightMap w = ckpt(make_ckpt(p.b, {{"0", i64_bytes({9})}}));
    CHECK(w.at("x").i64 == std::vector<int64_t>{9});
    CHECK(w.at("x").shape.empty());
  }
}

TEST_CASE("hostile zip structure is refused with specific messages") {
  const ZipOptions o;
  std::vector<ZipFile> files = {{"archive/data.pkl", torch_pickle(small_specs())}};
  for (const auto& [k, d] : small_storages()) files.push_back({"archive/data/" + k, d});
  const Zip z = build_zip(files, o);
  REQUIRE(ckpt(z.bytes).size() == 3);

  SUBCASE("not a zip / empty / garbage") {
    expect_ckpt_error(Bytes{}, {"too small for a zip archive"});
    expect_ckpt_error(Bytes(1000, 'x'), {"no end-of-central-directory record"});
    Bytes b = z.bytes;
    b.push_back(0);  // a byte after the EOCD: its comment length no longer matches
    expect_ckpt_error(b, {"no end-of-central-directory record"});
  }
  SUBCASE("central directory with a bad signature") {
    Bytes b = z.bytes;
    set32(b, z.central[1], 0x12345678);
    expect_ckpt_error(b, {"central directory entry #1", "bad signature 0x12345678"});
  }
  SUBCASE("central directory outside the file") {
    Bytes b = z.bytes;
    set64(b, z.eocd64 + 48, uint64_t(1) << 40);
    set32(b, z.eocd + 16, 0xffffffffu);
    expect_ckpt_error(b, {"central directory [1099511627776", "does not fit"});
    b = z.bytes;
    set64(b, z.eocd64 + 40, ~uint64_t(0) - 5);  // size: offset + size overflows
    set32(b, z.eocd + 12, 0xffffffffu);
    expect_ckpt_error(b, {"central directory", "does not fit"});
  }
  SUBCASE("EOCD and ZIP64 EOCD disagree") {
    Bytes b = z.bytes;
    set32(b, z.eocd + 12, get32(b, z.eocd + 12) + 1);
    expect_ckpt_error(b, {"disagree on the central directory size"});
  }
  SUBCASE("absurd entry count") {
    Bytes b = z.bytes;
    set64(b, z.eocd64 + 24, 1u << 30);
    set64(b, z.eocd64 + 32, 1u << 30);
    set16(b, z.eocd + 8, 0xffff);
    set16(b, z.eocd + 10, 0xffff);
    expect_ckpt_error(b, {"claims 1073741824 entries"});
  }
  SUBCASE("ZIP64 locator pointing outside / no ZIP64 record") {
    Bytes b = z.bytes;
    set64(b, z.locator + 8, uint64_t(1) << 50);
    expect_ckpt_error(b, {"ZIP64 locator", "outside the file"});
    b = z.bytes;
    set32(b, z.eocd64, 0);
    expect_ckpt_error(b, {"no ZIP64 end-of-central-directory record"});
    const Zip plain = build_zip(files, ZipOptions{false, true, false});
    b = plain.bytes;
    set32(b, plain.eocd + 16, 0xffffffffu);
    expect_ckpt_error(b, {"needs ZIP64 values but there is no ZIP64 locator"});
  }
  SUBCASE("compressed and encrypted entries") {
    std::vector<ZipFile> f2 = files;
    f2[2].method = 8;
    expect_ckpt_error(build_zip(f2).bytes, {"zip entry 'archive/data/1' is compressed (method 8, deflate)"});
    Bytes b = z.bytes;
    set16(b, z.central[0] + 8, 0x0809);
    expect_ckpt_error(b, {"zip entry 'archive/data.pkl' is encrypted"});
  }
  SUBCASE("absurd sizes") {
    Bytes b = z.bytes;
    set32(b, z.central[1] + 20, 0xfffffff0u);
    set32(b, z.central[1] + 24, 0xfffffff0u);
    expect_ckpt_error(b, {"zip entry 'archive/data/0': data", "runs past the entry data area"});
    b = z.bytes;
    set32(b, z.central[1] + 20, 7);  // compressed size != size for a stored entry
    expect_ckpt_error(b, {"compressed size 7 != size 24"});
    b = z.bytes;
    set32(b, z.central[1] + 42, 0x7fffffffu);  // local header offset
    expect_ckpt_error(b, {"local header of zip entry 'archive/data/0' at offset 2147483647", "outside"});
    b = z.bytes;
    set32(b, z.central[1] + 24, 0xffffffffu);
    set32(b, z.central[1] + 20, 0xffffffffu);
    expect_ckpt_error(b, {"0xffffffff sizes/offset but no ZIP64 extra field"});
  }
  SUBCASE("absurd names") {
    Bytes b = z.bytes;
    set16(b, z.central[0] + 28, 2000);
    expect_ckpt_error(b, {"central directory entry #0", "name of 2000 bytes (limit 1024)"});
    b = z.bytes;
    set16(b, z.central[3] + 28, 1000);
    expect_ckpt_error(b, {"central directory entry #3", "run past the end of the central directory"});
    b = z.bytes;
    set16(b, z.central[0] + 28, 0);
    expect_ckpt_error(b, {"empty name"});
    b = z.bytes;
    b[z.central[1] + 46 + 8] = 0;
    b[z.local[1] + 30 + 8] = 0;
    expect_ckpt_error(b, {"NUL byte"});
  }
  SUBCASE("duplicate names") {
    std::vector<ZipFile> f2 = files;
    f2.push_back(f2[1]);
    expect_ckpt_error(build_zip(f2).bytes, {"duplicate entry name 'archive/data/0'"});
  }
  SUBCASE("local header disagrees with the central directory") {
    Bytes b = z.bytes;
    b[z.local[2] + 30 + 13] = '7';  // local name archive/data/7
    expect_ckpt_error(b, {"local header of zip entry 'archive/data/1'", "name 'archive/data/7' differs"});
    b = z.bytes;
    set32(b, z.local[2], 0x04034b51);
    expect_ckpt_error(b, {"local header of zip entry 'archive/data/1'", "bad signature"});
    b = z.bytes;
    set16(b, z.local[2] + 8, 8);
    expect_ckpt_error(b, {"method/flags differ"});
    const Zip nd = build_zip(files, ZipOptions{true, false, false});
    b = nd.bytes;
    set32(b, nd.local[1] + 22, 25);
    expect_ckpt_error(b, {"local header of zip entry 'archive/data/0'", "CRC/sizes", "differ from the central directory"});
    b = nd.bytes;
    set32(b, nd.local[1] + 14, 1234);
    expect_ckpt_error(b, {"CRC/sizes"});
  }
  SUBCASE("overlapping entries") {
    Bytes b = z.bytes;
    // entry 1's data now runs into entry 2's local header
    set32(b, z.central[1] + 20, 24 + 40);
    set32(b, z.central[1] + 24, 24 + 40);
    expect_ckpt_error(b, {"entries 'archive/data/0' and 'archive/data/1' overlap"});
  }
  SUBCASE("malformed extra field") {
    Bytes b = z.bytes;
    const Zip x = build_zip(files, ZipOptions{true, true, true});  // central ZIP64 extra fields
    b = x.bytes;
    set16(b, x.central[0] + 46 + 16 + 2, 40);  // ZIP64 block length past the extra field
    expect_ckpt_error(b, {"extra field 0x0001 runs past its end"});
  }
  SUBCASE("CRC mismatch") {
    Bytes b = z.bytes;
    b[z.data[1]] ^= 1;  // first data byte of archive/data/0
    expect_ckpt_error(b, {"zip entry 'archive/data/0' fails its CRC-32 check"});
  }
  SUBCASE("trailing bytes in the central directory") {
    Bytes b = z.bytes;
    set64(b, z.eocd64 + 24, 3);
    set64(b, z.eocd64 + 32, 3);
    set16(b, z.eocd + 8, 3);
    set16(b, z.eocd + 10, 3);
    expect_ckpt_error(b, {"unexplained bytes at the end of the central directory"});
  }
  SUBCASE("no data.pkl, two roots, wrong byteorder") {
    expect_ckpt_error(build_zip({{"hello.txt", Bytes{'h', 'i'}}}).bytes, {"no '<name>/data.pkl' entry"});
    std::vector<ZipFile> f2 = files;
    f2.push_back({"other/data.pkl", torch_pickle({})});
    expect_ckpt_error(build_zip(f2).bytes, {"'archive/data.pkl' and 'other/data.pkl'"});
    f2 = files;
    f2.push_back({"archive/byteorder", Bytes{'b', 'i', 'g'}});
    expect_ckpt_error(build_zip(f2).bytes, {"byteorder 'big'", "little-endian"});
  }
  SUBCASE("cut or shifted bytes") {
    for (size_t at : {size_t(10), z.local[1] + 3, z.cd + 5, z.eocd64 + 3}) {
      Bytes b = z.bytes;
      b.erase(b.begin() + std::ptrdiff_t(at), b.begin() + std::ptrdiff_t(at) + 7);
      CAPTURE(at);
      expect_ckpt_error(b, {"zip"});
    }
  }
}

TEST_CASE("hostile pickles are refused without executing anything") {
  auto pk = [](const Bytes& pkl) { return make_ckpt(pkl, small_storages()); };

  SUBCASE("forbidden globals are refused by name") {
    for (const auto& [mod, name] : std::vector<std::pair<std::string, std::string>>{
             {"os", "system"}, {"builtins", "eval"}, {"subprocess", "Popen"}, {"posix", "system"},
             {"builtins", "getattr"}, {"__builtin__", "exec"}, {"torch.storage", "_load_from_bytes"},
             {"torch", "load"}, {"numpy.core.multiarray", "_reconstruct"}, {"collections", "defaultdict"}}) {
      const std::string full = mod + "." + name;
      CAPTURE(full);
      expect_ckpt_error(pk(global_payload(mod, name)),
                        {"refusing pickle global '" + full + "'", "at offset 2 in archive/data.pkl"});
    }
    expect_ckpt_error(pk(global_payload("torch", "DoubleStorage")),
                      {"refusing pickle global 'torch.DoubleStorage'", "float64"});
    expect_ckpt_error(pk(global_payload("torch", "IntStorage")),
                      {"refusing pickle global 'torch.IntStorage'", "only Float, Half, BFloat16 and Long"});
    // via STACK_GLOBAL (protocol 4)
    Pickle p;
    p.proto(4).op(0x8c).op(2);
    append(p.b, "os");
    p.op(0x8c).op(6);
    append(p.b, "system");
    p.op(0x93).str("id").op(0x85).reduce().stop();
    expect_ckpt_error(pk(p.b), {"refusing pickle global 'os.system'"});
    // in the middle of an otherwise valid state dict
    Bytes b = torch_pickle(small_specs());
    std::string s(b.begin(), b.end());
    const size_t at = s.find("torch._utils\n_rebuild_tensor_v2\n");
    REQUIRE(at != std::string::npos);
    s.replace(at, 32, "posix\nsystem\n                   ");
    expect_ckpt_error(pk(Bytes(s.begin(), s.end())), {"refusing pickle global 'posix.system'"});
    // a newline-less global
    Pickle q;
    q.proto(2).op('c');
    append(q.b, std::string(300, 'a'));
    expect_ckpt_error(pk(q.b), {"GLOBAL module name without newline"});
  }
  SUBCASE("unknown and disallowed opcodes name the byte and the offset") {
    Pickle p;
    p.proto(2).op('}').op(0xff);
    expect_ckpt_error(pk(p.b), {"unknown pickle opcode 0xff at offset 3 in archive/data.pkl"});
    for (uint8_t op : {uint8_t('i'), uint8_t('o'), uint8_t(0x81), uint8_t(0x92), uint8_t('P'), uint8_t('S'),
                       uint8_t('B'), uint8_t(0x82), uint8_t('V'), uint8_t('d'), uint8_t('2')}) {
      Pickle q;
      q.proto(2).op(')').op(op);
      CAPTURE(int(op));
      expect_ckpt_error(pk(q.b), {"disallowed pickle opcode", "at offset 3"});
    }
    Pickle q;
    q.proto(2).op(')').op('i');
    expect_ckpt_error(pk(q.b), {"disallowed pickle opcode 0x69 (INST) at offset 3"});
    Pickle r;
    r.proto(7);
    expect_ckpt_error(pk(r.b), {"unsupported pickle protocol 7"});
  }
  SUBCASE("memo references out of range") {
    Pickle p;
    p.proto(2).op('}').put().get(5);
    expect_ckpt_error(pk(p.b), {"memo index 5 was never stored", "opcode 0x68 BINGET at offset 5"});
    Pickle q;
    q.proto(2).op('}').op('j');
    put32(q.b, 0xffffffffu);
    expect_ckpt_error(pk(q.b), {"memo index 4294967295 was never stored"});
    Pickle r;
    r.proto(2).op('q').op(0);
    expect_ckpt_error(pk(r.b), {"stack underflow", "BINPUT"});
  }
  SUBCASE("stack underflow, missing MARK, truncation") {
    Pickle p;
    p.proto(2).op(0x85);
    expect_ckpt_error(pk(p.b), {"pickle stack underflow", "TUPLE1 at offset 2"});
    Pickle q;
    q.proto(2).op(')').reduce();
    expect_ckpt_error(pk(q.b), {"pickle stack underflow", "REDUCE"});
    Pickle r;
    r.proto(2).op(')').op('t');
    expect_ckpt_error(pk(r.b), {"no MARK"});
    Pickle s;
    s.proto(2).op(')').mark().op('s');  // SETITEM cannot reach below the MARK
    expect_ckpt_error(pk(s.b), {"stack underflow"});
    Pickle t;
    t.proto(2).op('X');
    put32(t.b, 1000);
    append(t.b, "abc");
    expect_ckpt_error(pk(t.b), {"truncated pickle: needs 1000 more bytes, 3 left"});
    Pickle u;
    u.proto(2).op('}');
    expect_ckpt_error(pk(u.b), {"no STOP opcode"});
    Pickle v;
    v.proto(2).op('}').op('}').stop();
    expect_ckpt_error(pk(v.b), {"STOP with 2 objects on the stack"});
    const Bytes good = torch_pickle(small_specs());
    for (size_t cut : {size_t(1), size_t(2), size_t(30), good.size() / 2, good.size() - 1}) {
      CAPTURE(cut);
      expect_ckpt_error(pk(Bytes(good.begin(), good.begin() + std::ptrdiff_t(cut))), {"archive/data.pkl"});
    }
  }
  SUBCASE("structure: not a dict, non-tensor values, duplicate keys, bad persistent ids") {
    Pickle p;
    p.proto(2).op(']').stop();
    expect_ckpt_error(pk(p.b), {"holds a list, not a state dict"});
    Pickle q;
    q.proto(2).op('}').str("epoch").integer(3).op('s').stop();
    expect_ckpt_error(pk(q.b), {"state dict entry 'epoch' is an int, not a tensor"});
    Pickle r;
    r.proto(2).op('}').integer(3).integer(3).op('s').stop();
    expect_ckpt_error(pk(r.b), {"state dict key is an int"});
    std::vector<TSpec> dup = small_specs();
    dup[1].name = "conv.weight";
    expect_ckpt_error(pk(torch_pickle(dup)), {"state dict key 'conv.weight' appears twice"});
    Pickle s;
    s.proto(2).str("storage").op(0x85).op('Q');
    expect_ckpt_error(pk(s.b), {"persistent id is not a 5-tuple"});
    Pickle t;
    t.proto(2).mark().str("storage").str("torch.FloatStorage").str("0").str("cpu").integer(6).tuple().op('Q');
    expect_ckpt_error(pk(t.b), {"persistent id has no storage type (found a str)"});
    Pickle u;
    u.proto(2).global("torch", "FloatStorage").op(')').reduce();
    expect_ckpt_error(pk(u.b), {"pickle global 'torch.FloatStorage' is not callable"});
    Pickle v;
    v.proto(2).global("collections", "OrderedDict").integer(1).op(0x85).reduce();
    expect_ckpt_error(pk(v.b), {"OrderedDict called with arguments"});
    Pickle w;
    w.proto(2).global("torch._utils", "_rebuild_tensor_v2").integer(1).op(0x85).reduce();
    expect_ckpt_error(pk(w.b), {"_rebuild_tensor_v2 takes 6 or 7 arguments, got 1"});
    Pickle x;
    x.proto(2).op(']').integer(1).op('b');
    expect_ckpt_error(pk(x.b), {"BUILD on a list is not supported"});
    Pickle y;
    y.proto(2).op('}').op(0x8a).op(9);
    expect_ckpt_error(pk(y.b), {"LONG1 of 9 bytes does not fit in 64 bits"});
    Pickle z;
    z.proto(2).op('X');
    put32(z.b, 2);
    z.op(0xc3).op(0x28);
    expect_ckpt_error(pk(z.b), {"string is not valid UTF-8"});
  }
  SUBCASE("nesting, self-reference and mutation after sharing") {
    Pickle p;
    p.proto(2).op(')');
    for (int i = 0; i < 100; ++i) p.op(0x85);
    expect_ckpt_error(pk(p.b), {"nested deeper than 64"});
    Pickle q;
    q.proto(2).op(']').put().get(0).op('a');
    expect_ckpt_error(pk(q.b), {"a container cannot contain itself"});
    // a list placed in a tuple, then appended to through the memo: refused (keeps the value graph acyclic)
    Pickle r;
    r.proto(2).op(']').put().op(0x85).get(0).integer(1).op('a');
    expect_ckpt_error(pk(r.b), {"modifying a list after it was placed in another object"});
    // a chain of lists built through the memo (L0 <- L1, then L1 <- L2) is refused at the second link
    Pickle c;
    c.proto(2).op(']').put().op(']').put().op('a').get(1).op(']').op('a');
    expect_ckpt_error(pk(c.b), {"modifying a list after it was placed in another object"});
  }
}

TEST_CASE("checkpoint storages and views are bounds-checked") {
  TSpec t{"w", "FloatStorage", "0", 6, 0, {2, 3}, {3, 1}};
  const Bytes six = f32_bytes({1, 2, 3, 4, 5, 6});
  CHECK(ckpt(one_tensor_ckpt(t, six)).at("w").f32.size() == 6);

  SUBCASE("storage shorter than declared / missing") {
    TSpec u = t;
    u.numel = 10;
    expect_ckpt_error(one_tensor_ckpt(u, six),
                      {"tensor 'w': storage '0' declares 10 F32 elements (40 bytes) but zip entry "
                       "'archive/data/0' holds only 24 bytes"});
    expect_ckpt_error(make_ckpt(torch_pickle({t}), {{"1", six}}),
                      {"tensor 'w': its storage '0' has no zip entry 'archive/data/0'"});
    u = t;
    u.numel = int64_t(1) << 62;
    expect_ckpt_error(one_tensor_ckpt(u, six), {"an overflowing byte count"});
    u = t;
    u.storage = "LongStorage";
    u.numel = 6;
    expect_ckpt_error(one_tensor_ckpt(u, six), {"declares 6 I64 elements (48 bytes)", "holds only 24 bytes"});
  }
  SUBCASE("size / stride / offset past the storage") {
    TSpec u = t;
    u.size = {3, 3};
    expect_ckpt_error(one_tensor_ckpt(u, six),
                      {"tensor 'w': size (3, 3), stride (3, 1), offset 0 reaches element 8 of storage '0', which "
                       "has 6 elements"});
    u = t;
    u.stride = {4, 1};
    expect_ckpt_error(one_tensor_ckpt(u, six), {"reaches element 6"});
    u = t;
    u.offset = 1;
    expect_ckpt_error(one_tensor_ckpt(u, six), {"offset 1 reaches element 6"});
    u = t;
    u.stride = {0, 2};  // reaches element 4 < 6: valid
    CHECK(ckpt(one_tensor_ckpt(u, six)).at("w").f32 == std::vector<float>{1, 3, 5, 1, 3, 5});
  }
  SUBCASE("negative sizes, strides, offsets and overflowing element counts") {
    TSpec u = t;
    u.size = {-1, 3};
    expect_ckpt_error(one_tensor_ckpt(u, six), {"negative size in dim 0"});
    u = t;
    u.stride = {3, -1};
    expect_ckpt_error(one_tensor_ckpt(u, six), {"negative stride in dim 1"});
    u = t;
    u.offset = -2;
    expect_ckpt_error(one_tensor_ckpt(u, six), {"negative storage offset"});
    u = t;
    u.size = {int64_t(1) << 62, 8};
    u.stride = {0, 0};
    expect_ckpt_error(one_tensor_ckpt(u, six), {"element count overflows 64 bits"});
    u = t;
    u.size = {3};
    u.stride = {INT64_MAX};
    expect_ckpt_error(one_tensor_ckpt(u, six), {"element offsets overflow 64 bits"});
    u = t;
    u.size = {int64_t(1) << 32};
    u.stride = {0};  // a 16 GiB broadcast of one element: refused before allocating
    expect_ckpt_error(one_tensor_ckpt(u, six), {"the tensors decode to more than"});
  }
  SUBCASE("one storage declared with two types") {
    TSpec a = t, b = t;
    b.name = "v";
    b.storage = "HalfStorage";
    expect_ckpt_error(make_ckpt(torch_pickle({a, b}), {{"0", six}}), {"tensor 'v': storage '0' is declared again"});
  }
}

TEST_CASE("stride 0 dims, scalar views and zero-size tensors gather correctly") {
  const Bytes d = f32_bytes({10, 11, 12, 13, 14, 15});
  TSpec a{"a", "FloatStorage", "0", 6, 1, {2, 2}, {2, 0}};  // rows 1 and 3, repeated
  TSpec b{"b", "FloatStorage", "0", 6, 5, {}, {}};
  TSpec c{"c", "FloatStorage", "0", 6, 6, {0, 4}, {4, 1}};
  TSpec e{"e", "FloatStorage", "0", 6, 0, {3, 1, 2}, {2, 99, 1}};  // size-1 dim with odd stride: contiguous
  const WeightMap w = ckpt(make_ckpt(torch_pickle({a, b, c, e}), {{"0", d}}));
  CHECK(w.at("a").f32 == std::vector<float>{11, 11, 13, 13});
  CHECK(w.at("b").f32 == std::vector<float>{15});
  CHECK(w.at("c").f32.empty());
  CHECK(w.at("e").f32 == std::vector<float>{10, 11, 12, 13, 14, 15});
  CHECK(w.at("e").shape == std::vector<int64_t>{3, 1, 2});
}

// ======================================================================== safetensors

TEST_CASE("safetensors: valid files, metadata, escapes, dtypes") {
  Bytes data = f32_bytes({1, 2});
  put16(data, 0x3c00);  // F16 1.0
  put16(data, 0x4000);  // BF16 2.0
  append(data, i64_bytes({-7}));
  const std::string h =
      "{\"__metadata__\":{\"format\":\"pt\",\"a\\n\":\"\\u00e9\\ud83d\\ude00\"},"
      "\"f\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]},"
      "\"h\\u0041\":{\"dtype\":\"F16\",\"shape\":[1,1],\"data_offsets\":[8,10]},"
      " \"b\" : { \"shape\" : [ ] , \"dtype\" : \"BF16\" , \"data_offsets\" : [ 10 , 12 ] } ,"
      "\"i\":{\"dtype\":\"I64\",\"shape\":[1],\"data_offsets\":[12,20]},"
      "\"z\":{\"dtype\":\"F32\",\"shape\":[0,5],\"data_offsets\":[20,20]}}";
  const WeightMap w = st(make_st(h, data));
  REQUIRE(w.size() == 5);
  CHECK(w.at("f").f32 == std::vector<float>{1, 2});
  CHECK(w.at("hA").f32 == std::vector<float>{1});
  CHECK(w.at("hA").source_dtype == DType::F16);
  CHECK(w.at("b").f32 == std::vector<float>{2});
  CHECK(w.at("b").shape.empty());
  CHECK(w.at("i").i64 == std::vector<int64_t>{-7});
  CHECK(w.at("z").shape == std::vector<int64_t>{0, 5});
  CHECK(st(make_st("{}", {})).empty());
  // names that need escaping survive a round trip
  WeightMap odd;
  odd["a\"b\\c\n\x01 \xc3\xa9"].shape = {1};
  odd["a\"b\\c\n\x01 \xc3\xa9"].f32 = {3};
  const WeightMap back = st(dvanet::serialize_safetensors(odd, false, "x"));
  CHECK(back.count("a\"b\\c\n\x01 \xc3\xa9") == 1);
}

TEST_CASE("hostile safetensors are refused with specific messages") {
  const Bytes d8 = f32_bytes({1, 2});
  const std::string one = "{\"t\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]}}";
  REQUIRE(st(make_st(one, d8)).size() == 1);

  SUBCASE("header length") {
    Bytes b;
    put64(b, ~uint64_t(0));
    append(b, one);
    expect_st_error(b, {"header length 18446744073709551615 exceeds the 100000000-byte (100 MB) limit"});
    b.clear();
    put64(b, 200000000);
    append(b, one);
    expect_st_error(b, {"header length 200000000 exceeds"});
    b.clear();
    put64(b, 100000);
    append(b, one);
    expect_st_error(b, {"header length 100000 runs past the end of the", "truncated"});
    expect_st_error(Bytes{1, 2, 3}, {"too small for a safetensors header"});
    b.clear();
    put64(b, 1);
    append(b, "{");
    expect_st_error(b, {"cannot hold a JSON object"});
  }
  SUBCASE("offsets past the end, overlapping, gapped, trailing") {
    expect_st_error(make_st("{\"t\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[8,16]}}", d8),
                    {"tensor 't': data_offsets [8, 16] run past the end of the 8-byte data section"});
    expect_st_error(make_st("{\"t\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,18446744073709551615]}}", d8),
                    {"tensor 't': data_offsets must be two non-negative integers"});
    expect_st_error(make_st("{\"t\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[8,0]}}", d8), {"reversed"});
    const Bytes d12 = f32_bytes({1, 2, 3});
    expect_st_error(make_st("{\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]},"
                            "\"b\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[4,12]}}", d12),
                    {"tensors 'a' [0, 8) and 'b' [4, 12) overlap"});
    expect_st_error(make_st("{\"a\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[0,4]},"
                            "\"b\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[8,12]}}", d12),
                    {"gap of 4 bytes in the data section before tensor 'b' (at 4)"});
    expect_st_error(make_st("{\"a\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[4,8]}}", d8),
                    {"gap of 4 bytes", "before tensor 'a'"});
    expect_st_error(make_st("{\"a\":{\"dtype\":\"F32\",\"shape\":[1],\"data_offsets\":[0,4]}}", d8),
                    {"4 bytes after the last tensor"});
  }
  SUBCASE("dtypes and shapes") {
    for (const char* dt : {"F64", "I32", "U8", "BOOL", "F8_E4M3", "f32", ""}) {
      CAPTURE(dt);
      expect_st_error(make_st(std::string("{\"t\":{\"dtype\":\"") + dt + "\",\"shape\":[1],\"data_offsets\":[0,8]}}", d8),
                      {std::string("tensor 't': unsupported dtype '") + dt + "' (supported: F32, F16, BF16, I64)"});
    }
    expect_st_error(make_st("{\"t\":{\"dtype\":\"F32\",\"shape\":[3],\"data_offsets\":[0,8]}}", d8),
                    {"tensor 't': shape 3 of F32 needs 12 bytes but data_offsets span 8"});
    expect_st_error(make_st("{\"t\":{\"dtype\":\"F32\",\"shape\":[4294967296,4294967296],\"data_offsets\":[0,8]}}", d8),
                    {"tensor 't'", "overflows 64 bits"});
    expect_st_error(make_st("{\"t\":{\"dtype\":\"F32\",\"shape\":[4611686018427387904],\"data_offsets\":[0,8]}}", d8),
                    {"byte size of shape 4611686018427387904 overflows 64 bits"});
    expect_st_error(make_st("{\"t\":{\"dtype\":\"F32\",\"shape\":[-2],\"data_offsets\":[0,8]}}", d8),
                    {"shape entries must be non-negative integers"});
    expect_st_error(make_st("{\"t\":{\"dtype\":\"F32\",\"shape\":[2.0],\"data_offsets\":[0,8]}}", d8),
                    {"shape entries must be non-negative integers"});
    expect_st_error(make_st("{\"t\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8],\"x\":1}}", d8),
                    {"tensor 't': unknown header field 'x'"});
    expect_st_error(make_st("{\"t\":{\"dtype\":\"F32\",\"shape\":[2]}}", d8), {"needs dtype, shape and data_offsets"});
    expect_st_error(make_st("{\"t\":[]}", d8), {"header entry is not an object"});
    expect_st_error(make_st("{\"__metadata__\":{\"a\":1}}", {}), {"__metadata__ value of 'a' is not a string"});
  }
  SUBCASE("malformed JSON") {
    for (const char* h : {"{\"t\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8],}}", "{\"t\":1", "{\"t\":01}",
                          "{\"t\":tru}", "{\"t\":\"a\tb\"}", "{\"t\":\"\\x\"}", "{\"t\":\"\\ud800\"}", "{} x",
                          "{\"t\":1 \"u\":2}", "{\"t\":[1,]}", "{\"t\":-}", "{\"t\":1.}", "{\"t\":1e}"}) {
      CAPTURE(h);
      expect_st_error(make_st(h, {}), {"safetensors header: invalid JSON at byte"});
    }
    expect_st_error(make_st("{\"t\":1,\"t\":2}", {}), {"duplicate key 't'"});
    expect_st_error(make_st("{\"t\":\"\xc3\x28\"}", {}), {"header is not valid UTF-8"});
    expect_st_error(make_st("[1]     ", {}), {"does not start with '{'"});
    std::string deep = "{\"t\":";
    for (int i = 0; i < 40; ++i) deep += "[";
    expect_st_error(make_st(deep, {}), {"nested deeper than 16"});
  }
  SUBCASE("truncations") {
    const Bytes good = make_st(one, d8);
    for (size_t cut = 0; cut < good.size(); cut += 3) {
      CAPTURE(cut);
      expect_st_error(Bytes(good.begin(), good.begin() + std::ptrdiff_t(cut)), {});
    }
  }
}

// ======================================================================== load_weights / save / names

TEST_CASE("load_weights: dispatch, NaN / Inf refusal naming the tensor, not-a-weights-file") {
  TempDir dir;
  // NaN in a checkpoint
  TSpec t{"layer.bad.weight", "FloatStorage", "0", 4, 0, {4}, {1}};
  const Bytes nan_ckpt = one_tensor_ckpt(t, f32_bytes({1, 2, std::numeric_limits<float>::quiet_NaN(), 4}));
  CHECK(ckpt(nan_ckpt).size() == 1);  // the reader itself keeps it...
  write_bytes(dir / "nan.ckpt", nan_ckpt);
  expect_error([&] { dvanet::load_weights(dir / "nan.ckpt"); },
               {dir / "nan.ckpt", "tensor 'layer.bad.weight' holds NaN at index 2"});  // ...load_weights refuses
  // Inf in a safetensors file, also in f16
  write_bytes(dir / "inf.safetensors",
             make_st("{\"x.y\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]}}",
                     f32_bytes({-std::numeric_limits<float>::infinity(), 0})));
  expect_error([&] { dvanet::load_weights(dir / "inf.safetensors"); }, {"tensor 'x.y' holds Inf at index 0"});
  Bytes h;
  put16(h, 0x3c00);
  put16(h, 0x7e00);
  write_bytes(dir / "nan16.safetensors",
              make_st("{\"q\":{\"dtype\":\"F16\",\"shape\":[2],\"data_offsets\":[0,4]}}", h));
  expect_error([&] { dvanet::load_weights(dir / "nan16.safetensors"); }, {"tensor 'q' holds NaN at index 1"});
  // bf16 Inf in a checkpoint
  TSpec b{"bf", "BFloat16Storage", "0", 1, 0, {1}, {1}};
  Bytes bf;
  put16(bf, 0x7f80);
  expect_error([&] { dvanet::load_weights_from_memory(one_tensor_ckpt(b, bf), "m"); }, {"tensor 'bf' holds Inf"});

  // not a weights file
  write_bytes(dir / "hello.txt", Bytes{'h', 'e', 'l', 'l', 'o', ' ', 'w', 'o', 'r', 'l', 'd', '\n'});
  expect_error([&] { dvanet::load_weights(dir / "hello.txt"); }, {dir / "hello.txt", "not a weights file"});
  write_bytes(dir / "empty", {});
  expect_error([&] { dvanet::load_weights(dir / "empty"); }, {"not a weights file"});
  write_bytes(dir / "legacy.pt", Bytes{0x80, 0x02, 0x8a, 0x0a, 0x6c, 0xfc, 0x9c, 0x46, 0xf9, 0x20, 0x6a, 0xa8});
  expect_error([&] { dvanet::load_weights(dir / "legacy.pt"); }, {"legacy torch.save format"});
  expect_error([&] { dvanet::load_weights(dir / "missing.ckpt"); },
               {dir / "missing.ckpt", "cannot open weights file: No such file or directory"});
  expect_error([&] { dvanet::load_weights(dir.path); }, {"not a regular file"});
  expect_error([&] { dvanet::load_checkpoint(dir / "hello.txt"); }, {"too small for a zip archive"});
  expect_error([&] { dvanet::load_safetensors(dir / "hello.txt"); }, {"header length"});

  // dispatch: a checkpoint and a safetensors file of the same weights load the same
  write_bytes(dir / "s.ckpt", small_ckpt());
  const WeightMap a = dvanet::load_weights(dir / "s.ckpt");
  dvanet::save_safetensors(dir / "s.safetensors", a);
  const WeightMap c = dvanet::load_weights(dir / "s.safetensors");
  CHECK(c.size() == 3);
  CHECK(c.at("conv.weight").f32 == a.at("conv.weight").f32);
  CHECK(c.at("bn.num_batches_tracked").i64 == std::vector<int64_t>{42});
}

TEST_CASE("save_safetensors refuses what it cannot write faithfully; writes atomically") {
  TempDir dir;
  WeightMap w;
  w["big"].shape = {2};
  w["big"].f32 = {1, 70000};
  expect_error([&] { dvanet::save_safetensors(dir / "x.safetensors", w, true); },
               {"tensor 'big': value 70000", "out of float16 range"});
  CHECK_NOTHROW(dvanet::save_safetensors(dir / "x.safetensors", w, false));
  w["big"].f32 = {1, std::numeric_limits<float>::quiet_NaN()};
  expect_error([&] { dvanet::save_safetensors(dir / "y.safetensors", w); }, {"tensor 'big': holds NaN at index 1"});
  w["big"].f32 = {1, 2, 3};
  expect_error([&] { dvanet::save_safetensors(dir / "y.safetensors", w); },
               {"tensor 'big': shape 2 has 2 elements but the tensor holds 3 float values"});
  WeightMap bad;
  bad["\xff"].f32 = {1};
  expect_error([&] { dvanet::save_safetensors(dir / "y.safetensors", bad); }, {"not a valid safetensors tensor name"});
  expect_error([&] { dvanet::save_safetensors(dir / "no/such/dir/x.safetensors", WeightMap{}); },
               {"cannot create a temporary file"});
  // only the successful file exists: failures leave nothing behind, and the good file is intact
  CHECK(dir.entries() == std::vector<std::string>{"x.safetensors"});
  CHECK(dvanet::load_safetensors(dir / "x.safetensors").at("big").f32 == std::vector<float>{1, 70000});
}

TEST_CASE("check_weight_names lists every missing, unexpected and mis-shaped key") {
  WeightMap w;
  w["a"].shape = {2};
  w["b"].shape = {3, 3};
  w["x"].shape = {1};
  w["y"].shape = {};
  const dvanet::ShapeList ok = {{"a", {2}}, {"b", {3, 3}}, {"x", {1}}, {"y", {}}};
  CHECK_NOTHROW(dvanet::check_weight_names(w, ok, "f.ckpt"));
  const dvanet::ShapeList want = {{"a", {2}}, {"b", {4, 3}}, {"c", {}}, {"d", {5}}, {"y", {1}}};
  expect_error([&] { dvanet::check_weight_names(w, want, "f.ckpt"); },
               {"f.ckpt: weights do not match the network (5 expected, 4 in the file)", "2 missing: 'c', 'd'",
                "1 unexpected: 'x' (1)", "2 with the wrong shape: 'b' (expected 4x3, got 3x3), 'y' (expected 1, got scalar)"});
}

TEST_CASE("random corruption of small files never crashes and only throws WeightsError") {
  std::mt19937 g(12345);
  const Bytes ck = small_ckpt();
  WeightMap w = ckpt(ck);
  const Bytes sf = dvanet::serialize_safetensors(w, false, "x");
  const Bytes torch_file = from_hex(kTorchCkpt);
  int refused = 0, loaded = 0;
  for (const Bytes* base : {&ck, &sf, &torch_file}) {
    for (int it = 0; it < 1500; ++it) {
      Bytes b = *base;
      const int kind = int(g() % 4);
      if (kind == 0) {
        for (int k = 0, n = 1 + int(g() % 4); k < n; ++k) b[g() % b.size()] ^= uint8_t(1u << (g() % 8));
      } else if (kind == 1) {
        b.resize(g() % b.size());
      } else if (kind == 2) {
        const size_t at = g() % b.size();
        b.erase(b.begin() + std::ptrdiff_t(at), b.begin() + std::ptrdiff_t(std::min(b.size(), at + 1 + g() % 16)));
      } else {
        for (int k = 0, n = 1 + int(g() % 3); k < n; ++k) b[g() % b.size()] = uint8_t(g() % 2 ? 0xff : 0x00);
      }
      try {
        dvanet::load_weights_from_memory(b, "fuzz");
        ++loaded;
      } catch (const WeightsError& e) {
        ++refused;
        REQUIRE(std::string(e.what()).rfind("fuzz: ", 0) == 0);
      }
    }
  }
  MESSAGE(refused << " corrupted files refused, " << loaded << " still valid");
  CHECK(refused > 3000);
}
