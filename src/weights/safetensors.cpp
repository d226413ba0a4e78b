// .safetensors: an 8-byte little-endian header length N, N bytes of JSON (UTF-8, may be padded with
// spaces), then the data section. The header maps tensor names to {"dtype", "shape",
// "data_offsets": [begin, end]} (offsets relative to the data section) plus an optional
// "__metadata__" object of strings. Reading is strict: the tensors must tile the data section exactly.
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstring>
#include <unordered_set>

#include "weights/weights_internal.hpp"

namespace dvanet {
namespace {

using detail::fail;
using detail::quote;

constexpr uint64_t kMaxHeaderBytes = 100ull * 1000 * 1000;  // 100 MB
constexpr size_t kMaxJsonDepth = 16;
constexpr size_t kMaxDims = 16;
constexpr size_t kMaxJsonValues = 4'000'000;

// ---------------- a small strict JSON parser (RFC 8259; duplicate keys refused) ----------------
struct Json {
  enum Type { Null, Bool, Number, String, Array, Object } type = Null;
  bool b = false;
  std::string text;  // String: the decoded string; Number: the literal
  std::vector<Json> arr;
  std::vector<std::pair<std::string, Json>> obj;
};

class JsonParser {
 public:
  JsonParser(const char* s, size_t n, const std::string& file) : s_(s), n_(n), file_(file) {}

  Json parse_document() {
    Json v = value(0);
    ws();
    if (pos_ != n_) err("unexpected data after the JSON value");
    return v;
  }

 private:
  const char* s_;
  size_t n_;
  size_t pos_ = 0;
  size_t values_ = 0;
  const std::string& file_;

  [[noreturn]] void err(const std::string& msg) const {
    fail(file_, "safetensors header: invalid JSON at byte " + std::to_string(pos_) + ": " + msg);
  }
  void ws() {
    while (pos_ < n_ && (s_[pos_] == ' ' || s_[pos_] == '\t' || s_[pos_] == '\n' || s_[pos_] == '\r')) ++pos_;
  }
  bool eat(char c) {
    if (pos_ < n_ && s_[pos_] == c) {
      ++pos_;
      return true;
    }
    return false;
  }
  void literal(const char* word) {
    const size_t len = std::strlen(word);
    if (n_ - pos_ < len || std::memcmp(s_ + pos_, word, len) != 0) err("unexpected character");
    pos_ += len;
  }

  Json value(size_t depth) {
    if (depth > kMaxJsonDepth) err("nested deeper than " + std::to_string(kMaxJsonDepth));
    if (++values_ > kMaxJsonValues) err("more than " + std::to_string(kMaxJsonValues) + " JSON values");
    ws();
    if (pos_ >= n_) err("unexpected end of header");
    Json v;
    const char c = s_[pos_];
    if (c == '{') {
      ++pos_;
      v.type = Json::Object;
      std::unordered_set<std::string> keys;
      ws();
      if (eat('}')) return v;
      for (;;) {
        ws();
        if (pos_ >= n_ || s_[pos_] != '"') err("expected a string key");
        std::string key = string();
        if (!keys.insert(key).second) err("duplicate key " + quote(key));
        ws();
        if (!eat(':')) err("expected ':'");
        v.obj.emplace_back(std::move(key), value(depth + 1));
        ws();
        if (eat('}')) return v;
        if (!eat(',')) err("expected ',' or '}'");
      }
    }
    if (c == '[') {
      ++pos_;
      v.type = Json::Array;
      ws();
      if (eat(']')) return v;
      for (;;) {
        v.arr.push_back(value(depth + 1));
        ws();
        if (eat(']')) return v;
        if (!eat(',')) err("expected ',' or ']'");
      }
    }
    if (c == '"') {
      v.type = Json::String;
      v.text = string();
      return v;
    }
    if (c == 't') {
      literal("true");
      v.type = Json::Bool;
      v.b = true;
      return v;
    }
    if (c == 'f') {
      literal("false");
      v.type = Json::Bool;
      return v;
    }
    if (c == 'n') {
      literal("null");
      return v;
    }
    if (c == '-' || (c >= '0' && c <= '9')) {
      const size_t start = pos_;
      auto digits = [&] {
        const size_t b = pos_;
        while (pos_ < n_ && s_[pos_] >= '0' && s_[pos_] <= '9') ++pos_;
        return pos_ - b;
      };
      eat('-');
      if (eat('0')) {
        if (pos_ < n_ && s_[pos_] >= '0' && s_[pos_] <= '9') err("number with a leading zero");
      } else if (digits() == 0) {
        err("malformed number");
      }
      if (eat('.') && digits() == 0) err("malformed number");
      if (pos_ < n_ && (s_[pos_] == 'e' || s_[pos_] == 'E')) {
        ++pos_;
        if (!eat('+')) eat('-');
        if (digits() == 0) err("malformed number");
      }
      v.type = Json::Number;
      v.text.assign(s_ + start, pos_ - start);
      return v;
    }
    err("unexpected character");
  }

