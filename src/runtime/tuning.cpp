#include "runtime/tuning.hpp"

#include <cctype>
#include <cstdlib>
#include <map>
#include <sstream>
#include <vector>

#include "dvanet/errors.hpp"
#include "runtime/memory_size.hpp"

namespace dvanet::rt {
namespace {

[[noreturn]] void bad(const std::string& path, int line, const std::string& what) {
  throw InputError("tuning file " + path + " line " + std::to_string(line) + ": " + what);
}

// The token as it can be printed: bytes outside printable ASCII as \xNN, at most 32 of them.
std::string printable(const std::string& s) {
  static const char* hexd = "0123456789abcdef";
  std::string o;
  for (size_t i = 0; i < s.size() && i < 32; ++i) {
    const unsigned char c = static_cast<unsigned char>(s[i]);
    if (c >= 0x20 && c < 0x7f) {
      o += char(c);
    } else {
      o += "\\x";
      o += hexd[c >> 4];
      o += hexd[c & 15];
    }
  }
  if (s.size() > 32) o += "...";
  return o;
}

// A decimal integer in [lo, hi]; anything else (signs, hex, overflow, trailing bytes) is refused.
int parse_int(const std::string& s, int lo, int hi, const std::string& path, int line, const std::string& key) {
  if (s.empty() || s.size() > 9)
    bad(path, line, key + ": '" + printable(s) + "' is not an integer in " + std::to_string(lo) + ".." + std::to_string(hi));
  for (char c : s)
    if (c < '0' || c > '9') bad(path, line, key + ": '" + printable(s) + "' is not an integer");
  long v = 0;
  if (!parse_integer(s, lo, hi, &v))
    bad(path, line, key + ": " + s + " is outside " + std::to_string(lo) + ".." + std::to_string(hi));
  return int(v);
}

bool one_of(int v, std::initializer_list<int> set) {
  for (int s : set)
    if (v == s) return true;
  return false;
}

constexpr size_t kMaxLayers = 256;

// `layer OP CIN COUT K S PATH [COB XB]` (tok[0] == "layer"); adds the entry to t.layers.
void parse_layer(const std::vector<std::string>& tok, Tuning& t, const std::string& path, int line, int version) {
  if (tok.size() < 7) bad(path, line, "layer takes OP CIN COUT K S PATH [COB XB [LW LC]]");
  const std::string& op = tok[1];
  if (op != "conv3d" && op != "deconv3d" && op != "conv2d")
    bad(path, line, "layer op '" + printable(op) + "' is not conv3d, deconv3d or conv2d");
  const int cin = parse_int(tok[2], 1, 4096, path, line, "layer CIN");
  const int cout = parse_int(tok[3], 1, 4096, path, line, "layer COUT");
  const int k = parse_int(tok[4], 1, 15, path, line, "layer K");
  const int s = parse_int(tok[5], 1, 2, path, line, "layer S");
  if (op == "conv3d" && k != 1 && k != 3) bad(path, line, "layer conv3d K must be 1 or 3");
  if (op == "deconv3d" && (k != 3 || s != 2)) bad(path, line, "layer deconv3d must have K 3 and S 2");
  if (op == "conv2d" && k % 2 == 0) bad(path, line, "layer conv2d K must be odd");
  const std::string& p = tok[6];
  LayerChoice c;
  if (p == "direct") {
    c.path = LayerPath::Direct;
  } else if (p == "winograd2") {
    c.path = LayerPath::Winograd2;
  } else if (p == "winograd4") {
    c.path = LayerPath::Winograd4;
  } else if (p == "winograd2-chunked") {
    c.path = LayerPath::Winograd2Chunked;
  } else if (p == "clblast") {
    c.path = LayerPath::CLBlast;
  } else {
    bad(path, line, "layer path '" + printable(p) +
                        "' is not direct, winograd2, winograd4, winograd2-chunked or clblast");
  }
  const bool wino = c.path == LayerPath::Winograd2 || c.path == LayerPath::Winograd4 ||
                    c.path == LayerPath::Winograd2Chunked;
  if (wino && !(op == "conv3d" && k == 3 && s == 1)) bad(path, line, "layer " + p + " needs conv3d K 3 S 1");
  if (op == "deconv3d" && c.path != LayerPath::Direct) bad(path, line, "layer deconv3d has only the direct path");
  const bool tiled = op != "conv2d" && c.path == LayerPath::Direct;
  const bool local = tiled && op == "conv3d" && tok.size() == 11;
  if (local && version < 3) bad(path, line, "layer local sizes LW LC need the header 'dvanet-cl tuning 3'");
  if (tok.size() != (local ? 11u : tiled ? 9u : 7u))
    bad(path, line, tiled ? "layer " + op + (op == "conv3d" ? " direct takes the tile COB XB [and the local size LW LC]"
                                                             : " direct takes the tile COB XB")
                          : "layer " + op + " " + p + " takes no tile");
  if (local) {
    c.lw = parse_int(tok[9], 1, 256, path, line, "layer LW");
    c.lc = parse_int(tok[10], 1, 64, path, line, "layer LC");
  }
  if (tiled) {
    c.cob = parse_int(tok[7], 1, 16, path, line, "layer COB");
    c.xb = parse_int(tok[8], 1, 32, path, line, "layer XB");
    if (!one_of(c.cob, op == "deconv3d" ? std::initializer_list<int>{4, 8, 16} : std::initializer_list<int>{1, 4, 8, 16}))
      bad(path, line, op == "deconv3d" ? "layer COB must be 4, 8 or 16" : "layer COB must be 1, 4, 8 or 16");
    if (op == "deconv3d" && c.xb % 2) bad(path, line, "layer deconv3d XB must be even");
  }
  const std::string key = layer_key(op.c_str(), cin, cout, k, s);
  if (t.layers.count(key)) bad(path, line, "layer " + key + " appears twice");
  if (t.layers.size() >= kMaxLayers) bad(path, line, "more than " + std::to_string(kMaxLayers) + " layer lines");
  t.layers[key] = c;
}

}  // namespace

const char* to_string(LayerPath p) {
  switch (p) {
    case LayerPath::Direct: return "direct";
    case LayerPath::Winograd2: return "winograd2";
    case LayerPath::Winograd4: return "winograd4";
    case LayerPath::Winograd2Chunked: return "winograd2-chunked";
    case LayerPath::CLBlast: return "clblast";
  }
  return "?";
}

std::string layer_key(const char* op, int cin, int cout, int k, int stride) {
  return std::string(op) + " " + std::to_string(cin) + " " + std::to_string(cout) + " " + std::to_string(k) + " " +
         std::to_string(stride);
}

const LayerChoice* find_layer(const Tuning& t, bool is_cpu, const std::string& key) {
  if (t.layers.empty() && !t.use_builtin) return nullptr;
  const auto& table = t.layers.empty() ? builtin_layers(is_cpu) : t.layers;
  const auto it = table.find(key);
  return it == table.end() ? nullptr : &it->second;
}

Tuning parse_tuning(const std::string& text, const std::string& path) {
  if (text.size() > (1u << 16)) throw InputError("tuning file " + path + " is larger than 64 KB");
  Tuning t;
  t.source = path;
  std::istringstream in(text);
  std::string raw;
  int line = 0;
  bool header = false;
  int version = 0;
  while (std::getline(in, raw)) {
    ++line;
    for (char c : raw)
      if (static_cast<unsigned char>(c) < 0x20 && c != '\t' && c != '\r') bad(path, line, "control byte in the file");
    const auto hash = raw.find('#');
    std::istringstream ls(hash == std::string::npos ? raw : raw.substr(0, hash));
    std::vector<std::string> tok;
    for (std::string w; ls >> w;) tok.push_back(w);
    if (tok.empty()) continue;
    if (!header) {
      if (tok.size() != 3 || tok[0] != "dvanet-cl" || tok[1] != "tuning" || (tok[2] != "1" && tok[2] != "2" && tok[2] != "3"))
        bad(path, line, "expected the header 'dvanet-cl tuning 3' (or 2, 1)");
      header = true;
      version = tok[2][0] - '0';
      continue;
    }
    const std::string& key = tok[0];
    auto need = [&](size_t n) {
      if (tok.size() != n + 1) bad(path, line, key + " takes " + std::to_string(n) + " value(s)");
    };
    if (key == "conv3d_tile") {
      need(2);
      t.conv3d_cob = parse_int(tok[1], 1, 16, path, line, key);
      t.conv3d_xb = parse_int(tok[2], 1, 32, path, line, key);
      if (!one_of(t.conv3d_cob, {4, 8, 16})) bad(path, line, "conv3d_tile COB must be 4, 8 or 16");
      if (t.conv3d_xb % 2) bad(path, line, "conv3d_tile XB must be even (deconv3d shares the tile)");
    } else if (key == "conv2d_dense" || key == "conv2d_pointwise") {
      need(2);
      const int vw = parse_int(tok[1], 1, 8, path, line, key), xv = parse_int(tok[2], 1, 8, path, line, key);
      if (!one_of(vw, {1, 4, 8})) bad(path, line, key + " VW must be 1, 4 or 8");
      (key == "conv2d_dense" ? t.conv2d_dense_vw : t.conv2d_pw_vw) = vw;
      (key == "conv2d_dense" ? t.conv2d_dense_xv : t.conv2d_pw_xv) = xv;
    } else if (key == "winograd_lws") {
      need(1);
      t.winograd_lws = parse_int(tok[1], 1, 1024, path, line, key);
      if (t.winograd_lws & (t.winograd_lws - 1)) bad(path, line, "winograd_lws must be a power of two");
    } else if (key == "clblast_xgemm") {
      if (tok.size() < 2) bad(path, line, "clblast_xgemm needs KEY=VALUE pairs");
      for (size_t i = 1; i < tok.size(); ++i) {
        const auto eq = tok[i].find('=');
        if (eq == std::string::npos || eq == 0 || eq > 16) bad(path, line, "'" + printable(tok[i]) + "' is not KEY=VALUE");
        const std::string k = tok[i].substr(0, eq);
        for (char c : k)
          if (!(std::isupper(static_cast<unsigned char>(c)) || std::isdigit(static_cast<unsigned char>(c)) || c == '_'))
            bad(path, line, "CLBlast parameter name '" + printable(k) + "' is not [A-Z0-9_]");
        t.clblast_xgemm[k] = size_t(parse_int(tok[i].substr(eq + 1), 0, 4096, path, line, k));
      }
    } else if (key == "layer") {
      if (version < 2) bad(path, line, "layer lines need the header 'dvanet-cl tuning 2'");
      parse_layer(tok, t, path, line, version);
    } else {
      bad(path, line, "unknown setting '" + printable(key) + "'");
    }
  }
  if (!header) throw InputError("tuning file " + path + " is empty (no 'dvanet-cl tuning 2' header)");
  return t;
}

std::unordered_map<std::string, size_t> clblast_tuner_best(const std::string& text, const std::string& path) {
  if (text.size() > (size_t(16) << 20)) throw InputError("CLBlast tuner output " + path + " is larger than 16 MB");
  std::unordered_map<std::string, size_t> best;
  double best_time = 1e300;
  auto skip_ws = [&](size_t i) {
    while (i < text.size() && (text[i] == ' ' || text[i] == '\n' || text[i] == '\r' || text[i] == '\t')) ++i;
    return i;
  };
  for (size_t pos = text.find("\"time\":"); pos != std::string::npos; pos = text.find("\"time\":", pos + 1)) {
    size_t i = skip_ws(pos + 7);
    size_t j = i;
    while (j < text.size() && j - i < 32 && (std::isdigit(static_cast<unsigned char>(text[j])) || text[j] == '.' ||
                                             text[j] == 'e' || text[j] == 'E' || text[j] == '+' || text[j] == '-'))
      ++j;
    if (j == i) continue;
    char* end = nullptr;
    const std::string num = text.substr(i, j - i);
    const double t = std::strtod(num.c_str(), &end);
    if (end != num.c_str() + num.size() || !(t > 0) || t >= best_time) continue;
    i = skip_ws(j);
    if (i < text.size() && text[i] == ',') i = skip_ws(i + 1);
    static const std::string kp = "\"parameters\":";
    if (text.compare(i, kp.size(), kp) != 0) continue;
    i = skip_ws(i + kp.size());
    if (i >= text.size() || text[i] != '{') continue;
    const size_t close = text.find('}', i);
    if (close == std::string::npos || close - i > 4096) continue;
    std::unordered_map<std::string, size_t> p;
    bool ok = true;
    size_t k = i + 1;
    while (ok) {
      k = skip_ws(k);
      if (k >= close) break;
      if (text[k] != '"') { ok = false; break; }
      const size_t q = text.find('"', k + 1);
      if (q == std::string::npos || q > close || q - k - 1 == 0 || q - k - 1 > 16) { ok = false; break; }
      const std::string key = text.substr(k + 1, q - k - 1);
      for (char c : key)
        if (!(std::isupper(static_cast<unsigned char>(c)) || std::isdigit(static_cast<unsigned char>(c)) || c == '_')) ok = false;
      k = skip_ws(q + 1);
      if (!ok || k >= close || text[k] != ':') { ok = false; break; }
      k = skip_ws(k + 1);
      size_t v = 0, digits = 0;
      while (k < close && std::isdigit(static_cast<unsigned char>(text[k])) && digits < 7) v = v * 10 + size_t(text[k++] - '0'), ++digits;
      if (digits == 0 || (k < close && std::isdigit(static_cast<unsigned char>(text[k])))) { ok = false; break; }
      p[key] = v;
      k = skip_ws(k);
      if (k < close && text[k] == ',') ++k;
    }
    if (!ok || p.empty()) continue;
    p.erase("PRECISION");
    best = p;
    best_time = t;
  }
  if (best.empty()) throw InputError("no tuning result (\"time\" with \"parameters\") found in CLBlast tuner output " + path);
  return best;
}

std::string format_tuning(const Tuning& t, const std::string& comment) {
  std::ostringstream o;
  bool local = false;  // version 3 only where a layer line carries a local size
  for (const auto& kv : t.layers) local = local || kv.second.lw;
  o << "dvanet-cl tuning " << (local ? 3 : 2) << "\n";
  std::istringstream c(comment);
  for (std::string l; std::getline(c, l);) o << "# " << l << "\n";
  if (t.conv3d_cob) o << "conv3d_tile " << t.conv3d_cob << " " << t.conv3d_xb << "\n";
  if (t.conv2d_dense_vw) o << "conv2d_dense " << t.conv2d_dense_vw << " " << t.conv2d_dense_xv << "\n";
  if (t.conv2d_pw_vw) o << "conv2d_pointwise " << t.conv2d_pw_vw << " " << t.conv2d_pw_xv << "\n";
  if (t.winograd_lws) o << "winograd_lws " << t.winograd_lws << "\n";
  if (!t.clblast_xgemm.empty()) {
    const std::map<std::string, size_t> sorted(t.clblast_xgemm.begin(), t.clblast_xgemm.end());
    o << "clblast_xgemm";
    for (const auto& kv : sorted) o << " " << kv.first << "=" << kv.second;
    o << "\n";
  }
  for (const auto& [key, c] : t.layers) {
    o << "layer " << key << " " << to_string(c.path);
    if (c.path == LayerPath::Direct && key.rfind("conv2d ", 0) != 0) {
      o << " " << c.cob << " " << c.xb;
      if (c.lw && key.rfind("conv3d ", 0) == 0) o << " " << c.lw << " " << c.lc;
    }
    o << "\n";
  }
  return o.str();
}

}  // namespace dvanet::rt

