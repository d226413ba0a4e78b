// torch.save(state_dict) checkpoints (docs/design.md, "Checkpoint files (.ckpt)"): a zip of STORED entries with
// <root>/data.pkl (the pickle), <root>/data/<key> (raw little-endian storages), <root>/version and,
// from newer PyTorch, <root>/byteorder and <root>/.data/serialization_id.
#include <algorithm>
#include <cstring>
#include <unordered_map>

#include "weights/pickle_reader.hpp"
#include "weights/weights_internal.hpp"
#include "weights/zip_reader.hpp"

namespace dvanet {
namespace {

using detail::fail;
using detail::quote;

std::string dims_string(const std::vector<int64_t>& v) {
  std::string s = "(";
  for (size_t i = 0; i < v.size(); ++i) s += (i ? ", " : "") + std::to_string(v[i]);
  return s + (v.size() == 1 ? ",)" : ")");
}

// Decodes `count` elements of type `dt` starting at element `first`, `step` elements apart.
void decode_f32(const uint8_t* base, DType dt, uint64_t first, uint64_t count, uint64_t step, float* out) {
  switch (dt) {
    case DType::F32:
      if (step == 1 && detail::kHostLittleEndian) {
        std::memcpy(out, base + first * 4, size_t(count) * 4);
      } else {
        for (uint64_t i = 0; i < count; ++i) out[i] = detail::bits_to_float(detail::rd32(base + (first + i * step) * 4));
      }
      break;
    case DType::F16:
      for (uint64_t i = 0; i < count; ++i) out[i] = detail::f16_to_f32(detail::rd16(base + (first + i * step) * 2));
      break;
    case DType::BF16:
      for (uint64_t i = 0; i < count; ++i) out[i] = detail::bf16_to_f32(detail::rd16(base + (first + i * step) * 2));
      break;
    case DType::I64: break;  // not a float type
  }
}

void decode_i64(const uint8_t* base, uint64_t first, uint64_t count, uint64_t step, int64_t* out) {
  if (step == 1 && detail::kHostLittleEndian) {
    std::memcpy(out, base + first * 8, size_t(count) * 8);
  } else {
    for (uint64_t i = 0; i < count; ++i) out[i] = int64_t(detail::rd64(base + (first + i * step) * 8));
  }
}

// Copies a (validated) strided view of the storage into contiguous C order.
template <class T, class Decode>
void gather(const detail::PickledTensor& t, uint64_t numel, std::vector<T>& out, Decode decode) {
  out.resize(size_t(numel));
  if (numel == 0) return;
  const size_t nd = t.size.size();
  // Contiguous when every dim of size > 1 has the C-order stride.
  bool contiguous = true;
  int64_t expect = 1;
  for (size_t k = nd; k-- > 0;) {
    if (t.size[k] != 1 && t.stride[k] != expect) contiguous = false;
    expect *= t.size[k];
  }
  if (contiguous || nd == 0) {
    decode(uint64_t(t.offset), numel, 1, out.data());
    return;
  }
  const uint64_t inner = uint64_t(t.size[nd - 1]);
  const uint64_t inner_step = uint64_t(t.stride[nd - 1]);
  std::vector<int64_t> idx(nd, 0);
  T* dst = out.data();
  for (uint64_t done = 0; done < numel; done += inner) {
    uint64_t first = uint64_t(t.offset);
    for (size_t k = 0; k + 1 < nd; ++k) first += uint64_t(idx[k]) * uint64_t(t.stride[k]);
    decode(first, inner, inner_step, dst);
    dst += inner;
    for (size_t k = nd - 1; k-- > 0;) {  // odometer over the outer dims
      if (++idx[k] < t.size[k]) break;
      idx[k] = 0;
    }
  }
}

struct Storage {
  const detail::ZipEntry* entry = nullptr;
  const uint8_t* bytes = nullptr;
  DType dtype = DType::F32;
  int64_t numel = 0;
};

}  // namespace

WeightMap load_checkpoint_from_memory(const uint8_t* data, size_t size, const std::string& name) {
  detail::ZipArchive zip(data, size, name);

  // The single archive root: the entry "<root>/data.pkl" with no other '/'.
  const std::string kPkl = "/data.pkl";
  const detail::ZipEntry* pkl = nullptr;
  for (const auto& e : zip.entries()) {
    const std::string& n = e.name;
    if (n.size() > kPkl.size() && n.compare(n.size() - kPkl.size(), kPkl.size(), kPkl) == 0 &&
        n.find('/') == n.size() - kPkl.size()) {
      if (pkl) fail(name, "not a single checkpoint: the zip holds both " + quote(pkl->name) + " and " + quote(n));
      pkl = &e;
    }
  }
  if (!pkl)
    fail(name, "not a PyTorch checkpoint: the zip archive has no '<name>/data.pkl' entry (" +
                   std::to_string(zip.entries().size()) + " entries)");
  const std::string root = pkl->name.substr(0, pkl->name.size() - kPkl.size());

  if (const detail::ZipEntry* bo = zip.find(root + "/byteorder")) {
    std::string order(reinterpret_cast<const char*>(zip.data(*bo)), size_t(std::min<uint64_t>(bo->size, 64)));
    while (!order.empty() && (order.back() == '\n' || order.back() == '\r')) order.pop_back();
    if (order != "little")
      fail(name, "entry " + quote(bo->name) + " says byteorder " + quote(order) + "; only little-endian checkpoints are supported");
  }

  const auto tensors = detail::unpickle_state_dict(zip.data(*pkl), size_t(pkl->size), pkl->name, name);

  // Decoded output is bounded: 16x the file plus 64 MiB (legitimate state dicts decode to <= 2x).
  const uint64_t budget = uint64_t(size) * 16 + (uint64_t(64) << 20);
  uint64_t used = 0;

  std::unordered_map<std::string, Storage> storages;
  WeightMap out;
  for (const auto& [key, t] : tensors) {
    const std::string tn = "tensor " + quote(key);
    const uint64_t esize = dtype_size(t.dtype);

    // --- the storage: a zip entry long enough for the elements it declares ---
    auto it = storages.find(t.storage_key);
    if (it == storages.end()) {
      const std::string ename = root + "/data/" + t.storage_key;
      const detail::ZipEntry* e = zip.find(ename);
      if (!e) fail(name, tn + ": its storage " + quote(t.storage_key) + " has no zip entry " + quote(ename));
      uint64_t need;
      if (detail::mul_overflows(uint64_t(t.storage_numel), esize, &need))
        fail(name, tn + ": storage " + quote(t.storage_key) + " declares " + std::to_string(t.storage_numel) +
                       " elements, an overflowing byte count");
      if (e->size < need)
        fail(name, tn + ": storage " + quote(t.storage_key) + " declares " + std::to_string(t.storage_numel) + " " +
                       dtype_name(t.dtype) + " elements (" + std::to_string(need) + " bytes) but zip entry " +
                       quote(ename) + " holds only " + std::to_string(e->size) + " bytes");
      Storage s;
      s.entry = e;
      s.bytes = zip.data(*e);
      s.dtype = t.dtype;
      s.numel = t.storage_numel;
      it = storages.emplace(t.storage_key, s).first;
    } else if (it->second.dtype != t.dtype || it->second.numel != t.storage_numel) {
      fail(name, tn + ": storage " + quote(t.storage_key) + " is declared again with a different type or size (" +
                     dtype_name(t.dtype) + " x " + std::to_string(t.storage_numel) + " vs " +
                     dtype_name(it->second.dtype) + " x " + std::to_string(it->second.numel) + ")");
    }
    const Storage& st = it->second;

    // --- the view: sizes, strides and offset must stay inside the storage ---
    const std::string geom = "size " + dims_string(t.size) + ", stride " + dims_string(t.stride) + ", offset " +
                             std::to_string(t.offset);
    int64_t numel = 1;
    for (size_t k = 0; k < t.size.size(); ++k) {
      if (t.size[k] < 0) fail(name, tn + ": negative size in dim " + std::to_string(k) + " (" + geom + ")");
      if (t.stride[k] < 0) fail(name, tn + ": negative stride in dim " + std::to_string(k) + " (" + geom + ")");
      if (detail::mul_overflows(numel, t.size[k], &numel))
        fail(name, tn + ": element count overflows 64 bits (" + geom + ")");
    }
    if (t.offset < 0) fail(name, tn + ": negative storage offset (" + geom + ")");
    if (numel > 0) {
      int64_t last = t.offset;
      for (size_t k = 0; k < t.size.size(); ++k) {
        int64_t span;
        if (detail::mul_overflows(t.size[k] - 1, t.stride[k], &span) || detail::add_overflows(last, span, &last))
          fail(name, tn + ": element offsets overflow 64 bits (" + geom + ")");
      }
      if (last >= st.numel)
        fail(name, tn + ": " + geom + " reaches element " + std::to_string(last) + " of storage " +
                       quote(t.storage_key) + ", which has " + std::to_string(st.numel) + " elements");
    } else if (t.offset > st.numel) {
      fail(name, tn + ": storage offset past the end of storage " + quote(t.storage_key) + " (" + geom + ")");
    }
    const uint64_t out_bytes = uint64_t(numel) * (t.dtype == DType::I64 ? 8 : 4);
    if (detail::add_overflows(used, out_bytes, &used) || used > budget)
      fail(name, tn + ": the tensors decode to more than " + std::to_string(budget) +
                     " bytes (16x the file size + 64 MiB); refusing");

    HostTensor h;
    h.source_dtype = t.dtype;
    h.shape = t.size;
    if (t.dtype == DType::I64) {
      gather(t, uint64_t(numel), h.i64, [&](uint64_t first, uint64_t count, uint64_t step, int64_t* o) {
        decode_i64(st.bytes, first, count, step, o);
      });
    } else {
      gather(t, uint64_t(numel), h.f32, [&](uint64_t first, uint64_t count, uint64_t step, float* o) {
        decode_f32(st.bytes, st.dtype, first, count, step, o);
      });
    }
    out.emplace(key, std::move(h));
  }
  return out;
}

WeightMap load_checkpoint_from_memory(const std::vector<uint8_t>& bytes, const std::string& name) {
  return load_checkpoint_from_memory(bytes.data(), bytes.size(), name);
}

WeightMap load_checkpoint(const std::string& path) {
  const std::vector<uint8_t> bytes = detail::read_file_bytes(path);
  return load_checkpoint_from_memory(bytes, path);
}

}  // namespace dvanet
