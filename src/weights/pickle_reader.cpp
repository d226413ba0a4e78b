#include "weights/pickle_reader.hpp"

#include <cstring>
#include <memory>
#include <unordered_map>
#include <unordered_set>

#include "weights/weights_internal.hpp"

namespace dvanet::detail {
namespace {

enum class Kind : uint8_t { None, Bool, Int, Float, Str, Tuple, List, Dict, Global, Storage, Tensor };
enum class Fn : uint8_t { None, OrderedDict, RebuildTensorV2, RebuildParameter, StorageType };

const char* kind_name(Kind k) {
  switch (k) {
    case Kind::None: return "None";
    case Kind::Bool: return "bool";
    case Kind::Int: return "int";
    case Kind::Float: return "float";
    case Kind::Str: return "str";
    case Kind::Tuple: return "tuple";
    case Kind::List: return "list";
    case Kind::Dict: return "dict";
    case Kind::Global: return "global";
    case Kind::Storage: return "storage";
    case Kind::Tensor: return "tensor";
  }
  return "?";
}

// "an int", "a tuple", "None": for messages.
std::string a_kind(Kind k) {
  if (k == Kind::None) return "None";
  const std::string n = kind_name(k);
  return (k == Kind::Int ? "an " : "a ") + n;
}

struct Value;
using Ref = std::shared_ptr<Value>;

// A symbolic Python object. Containers become immutable ("frozen") once they are placed inside
// another container, so depth bookkeeping stays exact and reference cycles cannot be built.
struct Value {
  Kind kind = Kind::None;
  Fn fn = Fn::None;      // Global: which allow-listed callable / storage type
  bool frozen = false;
  int depth = 1;         // nesting depth (1 for scalars)
  DType dtype = DType::F32;  // Global storage type
  int64_t i = 0;         // Int, Bool
  double f = 0;          // Float
  std::string s;         // Str; Global: "module.name"
  std::vector<Ref> items;                  // Tuple, List
  std::vector<std::pair<Ref, Ref>> dict;   // Dict
  std::shared_ptr<PickledTensor> tensor;   // Storage (dtype, key, numel), Tensor
};

const char* opcode_name(uint8_t op) {
  switch (op) {
    case '(': return "MARK";
    case '.': return "STOP";
    case '0': return "POP";
    case '1': return "POP_MARK";
    case '2': return "DUP";
    case 'F': return "FLOAT";
    case 'I': return "INT";
    case 'J': return "BININT";
    case 'K': return "BININT1";
    case 'L': return "LONG";
    case 'M': return "BININT2";
    case 'N': return "NONE";
    case 'P': return "PERSID";
    case 'Q': return "BINPERSID";
    case 'R': return "REDUCE";
    case 'S': return "STRING";
    case 'T': return "BINSTRING";
    case 'U': return "SHORT_BINSTRING";
    case 'V': return "UNICODE";
    case 'X': return "BINUNICODE";
    case 'a': return "APPEND";
    case 'b': return "BUILD";
    case 'c': return "GLOBAL";
    case 'd': return "DICT";
    case '}': return "EMPTY_DICT";
    case 'e': return "APPENDS";
    case 'g': return "GET";
    case 'h': return "BINGET";
    case 'i': return "INST";
    case 'j': return "LONG_BINGET";
    case 'l': return "LIST";
    case ']': return "EMPTY_LIST";
    case 'o': return "OBJ";
    case 'p': return "PUT";
    case 'q': return "BINPUT";
    case 'r': return "LONG_BINPUT";
    case 's': return "SETITEM";
    case 't': return "TUPLE";
    case ')': return "EMPTY_TUPLE";
    case 'u': return "SETITEMS";
    case 'G': return "BINFLOAT";
    case 'B': return "BINBYTES";
    case 'C': return "SHORT_BINBYTES";
    case 0x80: return "PROTO";
    case 0x81: return "NEWOBJ";
    case 0x82: return "EXT1";
    case 0x83: return "EXT2";
    case 0x84: return "EXT4";
    case 0x85: return "TUPLE1";
    case 0x86: return "TUPLE2";
    case 0x87: return "TUPLE3";
    case 0x88: return "NEWTRUE";
    case 0x89: return "NEWFALSE";
    case 0x8a: return "LONG1";
    case 0x8b: return "LONG4";
    case 0x8c: return "SHORT_BINUNICODE";
    case 0x8d: return "BINUNICODE8";
    case 0x8e: return "BINBYTES8";
    case 0x8f: return "EMPTY_SET";
    case 0x90: return "ADDITEMS";
    case 0x91: return "FROZENSET";
    case 0x92: return "NEWOBJ_EX";
    case 0x93: return "STACK_GLOBAL";
    case 0x94: return "MEMOIZE";
    case 0x95: return "FRAME";
    case 0x96: return "BYTEARRAY8";
    case 0x97: return "NEXT_BUFFER";
    case 0x98: return "READONLY_BUFFER";
  }
  return nullptr;
}

std::string hex8(uint8_t b) {
  static const char* h = "0123456789abcdef";
  return std::string("0x") + h[b >> 4] + h[b & 15];
}

class Unpickler {
 public:
  Unpickler(const uint8_t* d, size_t n, const std::string& entry, const std::string& file)
      : d_(d), n_(n), entry_(entry), file_(file) {}

