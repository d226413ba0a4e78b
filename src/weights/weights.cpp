// load_weights (format dispatch + finiteness check), name/shape checking and shared helpers.
#include <sys/stat.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <memory>
#include <unordered_set>

#include "weights/weights_internal.hpp"

namespace dvanet {

using detail::fail;
using detail::quote;

int64_t HostTensor::numel() const {
  int64_t n = 1;
  for (int64_t d : shape)
    if (d < 0 || detail::mul_overflows(n, d, &n))
      throw WeightsError("tensor shape " + shape_string(shape) + " has no valid element count");
  return n;
}

const char* dtype_name(DType t) noexcept {
  switch (t) {
    case DType::F32: return "F32";
    case DType::F16: return "F16";
    case DType::BF16: return "BF16";
    case DType::I64: return "I64";
  }
  return "?";
}

size_t dtype_size(DType t) noexcept {
  switch (t) {
    case DType::F32: return 4;
    case DType::F16:
    case DType::BF16: return 2;
    case DType::I64: return 8;
  }
  return 1;
}

std::string shape_string(const std::vector<int64_t>& shape) {
  if (shape.empty()) return "scalar";
  std::string s;
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? "x" : "") + std::to_string(shape[i]);
  return s;
}

namespace detail {

std::vector<uint8_t> read_file_bytes(const std::string& path) {
  struct stat st {};
  if (::stat(path.c_str(), &st) != 0) fail(path, std::string("cannot open weights file: ") + std::strerror(errno));
  if (!S_ISREG(st.st_mode)) fail(path, "not a regular file");
  const uint64_t size = uint64_t(st.st_size);
  if (size > kMaxWeightsFileBytes)
    fail(path, "weights file is " + std::to_string(size) + " bytes, more than the " +
                   std::to_string(kMaxWeightsFileBytes >> 30) + " GiB limit");
  std::unique_ptr<std::FILE, int (*)(std::FILE*)> f(std::fopen(path.c_str(), "rb"), &std::fclose);
  if (!f) fail(path, std::string("cannot open weights file: ") + std::strerror(errno));
  std::vector<uint8_t> bytes(size_t(size) + 1);  // one spare byte detects a file that grew
  const size_t got = std::fread(bytes.data(), 1, bytes.size(), f.get());
  if (std::ferror(f.get())) fail(path, std::string("read error: ") + std::strerror(errno));
  if (got != size)
    fail(path, "file changed while being read (" + std::to_string(got) + " bytes read, " + std::to_string(size) +
                   " expected)");
  bytes.resize(size_t(size));
  return bytes;
}

}  // namespace detail

void check_finite(const WeightMap& weights, const std::string& name) {
  for (const auto& [key, t] : weights) {
    const float* v = t.f32.data();
    const size_t n = t.f32.size();
    for (size_t i = 0; i < n; ++i) {
      if ((detail::float_to_bits(v[i]) & 0x7f800000u) == 0x7f800000u)  // exponent all ones: Inf or NaN
        fail(name, "tensor " + quote(key) + " holds " + (v[i] != v[i] ? "NaN" : "Inf") + " at index " +
                       std::to_string(i) + " (shape " + shape_string(t.shape) + ")");
    }
  }
}

WeightMap load_weights_from_memory(const std::vector<uint8_t>& b, const std::string& name, WeightMetadata* metadata) {
  WeightMap w;
  const size_t n = b.size();
  if (n >= 4 && b[0] == 'P' && b[1] == 'K' && (b[2] == 3 || b[2] == 5) && (b[3] == 4 || b[3] == 6)) {
    w = load_checkpoint_from_memory(b, name);
  } else if (n >= 9 && b[8] == '{') {
    w = load_safetensors_from_memory(b, name, metadata);
  } else if (n >= 2 && b[0] == 0x80 && b[1] <= 5) {
    fail(name, "a bare pickle (legacy torch.save format before PyTorch 1.6?) is not supported; re-save it with "
               "torch >= 1.6 or convert it to .safetensors");
  } else {
    fail(name, "not a weights file: neither a PyTorch checkpoint (zip, starts with \"PK\\x03\\x04\") nor a "
               "safetensors file (8-byte header length, then '{')");
  }
  check_finite(w, name);
  return w;
}

WeightMap load_weights(const std::string& path, WeightMetadata* metadata) {
  if (metadata) metadata->clear();
  return load_weights_from_memory(detail::read_file_bytes(path), path, metadata);
}

int model_maxdisp(const WeightMetadata& meta, const std::string& file) {
  const auto it = meta.find("maxdisp");
  if (it == meta.end()) return kPaperMaxdisp;
  const std::string& v = it->second;
  int m = 0;
  bool ok = !v.empty() && v.size() <= 4 && v.find_first_not_of("0123456789") == std::string::npos;
  if (ok) m = std::stoi(v);
  if (!ok || m <= 0 || m % 64 != 0 || m > 1024)
    fail(file, "metadata \"maxdisp\" is '" + v.substr(0, 40) + "': expected a positive multiple of 64, at most 1024");
  return m;
}

void check_weight_names(const WeightMap& weights, const ShapeList& expected, const std::string& file) {
  std::vector<std::string> missing, unexpected, misshaped;
  std::unordered_set<std::string> want;
  for (const auto& [key, shape] : expected) {
    want.insert(key);
    auto it = weights.find(key);
    if (it == weights.end()) {
      missing.push_back(quote(key));
    } else if (it->second.shape != shape) {
      misshaped.push_back(quote(key) + " (expected " + shape_string(shape) + ", got " + shape_string(it->second.shape) + ")");
    }
  }
  for (const auto& kv : weights)
    if (!want.count(kv.first)) unexpected.push_back(quote(kv.first) + " (" + shape_string(kv.second.shape) + ")");
  if (missing.empty() && unexpected.empty() && misshaped.empty()) return;
  auto list = [](const std::vector<std::string>& v) {
    std::string s;
    for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + v[i];
    return s;
  };
  std::string msg = "weights do not match the network (" + std::to_string(expected.size()) + " expected, " +
                    std::to_string(weights.size()) + " in the file)";
  if (!missing.empty()) msg += "; " + std::to_string(missing.size()) + " missing: " + list(missing);
  if (!unexpected.empty()) msg += "; " + std::to_string(unexpected.size()) + " unexpected: " + list(unexpected);
  if (!misshaped.empty()) msg += "; " + std::to_string(misshaped.size()) + " with the wrong shape: " + list(misshaped);
  throw WeightsError(file + ": " + msg);
}

}  // namespace dvanet