  unsigned hex4() {
    if (n_ - pos_ < 4) err("truncated \\u escape");
    unsigned u = 0;
    for (int k = 0; k < 4; ++k) {
      const char h = s_[pos_++];
      u <<= 4;
      if (h >= '0' && h <= '9') u |= unsigned(h - '0');
      else if (h >= 'a' && h <= 'f') u |= unsigned(h - 'a' + 10);
      else if (h >= 'A' && h <= 'F') u |= unsigned(h - 'A' + 10);
      else err("bad \\u escape");
    }
    return u;
  }
  static void put_utf8(std::string& out, unsigned cp) {
    if (cp < 0x80) {
      out += char(cp);
    } else if (cp < 0x800) {
      out += char(0xc0 | (cp >> 6));
      out += char(0x80 | (cp & 0x3f));
    } else if (cp < 0x10000) {
      out += char(0xe0 | (cp >> 12));
      out += char(0x80 | ((cp >> 6) & 0x3f));
      out += char(0x80 | (cp & 0x3f));
    } else {
      out += char(0xf0 | (cp >> 18));
      out += char(0x80 | ((cp >> 12) & 0x3f));
      out += char(0x80 | ((cp >> 6) & 0x3f));
      out += char(0x80 | (cp & 0x3f));
    }
  }
  // The header was checked to be valid UTF-8 as a whole, so raw bytes are copied as they are.
  std::string string() {
    ++pos_;  // opening quote
    std::string out;
    for (;;) {
      if (pos_ >= n_) err("unterminated string");
      const unsigned char c = static_cast<unsigned char>(s_[pos_++]);
      if (c == '"') return out;
      if (c < 0x20) err("control character in a string");
      if (c != '\\') {
        out += char(c);
        continue;
      }
      if (pos_ >= n_) err("unterminated string");
      const char e = s_[pos_++];
      switch (e) {
        case '"': out += '"'; break;
        case '\\': out += '\\'; break;
        case '/': out += '/'; break;
        case 'b': out += '\b'; break;
        case 'f': out += '\f'; break;
        case 'n': out += '\n'; break;
        case 'r': out += '\r'; break;
        case 't': out += '\t'; break;
        case 'u': {
          unsigned cp = hex4();
          if (cp >= 0xdc00 && cp <= 0xdfff) err("lone low surrogate in \\u escape");
          if (cp >= 0xd800 && cp <= 0xdbff) {
            if (n_ - pos_ < 2 || s_[pos_] != '\\' || s_[pos_ + 1] != 'u') err("lone high surrogate in \\u escape");
            pos_ += 2;
            const unsigned lo = hex4();
            if (lo < 0xdc00 || lo > 0xdfff) err("bad surrogate pair in \\u escape");
            cp = 0x10000 + ((cp - 0xd800) << 10) + (lo - 0xdc00);
          }
          put_utf8(out, cp);
          break;
        }
        default: err("bad escape");
      }
    }
  }
};

// A JSON number that is a non-negative integer (no sign, fraction or exponent) fitting in int64.
bool json_u63(const Json& v, uint64_t* out) {
  if (v.type != Json::Number || v.text.empty()) return false;
  uint64_t x = 0;
  for (char c : v.text) {
    if (c < '0' || c > '9') return false;
    if (detail::mul_overflows(x, uint64_t(10), &x) || detail::add_overflows(x, uint64_t(c - '0'), &x)) return false;
  }
  if (x > uint64_t(INT64_MAX)) return false;
  *out = x;
  return true;
}

void json_escape(std::string& out, const std::string& s) {
  static const char* hex = "0123456789abcdef";
  out += '"';
  for (unsigned char c : s) {
    if (c == '"') out += "\\\"";
    else if (c == '\\') out += "\\\\";
    else if (c < 0x20) {
      out += "\\u00";
      out += hex[c >> 4];
      out += hex[c & 15];
    } else out += char(c);
  }
  out += '"';
}

struct Span {
  std::string name;
  uint64_t begin, end;
};

}  // namespace

WeightMap load_safetensors_from_memory(const uint8_t* data, size_t size, const std::string& name,
                                       WeightMetadata* metadata) {
  if (size < 8) fail(name, "file is " + std::to_string(size) + " bytes, too small for a safetensors header");
  const uint64_t hlen = detail::rd64(data);
  if (hlen > kMaxHeaderBytes)
    fail(name, "safetensors header length " + std::to_string(hlen) + " exceeds the " +
                   std::to_string(kMaxHeaderBytes) + "-byte (100 MB) limit");
  if (hlen > size - 8)
    fail(name, "safetensors header length " + std::to_string(hlen) + " runs past the end of the " +
                   std::to_string(size) + "-byte file (truncated?)");
  if (hlen < 2) fail(name, "safetensors header of " + std::to_string(hlen) + " bytes cannot hold a JSON object");
  const char* hdr = reinterpret_cast<const char*>(data + 8);
  if (hdr[0] != '{') fail(name, "safetensors header does not start with '{'");
  if (!detail::valid_utf8(data + 8, size_t(hlen))) fail(name, "safetensors header is not valid UTF-8");
  const Json root = JsonParser(hdr, size_t(hlen), name).parse_document();
  if (root.type != Json::Object) fail(name, "safetensors header is not a JSON object");

  const uint8_t* base = data + 8 + hlen;
  const uint64_t data_size = size - 8 - hlen;
  struct Item {
    std::string name;
    DType dtype;
    std::vector<int64_t> shape;
    uint64_t begin, end;
  };
  std::vector<Item> items;
  items.reserve(root.obj.size());
  for (const auto& [key, v] : root.obj) {
    if (key == "__metadata__") {
      if (v.type != Json::Object) fail(name, "safetensors __metadata__ is not an object");
      for (const auto& kv : v.obj)
        if (kv.second.type != Json::String)
          fail(name, "safetensors __metadata__ value of " + quote(kv.first) + " is not a string");
      if (metadata)
        for (const auto& kv : v.obj) (*metadata)[kv.first] = kv.second.text;
      continue;
    }
    const std::string tn = "tensor " + quote(key);
    if (v.type != Json::Object) fail(name, tn + ": header entry is not an object");
    const Json *dt = nullptr, *shape = nullptr, *offs = nullptr;
    for (const auto& kv : v.obj) {
      if (kv.first == "dtype") dt = &kv.second;
      else if (kv.first == "shape") shape = &kv.second;
      else if (kv.first == "data_offsets") offs = &kv.second;
      else fail(name, tn + ": unknown header field " + quote(kv.first));
    }
    if (!dt || !shape || !offs) fail(name, tn + ": header entry needs dtype, shape and data_offsets");
    Item it;
    it.name = key;
    if (dt->type != Json::String) fail(name, tn + ": dtype is not a string");
    if (dt->text == "F32") it.dtype = DType::F32;
    else if (dt->text == "F16") it.dtype = DType::F16;
    else if (dt->text == "BF16") it.dtype = DType::BF16;
    else if (dt->text == "I64") it.dtype = DType::I64;
    else fail(name, tn + ": unsupported dtype " + quote(dt->text) + " (supported: F32, F16, BF16, I64)");
    if (shape->type != Json::Array) fail(name, tn + ": shape is not an array");
    if (shape->arr.size() > kMaxDims) fail(name, tn + ": " + std::to_string(shape->arr.size()) + " dims (limit 16)");
    uint64_t numel = 1;
    for (const Json& d : shape->arr) {
      uint64_t x;
      if (!json_u63(d, &x)) fail(name, tn + ": shape entries must be non-negative integers");
      it.shape.push_back(int64_t(x));
      if (detail::mul_overflows(numel, x, &numel) || numel > uint64_t(INT64_MAX))
        fail(name, tn + ": element count of shape " + shape_string(it.shape) + "... overflows 64 bits");
    }
    if (offs->type != Json::Array || offs->arr.size() != 2 || !json_u63(offs->arr[0], &it.begin) ||
        !json_u63(offs->arr[1], &it.end))
      fail(name, tn + ": data_offsets must be two non-negative integers [begin, end]");
    if (it.begin > it.end)
      fail(name, tn + ": data_offsets [" + std::to_string(it.begin) + ", " + std::to_string(it.end) + "] are reversed");
    if (it.end > data_size)
      fail(name, tn + ": data_offsets [" + std::to_string(it.begin) + ", " + std::to_string(it.end) +
                     "] run past the end of the " + std::to_string(data_size) + "-byte data section");
    uint64_t bytes;
    if (detail::mul_overflows(numel, uint64_t(dtype_size(it.dtype)), &bytes))
      fail(name, tn + ": byte size of shape " + shape_string(it.shape) + " overflows 64 bits");
    if (bytes != it.end - it.begin)
      fail(name, tn + ": shape " + shape_string(it.shape) + " of " + dtype_name(it.dtype) + " needs " +
                     std::to_string(bytes) + " bytes but data_offsets span " + std::to_string(it.end - it.begin));
    items.push_back(std::move(it));
  }

  // The tensors must tile [0, data_size) exactly: no overlap, no gap, nothing after the last one.
  std::vector<const Item*> order;
  for (const Item& it : items) order.push_back(&it);
  std::sort(order.begin(), order.end(), [](const Item* a, const Item* b) {
    return a->begin != b->begin ? a->begin < b->begin : a->end < b->end;
  });
  uint64_t at = 0;
  const Item* prev = nullptr;
  for (const Item* it : order) {
    if (it->begin < at)
      fail(name, "tensors " + quote(prev->name) + " [" + std::to_string(prev->begin) + ", " + std::to_string(prev->end) +
                     ") and " + quote(it->name) + " [" + std::to_string(it->begin) + ", " + std::to_string(it->end) +
                     ") overlap in the data section");
    if (it->begin > at)
      fail(name, "gap of " + std::to_string(it->begin - at) + " bytes in the data section before tensor " +
                     quote(it->name) + " (at " + std::to_string(at) + ")");
    at = it->end;
    prev = it;
  }
  if (at != data_size)
    fail(name, std::to_string(data_size - at) + " bytes after the last tensor in the data section (at " +
                   std::to_string(at) + ")");

  WeightMap out;
  for (const Item& it : items) {
    HostTensor h;
    h.source_dtype = it.dtype;
    h.shape = it.shape;
    const uint8_t* p = base + it.begin;
    const size_t n = size_t((it.end - it.begin) / dtype_size(it.dtype));
    switch (it.dtype) {
      case DType::F32:
        h.f32.resize(n);
        if (detail::kHostLittleEndian) {
          if (n) std::memcpy(h.f32.data(), p, n * 4);
        } else {
          for (size_t i = 0; i < n; ++i) h.f32[i] = detail::bits_to_float(detail::rd32(p + 4 * i));
        }
        break;
      case DType::F16:
        h.f32.resize(n);
        for (size_t i = 0; i < n; ++i) h.f32[i] = detail::f16_to_f32(detail::rd16(p + 2 * i));
        break;
      case DType::BF16:
        h.f32.resize(n);
        for (size_t i = 0; i < n; ++i) h.f32[i] = detail::bf16_to_f32(detail::rd16(p + 2 * i));
        break;
      case DType::I64:
        h.i64.resize(n);
        for (size_t i = 0; i < n; ++i) h.i64[i] = int64_t(detail::rd64(p + 8 * i));
        break;
    }
    out.emplace(it.name, std::move(h));
  }
  return out;
}

WeightMap load_safetensors_from_memory(const std::vector<uint8_t>& bytes, const std::string& name,
                                       WeightMetadata* metadata) {
  return load_safetensors_from_memory(bytes.data(), bytes.size(), name, metadata);
}

WeightMap load_safetensors(const std::string& path) {
  const std::vector<uint8_t> bytes = detail::read_file_bytes(path);
  return load_safetensors_from_memory(bytes, path);
}

std::vector<uint8_t> serialize_safetensors(const WeightMap& weights, bool fp16, const std::string& name,
                                           const WeightMetadata& metadata) {
  struct Out {
    const std::string* name;
    const HostTensor* t;
    DType dtype;
    uint64_t begin, end;
  };
  std::vector<Out> outs;
  uint64_t at = 0;
  for (const auto& [key, t] : weights) {  // std::map: sorted by name
    const std::string tn = "tensor " + quote(key);
    if (key.empty() || key == "__metadata__" || !detail::valid_utf8(key))
      fail(name, tn + ": not a valid safetensors tensor name");
    uint64_t numel = 1;
    for (int64_t d : t.shape)
      if (d < 0 || detail::mul_overflows(numel, uint64_t(d), &numel))
        fail(name, tn + ": bad shape " + shape_string(t.shape));
    const bool is_int = t.source_dtype == DType::I64;
    const size_t have = is_int ? t.i64.size() : t.f32.size();
    if (have != numel)
      fail(name, tn + ": shape " + shape_string(t.shape) + " has " + std::to_string(numel) + " elements but the tensor holds " +
                     std::to_string(have) + (is_int ? " int64" : " float") + " values");
    const DType dt = is_int ? DType::I64 : (fp16 ? DType::F16 : DType::F32);
    if (!is_int) {
      for (size_t i = 0; i < t.f32.size(); ++i) {
        const float v = t.f32[i];
        if (!std::isfinite(v)) fail(name, tn + ": holds " + (std::isnan(v) ? "NaN" : "Inf") + " at index " + std::to_string(i));
        if (fp16 && !std::isfinite(detail::f16_to_f32(detail::f32_to_f16(v))))
          fail(name, tn + ": value " + std::to_string(v) + " at index " + std::to_string(i) +
                         " is out of float16 range (|x| <= 65504)");
      }
    }
    const uint64_t bytes = numel * dtype_size(dt);
    outs.push_back({&key, &t, dt, at, at + bytes});
    at += bytes;
  }

  std::string header = "{\"__metadata__\":{\"format\":\"pt\"";
  for (const auto& [k, v] : metadata) {
    if (k == "format") continue;
    if (!detail::valid_utf8(k) || !detail::valid_utf8(v)) fail(name, "metadata " + quote(k) + " is not valid UTF-8");
    header += ',';
    json_escape(header, k);
    header += ':';
    json_escape(header, v);
  }
  header += '}';
  for (const Out& o : outs) {
    header += ',';
    json_escape(header, *o.name);
    header += ":{\"dtype\":\"";
    header += dtype_name(o.dtype);
    header += "\",\"shape\":[";
    for (size_t k = 0; k < o.t->shape.size(); ++k) header += (k ? "," : "") + std::to_string(o.t->shape[k]);
    header += "],\"data_offsets\":[" + std::to_string(o.begin) + "," + std::to_string(o.end) + "]}";
  }
  header += '}';
  while ((8 + header.size()) % 8) header += ' ';

  std::vector<uint8_t> buf(8 + header.size() + size_t(at));
  const uint64_t hlen = header.size();
  for (int k = 0; k < 8; ++k) buf[size_t(k)] = uint8_t(hlen >> (8 * k));
  std::memcpy(buf.data() + 8, header.data(), header.size());
  uint8_t* d = buf.data() + 8 + header.size();
  for (const Out& o : outs) {
    uint8_t* p = d + o.begin;
    const size_t n = size_t((o.end - o.begin) / dtype_size(o.dtype));
    switch (o.dtype) {
      case DType::F32:
        for (size_t i = 0; i < n; ++i) {
          const uint32_t b = detail::float_to_bits(o.t->f32[i]);
          for (int k = 0; k < 4; ++k) p[4 * i + size_t(k)] = uint8_t(b >> (8 * k));
        }
        break;
      case DType::F16:
        for (size_t i = 0; i < n; ++i) {
          const uint16_t b = detail::f32_to_f16(o.t->f32[i]);
          p[2 * i] = uint8_t(b);
          p[2 * i + 1] = uint8_t(b >> 8);
        }
        break;
      case DType::I64:
        for (size_t i = 0; i < n; ++i) {
          const uint64_t b = uint64_t(o.t->i64[i]);
          for (int k = 0; k < 8; ++k) p[8 * i + size_t(k)] = uint8_t(b >> (8 * k));
        }
        break;
      case DType::BF16: break;  // never written
    }
  }
  return buf;
}

void save_safetensors(const std::string& path, const WeightMap& weights, bool fp16, const WeightMetadata& metadata) {
  const std::vector<uint8_t> buf = serialize_safetensors(weights, fp16, path, metadata);

  // Atomic replace: a fresh temporary file in the destination's directory, fsync, rename.
  static std::atomic<unsigned> counter{0};
  std::string tmp;
  int fd = -1;
  for (int attempt = 0; attempt < 100 && fd < 0; ++attempt) {
    const auto tick = std::chrono::steady_clock::now().time_since_epoch().count();
    tmp = path + ".tmp-" + std::to_string(::getpid()) + "-" + std::to_string(counter++) + "-" +
          std::to_string(uint64_t(tick) % 1000000007u);
    fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0666);
    if (fd < 0 && errno != EEXIST) break;
  }
  if (fd < 0) fail(path, std::string("cannot create a temporary file next to it: ") + std::strerror(errno));
  auto abort_write = [&](const char* what) {
    const int e = errno;
    ::close(fd);
    ::unlink(tmp.c_str());
    fail(path, std::string(what) + ": " + std::strerror(e));
  };
  size_t done = 0;
  while (done < buf.size()) {
    const ssize_t w = ::write(fd, buf.data() + done, buf.size() - done);
    if (w < 0) {
      if (errno == EINTR) continue;
      abort_write("cannot write");
    }
    done += size_t(w);
  }
  if (::fsync(fd) != 0) abort_write("cannot fsync");
  if (::close(fd) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    fail(path, std::string("cannot close: ") + std::strerror(e));
  }
  if (::rename(tmp.c_str(), path.c_str()) != 0) {
    const int e = errno;
    ::unlink(tmp.c_str());
    fail(path, std::string("cannot rename the temporary file into place: ") + std::strerror(e));
  }
  // Make the rename durable (best effort).
  const size_t slash = path.find_last_of('/');
  const std::string dir = slash == std::string::npos ? "." : (slash == 0 ? "/" : path.substr(0, slash));
  const int dfd = ::open(dir.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (dfd >= 0) {
    ::fsync(dfd);
    ::close(dfd);
  }
}

}  // namespace dvanet
