#include "io/filestorage.hpp"

#include <cctype>
#include <string>

#include "dvanet/errors.hpp"

namespace dvanet::io {

const FsNode* FsNode::find(const std::string& key) const {
  if (kind != Map) return nullptr;
  for (const auto& e : entries)
    if (e.first == key) return &e.second;
  return nullptr;
}

namespace {

bool key_char(char c) { return std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.'; }

struct Err {
  const std::string& name;
  [[noreturn]] void at(int line, const std::string& what) const {
    throw InputError(name + ":" + std::to_string(line) + ": " + what);
  }
};

// A scalar's text: quotes removed.
std::string unquote(const std::string& s, int line, const Err& err) {
  if (!s.empty() && (s[0] == '"' || s[0] == '\'')) {
    if (s.size() < 2 || s.back() != s[0]) err.at(line, "a quoted string that does not end");
    return s.substr(1, s.size() - 2);
  }
  return s;
}

void add_entry(FsNode& map, const std::string& key, FsNode value, int line, const Err& err) {
  if (map.entries.size() >= 4096) err.at(line, "more than 4096 keys in one map");  // keeps find() cheap
  if (map.find(key)) err.at(line, key + ": given twice");
  map.entries.emplace_back(key, std::move(value));
}

// ------------------------------------------------------------------------------------------ YAML

// "[ a, b, c ]" (the brackets included) -> the items.
FsNode flow_seq(const std::string& s, int line, const Err& err) {
  FsNode n;
  n.kind = FsNode::Seq;
  n.line = line;
  const std::string inner = s.substr(1, s.size() - 2);
  if (inner.find_first_of("[]{}") != std::string::npos) err.at(line, "nested sequences or maps are not supported");
  if (trim(inner).empty()) return n;
  size_t a = 0;
  while (true) {
    const size_t b = inner.find(',', a);
    const std::string item = trim(inner.substr(a, b == std::string::npos ? std::string::npos : b - a));
    if (item.empty()) err.at(line, "an empty item in a sequence");
    n.items.push_back(unquote(item, line, err));
    if (b == std::string::npos) break;
    a = b + 1;
  }
  return n;
}

FsNode parse_yaml(const std::string& text, const Err& err) {
  FsNode root;
  root.kind = FsNode::Map;
  root.line = 1;
  FsNode* block = nullptr;   // the map that indented lines belong to
  std::string pending;       // a flow sequence not closed yet
  int pending_line = 0;
  std::string pending_key;
  FsNode* pending_into = nullptr;
  size_t pos = 0;
  int lineno = 0;
  while (pos <= text.size()) {
    const size_t nl = text.find('\n', pos);
    std::string raw = text.substr(pos, nl == std::string::npos ? std::string::npos : nl - pos);
    pos = nl == std::string::npos ? text.size() + 1 : nl + 1;
    ++lineno;
    // comments: '#' outside quotes, at the start or after a blank
    bool quoted = false;
    char q = 0;
    for (size_t i = 0; i < raw.size(); ++i) {
      if (quoted) {
        if (raw[i] == q) quoted = false;
      } else if (raw[i] == '"' || raw[i] == '\'') {
        quoted = true;
        q = raw[i];
      } else if (raw[i] == '#' && (i == 0 || raw[i - 1] == ' ' || raw[i - 1] == '\t')) {
        raw.resize(i);
        break;
      }
    }
    if (const size_t k = raw.find_first_not_of(' '); k != std::string::npos && raw[k] == '\t')
      err.at(lineno, "a tab in the indentation (YAML indents with spaces)");
    const std::string line = trim(raw);
    if (!pending.empty()) {  // inside a multi-line flow sequence
      pending += " " + line;
      if (line.find(']') == std::string::npos) continue;
      if (pending.back() != ']') err.at(lineno, "text after the end of a sequence");
      add_entry(*pending_into, pending_key, flow_seq(pending, pending_line, err), pending_line, err);
      pending.clear();
      continue;
    }
    if (line.empty()) continue;
    if (raw[0] != ' ' && (line.rfind("%YAML", 0) == 0 || line == "---" || line == "...")) continue;
    if (line[0] == '-') err.at(lineno, "block sequences ('- item') are not supported: write [a, b, ...]");
    const size_t colon = line.find(':');
    if (colon == std::string::npos || colon == 0 || (colon + 1 < line.size() && line[colon + 1] != ' '))
      err.at(lineno, "expected 'key: value', got '" + line.substr(0, 40) + "'");
    const std::string key = line.substr(0, colon);
    for (char c : key)
      if (!key_char(c)) err.at(lineno, "'" + key.substr(0, 40) + "' is not a key name");
    std::string value = trim(line.substr(colon + 1));
    const bool indented = raw[0] == ' ';
    FsNode* into = &root;
    if (indented) {
      if (!block) err.at(lineno, key + ": an indented line outside a map");
      into = block;
    } else {
      block = nullptr;
    }
    if (!value.empty() && value[0] == '!') {  // a tag: !!opencv-matrix
      const size_t sp = value.find(' ');
      value = sp == std::string::npos ? "" : trim(value.substr(sp));
      if (!value.empty()) err.at(lineno, key + ": text after the tag");
    }
    if (value.empty()) {
      if (indented) err.at(lineno, key + ": maps inside maps are not supported");
      FsNode m;
      m.kind = FsNode::Map;
      m.line = lineno;
      add_entry(root, key, std::move(m), lineno, err);
      block = &root.entries.back().second;
      continue;
    }
    if (value[0] == '{') err.at(lineno, key + ": flow maps {...} are not supported");
    if (value[0] == '[') {
      if (value.find(']') == std::string::npos) {
        pending = value;
        pending_line = lineno;
        pending_key = key;
        pending_into = into;
        continue;
      }
      if (value.back() != ']') err.at(lineno, key + ": text after the end of a sequence");
      add_entry(*into, key, flow_seq(value, lineno, err), lineno, err);
      continue;
    }
    FsNode s;
    s.line = lineno;
    s.text = unquote(value, lineno, err);
    add_entry(*into, key, std::move(s), lineno, err);
  }
  if (!pending.empty()) err.at(pending_line, pending_key + ": a sequence '[' that does not end");
  return root;
}

// ------------------------------------------------------------------------------------------- XML

struct XmlReader {
  const std::string& t;
  const Err& err;
  size_t i = 0;
  int line = 1;

  void advance(size_t to) {
    for (; i < to && i < t.size(); ++i)
      if (t[i] == '\n') ++line;
  }
  void skip_space() {
    size_t j = i;
    while (j < t.size() && std::isspace(static_cast<unsigned char>(t[j]))) ++j;
    advance(j);
  }
  // Skips <?...?> and <!--...--> at i; true when one was skipped.
  bool skip_misc() {
    const char* ends[][2] = {{"<?", "?>"}, {"<!--", "-->"}};
    for (const auto& e : ends)
      if (t.compare(i, std::string(e[0]).size(), e[0]) == 0) {
        const size_t end = t.find(e[1], i);
        if (end == std::string::npos) err.at(line, std::string("a '") + e[0] + "' that does not end");
        advance(end + std::string(e[1]).size());
        return true;
      }
    return false;
  }
  // At '<': the tag's name; *closing for "</name>", *empty for "<name/>". Attributes are skipped.
  std::string tag(bool* closing, bool* empty) {
    const int at = line;
    size_t j = i + 1;
    *closing = j < t.size() && t[j] == '/';
    if (*closing) ++j;
    const size_t n0 = j;
    while (j < t.size() && key_char(t[j])) ++j;
    const std::string name = t.substr(n0, j - n0);
    if (name.empty()) err.at(at, "a tag without a name");
    while (j < t.size() && t[j] != '>') {
      if (t[j] == '<') err.at(at, "'<' inside the tag <" + name + ">");
      if (t[j] == '"' || t[j] == '\'') {
        const size_t e = t.find(t[j], j + 1);
        if (e == std::string::npos) err.at(at, "a quoted attribute that does not end in <" + name + ">");
        j = e;
      }
      ++j;
    }
    if (j >= t.size()) err.at(at, "the tag <" + name + " does not end");
    *empty = !*closing && t[j - 1] == '/';
    advance(j + 1);
    return name;
  }
  // Text up to the next '<' (trimmed).
  std::string text() {
    const size_t e = t.find('<', i);
    const std::string s = t.substr(i, e == std::string::npos ? std::string::npos : e - i);
    advance(e == std::string::npos ? t.size() : e);
    return trim(s);
  }
  // The content of element `name` (its opening tag read) up to its closing tag; depth 1 or 2.
  FsNode element(const std::string& name, int depth) {
    FsNode n;
    n.line = line;
    std::string txt;
    while (true) {
      txt += " " + text();
      if (i >= t.size()) err.at(n.line, "<" + name + "> does not end");
      if (skip_misc()) continue;
      bool closing, empty;
      const int at = line;
      const std::string child = tag(&closing, &empty);
      if (closing) {
        if (child != name) err.at(at, "</" + child + "> closes <" + name + ">");
        break;
      }
      if (depth >= 2) err.at(at, "<" + child + ">: too deeply nested");
      if (!trim(txt).empty()) err.at(at, "<" + name + "> mixes text and elements");
      n.kind = FsNode::Map;
      FsNode c = empty ? FsNode{} : element(child, depth + 1);
      c.line = at;
      add_entry(n, child, std::move(c), at, err);
    }
    if (n.kind == FsNode::Map) return n;
    std::vector<std::string> tokens;
    size_t a = 0;
    const std::string s = trim(txt);
    while (a < s.size()) {
      while (a < s.size() && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
      size_t b = a;
      if (b < s.size() && s[b] == '"') {
        b = s.find('"', b + 1);
        if (b == std::string::npos) err.at(n.line, "<" + name + ">: a quoted string that does not end");
        ++b;
      } else {
        while (b < s.size() && !std::isspace(static_cast<unsigned char>(s[b]))) ++b;
      }
      if (b > a) tokens.push_back(unquote(s.substr(a, b - a), n.line, err));
      a = b;
    }
    if (tokens.size() == 1) {
      n.text = tokens[0];
    } else {
      n.kind = FsNode::Seq;
      n.items = std::move(tokens);
    }
    return n;
  }

  FsNode document() {
    while (true) {
      skip_space();
      if (i >= t.size()) err.at(line, "no <opencv_storage> element");
      if (!skip_misc()) break;
    }
    if (t[i] != '<') err.at(line, "text before <opencv_storage>");
    bool closing, empty;
    const int at = line;
    const std::string root = tag(&closing, &empty);
    if (closing || root != "opencv_storage") err.at(at, "the root element is <" + root + ">, not <opencv_storage>");
    FsNode top;
    top.kind = FsNode::Map;
    top.line = at;
    if (!empty) {
      while (true) {
        if (!text().empty()) err.at(line, "text directly inside <opencv_storage>");
        if (i >= t.size()) err.at(at, "<opencv_storage> does not end");
        if (skip_misc()) continue;
        bool cl, em;
        const int l = line;
        const std::string key = tag(&cl, &em);
        if (cl) {
          if (key != "opencv_storage") err.at(l, "</" + key + "> closes <opencv_storage>");
          break;
        }
        FsNode v = em ? FsNode{} : element(key, 1);
        v.line = l;
        add_entry(top, key, std::move(v), l, err);
      }
    }
    while (true) {
      skip_space();
      if (i >= t.size()) break;
      if (!skip_misc()) err.at(line, "text after </opencv_storage>");
    }
    return top;
  }
};

}  // namespace

FsNode parse_filestorage(const std::string& text, const std::string& name) {
  const Err err{name};
  const size_t first = text.find_first_not_of(" \t\r\n");
  if (first != std::string::npos && text[first] == '<') {
    XmlReader r{text, err};
    return r.document();
  }
  if (first != std::string::npos && text[first] == '{') err.at(1, "JSON FileStorage files are not supported: use YAML or XML");
  return parse_yaml(text, err);
}

}  // namespace dvanet::io