  std::vector<std::pair<std::string, PickledTensor>> run();

 private:
  const uint8_t* d_;
  size_t n_;
  size_t pos_ = 0;
  size_t op_pos_ = 0;
  uint8_t op_ = 0;
  const std::string& entry_;
  const std::string& file_;
  std::vector<Ref> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, Ref> memo_;
  size_t objects_ = 0;

  [[noreturn]] void err(const std::string& msg) const {
    const char* nm = opcode_name(op_);
    fail(file_, msg + " (opcode " + hex8(op_) + (nm ? std::string(" ") + nm : std::string()) + " at offset " +
                    std::to_string(op_pos_) + " in " + entry_ + ")");
  }

  const uint8_t* take(size_t k) {
    if (k > n_ - pos_)
      err("truncated pickle: needs " + std::to_string(k) + " more bytes, " + std::to_string(n_ - pos_) + " left");
    const uint8_t* p = d_ + pos_;
    pos_ += k;
    return p;
  }

  Ref make(Kind k) {
    if (++objects_ > kMaxPickleObjects) err("more than " + std::to_string(kMaxPickleObjects) + " pickle objects");
    auto v = std::make_shared<Value>();
    v->kind = k;
    return v;
  }
  Ref make_int(int64_t i) {
    Ref v = make(Kind::Int);
    v->i = i;
    return v;
  }

  void push(Ref v) {
    if (stack_.size() >= kMaxPickleObjects) err("pickle stack deeper than " + std::to_string(kMaxPickleObjects));
    stack_.push_back(std::move(v));
  }
  size_t bottom() const { return marks_.empty() ? 0 : marks_.back(); }
  Ref pop() {
    if (stack_.size() <= bottom()) err("pickle stack underflow");
    Ref v = std::move(stack_.back());
    stack_.pop_back();
    return v;
  }
  Ref& top() {
    if (stack_.size() <= bottom()) err("pickle stack underflow");
    return stack_.back();
  }
  std::vector<Ref> pop_mark() {
    if (marks_.empty()) err("no MARK on the pickle stack");
    const size_t m = marks_.back();
    marks_.pop_back();
    std::vector<Ref> items(std::make_move_iterator(stack_.begin() + std::ptrdiff_t(m)),
                           std::make_move_iterator(stack_.end()));
    stack_.resize(m);
    return items;
  }

