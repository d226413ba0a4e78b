#include "io/calib.hpp"

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <sstream>
#include <vector>

#include "dvanet/errors.hpp"
#include "io/filestorage.hpp"  // trim

namespace dvanet::io {

namespace {

struct Ctx {
  const std::string& name;
  int line;
  std::string key;
  [[noreturn]] void fail(const std::string& what) const {
    throw InputError(name + ":" + std::to_string(line) + ": " + key + ": " + what);
  }
};

double number(const std::string& s, const Ctx& c) {
  const std::string t = trim(s);
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(t.c_str(), &end);
  if (t.empty() || end != t.c_str() + t.size() || errno == ERANGE || !std::isfinite(v)) c.fail("'" + t + "' is not a number");
  return v;
}

int integer(const std::string& s, const Ctx& c) {
  const double v = number(s, c);
  if (v != std::floor(v) || v < 0 || v > 1e9) c.fail("'" + trim(s) + "' is not a non-negative integer");
  return int(v);
}

// "[f 0 cx; 0 f cy; 0 0 1]" -> 9 numbers, row-major.
std::vector<double> matrix3(const std::string& s, const Ctx& c) {
  const std::string t = trim(s);
  const char* form = "must be a 3x3 matrix [f 0 cx; 0 f cy; 0 0 1]";
  if (t.size() < 2 || t.front() != '[' || t.back() != ']') c.fail(std::string(form) + ", got '" + t + "'");
  std::vector<double> m;
  int rows = 0;
  std::stringstream rs(t.substr(1, t.size() - 2));
  std::string row;
  while (std::getline(rs, row, ';')) {
    ++rows;
    std::istringstream es(row);
    std::string e;
    int cols = 0;
    while (es >> e) {
      m.push_back(number(e, c));
      ++cols;
    }
    if (cols != 3) c.fail(std::string(form) + ": row " + std::to_string(rows) + " has " + std::to_string(cols) + " values");
  }
  if (rows != 3) c.fail(std::string(form) + ": " + std::to_string(rows) + " rows");
  return m;
}

}  // namespace

Calib parse_calib(const std::string& text, const std::string& name) {
  Calib cal;
  bool have_cam0 = false, have_baseline = false, have_doffs = false, have_cam1 = false;
  double cx1 = 0;
  std::istringstream in(text);
  std::string raw;
  int lineno = 0;
  while (std::getline(in, raw)) {
    ++lineno;
    const std::string line = trim(raw);
    if (line.empty() || line[0] == '#') continue;
    const size_t eq = line.find('=');
    Ctx c{name, lineno, ""};
    if (eq == std::string::npos) {
      c.key = "'" + line.substr(0, 40) + "'";
      c.fail("expected key=value");
    }
    c.key = trim(line.substr(0, eq));
    const std::string val = line.substr(eq + 1);
    if (c.key == "cam0" || c.key == "cam1") {
      const auto m = matrix3(val, c);
      if (!(m[0] > 0) || !(m[4] > 0)) c.fail("the focal length must be positive");
      if (m[6] != 0 || m[7] != 0 || m[8] != 1) c.fail("the last row must be 0 0 1");
      if (c.key == "cam0") {
        cal.focal = m[0];
        cal.cx = m[2];
        cal.cy = m[5];
        cal.has_principal_point = true;
        have_cam0 = true;
      } else {
        cx1 = m[2];
        have_cam1 = true;
      }
    } else if (c.key == "doffs") {
      cal.doffs = number(val, c);
      have_doffs = true;
    } else if (c.key == "baseline") {
      cal.baseline = number(val, c);
      if (!(cal.baseline > 0)) c.fail("must be positive");
      have_baseline = true;
    } else if (c.key == "width") {
      cal.width = integer(val, c);
    } else if (c.key == "height") {
      cal.height = integer(val, c);
    } else if (c.key == "ndisp") {
      cal.ndisp = integer(val, c);
    }
    // other keys are ignored
  }
  if (!have_cam0) throw InputError(name + ": no cam0=[f 0 cx; 0 f cy; 0 0 1] line (Middlebury calib.txt expected)");
  if (!have_baseline) throw InputError(name + ": no baseline= line (Middlebury calib.txt expected)");
  if (!have_doffs && have_cam1) {
    cal.doffs = cx1 - cal.cx;
    if (!std::isfinite(cal.doffs))  // e.g. cx values of +-1e308: their difference overflows
      throw InputError(name + ": doffs = cam1 cx - cam0 cx is not finite (" + std::to_string(cx1) + " - " +
                       std::to_string(cal.cx) + ")");
  }
  return cal;
}

Calib read_calib(const std::string& path) {
  std::ifstream f(path, std::ios::binary);
  if (!f) throw InputError(path + ": cannot open calibration file: " + std::strerror(errno));
  const std::string text((std::istreambuf_iterator<char>(f)), std::istreambuf_iterator<char>());
  return parse_calib(text, path);
}

}  // namespace dvanet::io
