// Middlebury 2014 calib.txt:
//   cam0=[3979.911 0 1244.772; 0 3979.911 1019.507; 0 0 1]
//   cam1=[3979.911 0 1369.115; 0 3979.911 1019.507; 0 0 1]
//   doffs=124.343
//   baseline=193.001
//   width=2964
//   height=1988
//   ndisp=270
// Required: cam0 and baseline. doffs defaults to cam1's cx - cam0's cx when cam1 is given, else 0.
// Other keys (isint, vmin, vmax, dyavg, dymax, ...) are ignored.
#pragma once
#include <string>

namespace dvanet::io {

struct Calib {
  double focal = 0;      // cam0's f (pixels)
  double cx = 0, cy = 0; // cam0's principal point (pixels)
  double doffs = 0;      // x difference of the principal points (pixels)
  double baseline = 0;   // in the unit the depth will be in (Middlebury: mm)
  int width = 0, height = 0, ndisp = 0;  // 0 when absent
  bool has_principal_point = false;
};

// Parses the text of a calib.txt; throws InputError naming `name`, the line and the key.
Calib parse_calib(const std::string& text, const std::string& name);
Calib read_calib(const std::string& path);

}  // namespace dvanet::io