  // `child` goes inside `parent`: freeze it and update the parent's depth.
  void adopt(Value& parent, const Ref& child) {
    if (child.get() == &parent) err("a container cannot contain itself");
    child->frozen = true;
    if (child->depth + 1 > parent.depth) parent.depth = child->depth + 1;
    if (parent.depth > kMaxPickleDepth) err("objects nested deeper than " + std::to_string(kMaxPickleDepth));
  }
  void mutable_check(const Value& v, Kind want) {
    if (v.kind != want) err(std::string("expected ") + a_kind(want) + " on the stack, found " + a_kind(v.kind));
    if (v.frozen) err(std::string("modifying a ") + kind_name(want) + " after it was placed in another object");
  }
  Ref tuple(std::vector<Ref> items) {
    Ref t = make(Kind::Tuple);
    for (const Ref& c : items) adopt(*t, c);
    t->items = std::move(items);
    return t;
  }
  void setitem(const Ref& d, Ref k, Ref v) {
    adopt(*d, k);
    adopt(*d, v);
    d->dict.emplace_back(std::move(k), std::move(v));
  }

  std::string read_line(const char* what) {
    constexpr size_t kMax = 256;
    const size_t lim = std::min(n_ - pos_, kMax + 1);
    const void* nl = std::memchr(d_ + pos_, '\n', lim);
    if (!nl) err(std::string("GLOBAL ") + what + " name without newline within " + std::to_string(kMax) + " bytes");
    const size_t len = size_t(static_cast<const uint8_t*>(nl) - (d_ + pos_));
    std::string s(reinterpret_cast<const char*>(d_ + pos_), len);
    pos_ += len + 1;
    return s;
  }
  Ref str(size_t len) {
    const uint8_t* p = take(len);
    if (!valid_utf8(p, len)) err("string is not valid UTF-8");
    Ref v = make(Kind::Str);
    v->s.assign(reinterpret_cast<const char*>(p), len);
    return v;
  }
  Ref global(const std::string& module, const std::string& name);
  Ref reduce(const Ref& fn, const Ref& args);
  Ref persistent(const Ref& pid);
  void memo_put(uint64_t idx) {
    Ref& t = top();
    memo_[idx] = t;
  }
  Ref memo_get(uint64_t idx) {
    auto it = memo_.find(idx);
    if (it == memo_.end()) err("memo index " + std::to_string(idx) + " was never stored (memo holds " +
                               std::to_string(memo_.size()) + " objects)");
    return it->second;
  }
};

Ref Unpickler::global(const std::string& module, const std::string& name) {
  const std::string full = module + "." + name;
  Ref g = make(Kind::Global);
  g->s = full;
  if (full == "collections.OrderedDict") {
    g->fn = Fn::OrderedDict;
  } else if (full == "torch._utils._rebuild_tensor_v2") {
    g->fn = Fn::RebuildTensorV2;
  } else if (full == "torch._utils._rebuild_parameter") {
    g->fn = Fn::RebuildParameter;
  } else if (full == "torch.FloatStorage") {
    g->fn = Fn::StorageType, g->dtype = DType::F32;
  } else if (full == "torch.HalfStorage") {
    g->fn = Fn::StorageType, g->dtype = DType::F16;
  } else if (full == "torch.BFloat16Storage") {
    g->fn = Fn::StorageType, g->dtype = DType::BF16;
  } else if (full == "torch.LongStorage") {
    g->fn = Fn::StorageType, g->dtype = DType::I64;
  } else {
    std::string hint = "only the tensors of a state dict are allowed";
    if (full == "torch.DoubleStorage")
      hint = "float64 tensors are not supported; save the state dict as float32";
    else if (module == "torch" && name.size() > 7 && name.compare(name.size() - 7, 7, "Storage") == 0)
      hint = "only Float, Half, BFloat16 and Long storages are supported";
    fail(file_, "refusing pickle global " + quote(full) + " at offset " + std::to_string(op_pos_) + " in " +
                    entry_ + " (" + hint + ")");
  }
  return g;
}

Ref Unpickler::persistent(const Ref& pid) {
  if (pid->kind != Kind::Tuple || pid->items.size() != 5)
    err("persistent id is not a 5-tuple ('storage', type, key, location, numel)");
  const auto& it = pid->items;
  if (it[0]->kind != Kind::Str || it[0]->s != "storage") err("persistent id does not start with 'storage'");
  if (it[1]->kind != Kind::Global || it[1]->fn != Fn::StorageType)
    err("persistent id has no storage type (found " + a_kind(it[1]->kind) + ")");
  if (it[2]->kind != Kind::Str || it[2]->s.empty()) err("persistent id has no storage key");
  if (it[3]->kind != Kind::Str) err("persistent id location is not a str");
  if (it[4]->kind != Kind::Int || it[4]->i < 0) err("persistent id element count is not a non-negative int");
  Ref s = make(Kind::Storage);
  s->tensor = std::make_shared<PickledTensor>();
  s->tensor->dtype = it[1]->dtype;
  s->tensor->storage_key = it[2]->s;
  s->tensor->storage_numel = it[4]->i;
  return s;
}

Ref Unpickler::reduce(const Ref& fn, const Ref& args) {
  if (fn->kind != Kind::Global) err("REDUCE of " + a_kind(fn->kind) + ", not a callable");
  if (args->kind != Kind::Tuple) err("REDUCE arguments are not a tuple");
  const auto& a = args->items;
  switch (fn->fn) {
    case Fn::OrderedDict: {
      if (!a.empty()) err("collections.OrderedDict called with arguments");
      return make(Kind::Dict);
    }
    case Fn::RebuildTensorV2: {
      if (a.size() != 6 && a.size() != 7) err("_rebuild_tensor_v2 takes 6 or 7 arguments, got " + std::to_string(a.size()));
      if (a[0]->kind != Kind::Storage) err("_rebuild_tensor_v2: argument 1 is not a storage");
      if (a[1]->kind != Kind::Int) err("_rebuild_tensor_v2: storage offset is not an int");
      if (a[2]->kind != Kind::Tuple || a[3]->kind != Kind::Tuple)
        err("_rebuild_tensor_v2: size or stride is not a tuple");
      if (a[2]->items.size() != a[3]->items.size())
        err("_rebuild_tensor_v2: size has " + std::to_string(a[2]->items.size()) + " dims but stride " +
            std::to_string(a[3]->items.size()));
      if (a[2]->items.size() > kMaxTensorDims)
        err("_rebuild_tensor_v2: " + std::to_string(a[2]->items.size()) + " dims (limit " +
            std::to_string(kMaxTensorDims) + ")");
      if (a[4]->kind != Kind::Bool) err("_rebuild_tensor_v2: requires_grad is not a bool");
      if (a[5]->kind != Kind::Dict) err("_rebuild_tensor_v2: backward hooks are not a dict");
      if (a.size() == 7 && a[6]->kind != Kind::Dict && a[6]->kind != Kind::None)
        err("_rebuild_tensor_v2: metadata is not a dict");
      auto t = std::make_shared<PickledTensor>(*a[0]->tensor);
      t->offset = a[1]->i;
      for (size_t k = 0; k < a[2]->items.size(); ++k) {
        const Ref& sz = a[2]->items[k];
        const Ref& st = a[3]->items[k];
        if (sz->kind != Kind::Int || st->kind != Kind::Int) err("_rebuild_tensor_v2: size/stride entries are not ints");
        t->size.push_back(sz->i);
        t->stride.push_back(st->i);
      }
      Ref v = make(Kind::Tensor);
      v->tensor = std::move(t);
      return v;
    }
    case Fn::RebuildParameter: {
      if (a.size() != 3) err("_rebuild_parameter takes 3 arguments, got " + std::to_string(a.size()));
      if (a[0]->kind != Kind::Tensor) err("_rebuild_parameter: argument 1 is not a tensor");
      Ref v = make(Kind::Tensor);
      v->tensor = a[0]->tensor;
      return v;
    }
    case Fn::StorageType:
    case Fn::None: break;
  }
  err("pickle global " + quote(fn->s) + " is not callable");
}

std::vector<std::pair<std::string, PickledTensor>> Unpickler::run() {
  if (n_ > kMaxPickleBytes)
    fail(file_, entry_ + " is " + std::to_string(n_) + " bytes (limit " + std::to_string(kMaxPickleBytes) + ")");
  bool stopped = false;
  while (!stopped) {
    op_pos_ = pos_;
    if (pos_ >= n_) {
      op_ = 0;
      fail(file_, "truncated pickle: no STOP opcode before the end of " + entry_ + " (" + std::to_string(n_) + " bytes)");
    }
    op_ = d_[pos_++];
    switch (op_) {
      case 0x80: {  // PROTO
        const uint8_t v = *take(1);
        if (v < 2 || v > 5) err("unsupported pickle protocol " + std::to_string(v));
        break;
      }
      case 0x95: {  // FRAME: the whole pickle is in memory; only check the length
        const uint64_t len = rd64(take(8));
        if (len > n_ - pos_) err("frame of " + std::to_string(len) + " bytes runs past the end");
        break;
      }
      case '(':
        if (marks_.size() >= 4096) err("more than 4096 open MARKs");
        marks_.push_back(stack_.size());
        break;
      case '.': {
        if (!marks_.empty()) err("STOP with an open MARK");
        if (stack_.size() != 1) err("STOP with " + std::to_string(stack_.size()) + " objects on the stack (want 1)");
        stopped = true;
        break;
      }
      case '}': push(make(Kind::Dict)); break;
      case ']': push(make(Kind::List)); break;
      case ')': push(make(Kind::Tuple)); break;
      case 'N': push(make(Kind::None)); break;
      case 0x88:
      case 0x89: {
        Ref b = make(Kind::Bool);
        b->i = op_ == 0x88;
        push(b);
        break;
      }
      case 'K': push(make_int(*take(1))); break;
      case 'M': push(make_int(rd16(take(2)))); break;
      case 'J': push(make_int(int32_t(rd32(take(4))))); break;
      case 0x8a: {  // LONG1: little-endian two's complement
        const uint8_t len = *take(1);
        if (len > 8) err("LONG1 of " + std::to_string(len) + " bytes does not fit in 64 bits");
        const uint8_t* p = take(len);
        uint64_t u = 0;
        for (int k = len - 1; k >= 0; --k) u = (u << 8) | p[k];
        if (len > 0 && len < 8 && (p[len - 1] & 0x80u)) u |= ~uint64_t(0) << (8 * len);
        push(make_int(int64_t(u)));
        break;
      }
      case 'G': {  // BINFLOAT: big-endian double
        const uint8_t* p = take(8);
        uint64_t u = 0;
        for (int k = 0; k < 8; ++k) u = (u << 8) | p[k];
        Ref f = make(Kind::Float);
        std::memcpy(&f->f, &u, 8);
        push(f);
        break;
      }
      case 'X': push(str(rd32(take(4)))); break;
      case 0x8c: push(str(*take(1))); break;
      case 0x8d: {
        const uint64_t len = rd64(take(8));
        if (len > n_ - pos_) err("string of " + std::to_string(len) + " bytes runs past the end");
        push(str(size_t(len)));
        break;
      }
      case 'q': memo_put(*take(1)); break;
      case 'r': memo_put(rd32(take(4))); break;
      case 0x94: memo_put(memo_.size()); break;
      case 'h': push(memo_get(*take(1))); break;
      case 'j': push(memo_get(rd32(take(4)))); break;
      case 't': push(tuple(pop_mark())); break;
      case 0x85:
      case 0x86:
      case 0x87: {
        const size_t k = size_t(op_ - 0x84);
        std::vector<Ref> items(k);
        for (size_t j = k; j-- > 0;) items[j] = pop();
        push(tuple(std::move(items)));
        break;
      }
      case 'a': {
        Ref v = pop();
        Ref& l = top();
        mutable_check(*l, Kind::List);
        adopt(*l, v);
        l->items.push_back(std::move(v));
        break;
      }
      case 'e': {
        std::vector<Ref> items = pop_mark();
        Ref& l = top();
        mutable_check(*l, Kind::List);
        for (Ref& v : items) {
          adopt(*l, v);
          l->items.push_back(std::move(v));
        }
        break;
      }
      case 's': {
        Ref v = pop();
        Ref k = pop();
        Ref& d = top();
        mutable_check(*d, Kind::Dict);
        setitem(d, std::move(k), std::move(v));
        break;
      }
      case 'u': {
        std::vector<Ref> items = pop_mark();
        if (items.size() % 2) err("SETITEMS with an odd number of objects");
        Ref& d = top();
        mutable_check(*d, Kind::Dict);
        for (size_t k = 0; k < items.size(); k += 2) setitem(d, std::move(items[k]), std::move(items[k + 1]));
        break;
      }
      case 'c': {
        std::string module = read_line("module");
        std::string name = read_line("attribute");
        push(global(module, name));
        break;
      }
      case 0x93: {
        Ref name = pop();
        Ref module = pop();
        if (module->kind != Kind::Str || name->kind != Kind::Str) err("STACK_GLOBAL needs two str");
        push(global(module->s, name->s));
        break;
      }
      case 'Q': push(persistent(pop())); break;
      case 'R': {
        Ref args = pop();
        Ref fn = pop();
        push(reduce(fn, args));
        break;
      }
      case 'b': {
        Ref state = pop();
        const Ref& obj = top();
        // torch sets OrderedDict._metadata through BUILD: accepted and ignored.
        if (obj->kind != Kind::Dict) err("BUILD on " + a_kind(obj->kind) + " is not supported");
        if (state->kind != Kind::Dict && state->kind != Kind::None && state->kind != Kind::Tuple)
          err("BUILD with " + a_kind(state->kind) + " as state");
        break;
      }
      default: {
        const char* nm = opcode_name(op_);
        fail(file_, (nm ? "disallowed pickle opcode " + hex8(op_) + " (" + nm + ")" : "unknown pickle opcode " + hex8(op_)) +
                        " at offset " + std::to_string(op_pos_) + " in " + entry_);
      }
    }
  }

  const Ref root = stack_.back();
  if (root->kind != Kind::Dict)
    fail(file_, entry_ + " holds " + a_kind(root->kind) +
                    ", not a state dict (expected torch.save(model.state_dict()))");
  std::vector<std::pair<std::string, PickledTensor>> out;
  out.reserve(root->dict.size());
  std::unordered_set<std::string> seen;
  for (const auto& kv : root->dict) {
    if (kv.first->kind != Kind::Str)
      fail(file_, entry_ + ": state dict key is " + a_kind(kv.first->kind) + ", not a str");
    const std::string& key = kv.first->s;
    if (kv.second->kind != Kind::Tensor)
      fail(file_, entry_ + ": state dict entry " + quote(key) + " is " + a_kind(kv.second->kind) +
                      ", not a tensor (expected torch.save(model.state_dict()))");
    if (!seen.insert(key).second) fail(file_, entry_ + ": state dict key " + quote(key) + " appears twice");
    out.emplace_back(key, *kv.second->tensor);
  }
  return out;
}

}  // namespace

std::vector<std::pair<std::string, PickledTensor>> unpickle_state_dict(const uint8_t* data, size_t size,
                                                                       const std::string& entry,
                                                                       const std::string& file) {
  Unpickler u(data, size, entry, file);
  return u.run();
}

}  // namespace dvanet::detail