namespace dvanet::rt {

// The built-in per-layer tables (devices without a tuned `layer` line), from `dvanet_tune --device D`
// (256x512 / 192, median of 3) on 2026-12-18, Intel(R) Xeon(R) Processor, 2 cores shared with other
// builds (noisy): PoCL 3.1 (P) and Intel's OpenCL CPU runtime 2026.2 (I), ms per layer:
//   conv3d 32 32 3 1    P winograd2 144 / F(4) 183 / direct 16x8 201 / clblast >1726
//                       I winograd2 560 / F(4) 502 / direct 16x6 310 / clblast >10235   -> they disagree
//   conv3d 64 64 3 1    P F(4) 67 / winograd2 70 / direct 82;  I winograd2 110 / direct 132 (F(4) does not fit)
//   conv3d 128 128 3 1  P F(4) 25 / winograd2 33 / direct 66;  I chunked F(2) 115 / direct 136 (F(2) does not fit)
//   conv3d 32 1 3 1     P direct 1x16 29 / 1x8 30 / winograd2 48;  I direct 4x8 156 / 1x8 159 / winograd2 355
//   conv3d s2, 1x1x1 and deconv3d: direct on both (CLBlast 4-15x slower), best tile 16x8 (P) vs 16x4 / 16x6 (I)
//   conv2d, all 13 classes: direct on both (CLBlast 2-35x slower; e.g. 32 32 7 1 P 363 vs 12904 ms)
// The CPU table holds what both runtimes agree on: direct for every 2D layer and for the 32 -> 1
// classifiers (entries without a tile, cob 0, keep the global/default tile). The 64- and 128-channel
// 3x3x3 layers also agree (the Winograd family; F(4) is left to a tuned, fixture-checked table) and
// are left to the launcher's rule, which gives exactly that (F(2), chunked where the block does not
// fit: Intel) and keeps DVANET_WINOGRAD_M working for them. Where the runtimes disagree (32 -> 32
// 3x3x3: Winograd on PoCL, direct on Intel; the tiles) the rule stays and dvanet_tune decides per
// device. GPU: empty (no GPU has been measured here; the launchers' rules).
const std::map<std::string, LayerChoice>& builtin_layers(bool is_cpu) {
  static const std::map<std::string, LayerChoice> cpu = [] {
    std::map<std::string, LayerChoice> t;
    const LayerChoice direct{LayerPath::Direct, 0, 0};
    t[layer_key("conv3d", 32, 1, 3, 1)] = direct;
    for (const auto& c : {std::pair<int, int>{32, 32}, {32, 192}, {192, 64}, {64, 384}, {384, 128}, {128, 768},
                          {768, 128}, {384, 64}, {384, 32}, {192, 32}})
      t[layer_key("conv2d", c.first, c.second, 1, 1)] = direct;
    t[layer_key("conv2d", 3, 32, 9, 1)] = direct;
    t[layer_key("conv2d", 32, 32, 7, 1)] = direct;
    t[layer_key("conv2d", 32, 32, 5, 1)] = direct;
    return t;
  }();
  static const std::map<std::string, LayerChoice> gpu;
  return is_cpu ? cpu : gpu;
}

}  // namespace dvanet::rt
