// The datasets' default cameras and WRDE depth ranges (datasets.hpp; docs/design.md, "Default cameras and depth ranges").
#include <algorithm>
#include <cmath>
#include <vector>

#include "eval/datasets.hpp"

namespace dvanet::eval {

Camera default_camera(DatasetKind k) {
  switch (k) {
    case DatasetKind::Kitti2015:
    case DatasetKind::Kitti2012: return {719.0, 0.537, 0.0};
    case DatasetKind::Rsrd: return {1001.46, 0.1188, 0.0};
    case DatasetKind::SceneFlow: return {1050.0, 1.0, 0.0};
    case DatasetKind::Middlebury: return {};
  }
  return {};
}

DepthRange middlebury_depth_range(const std::vector<MiddleburyCalib>& scenes) {
  double zmin = INFINITY, zmax = 0;
  for (const auto& c : scenes) {
    const double fb = c.camera.focal * c.camera.baseline;
    if (!(fb > 0)) continue;
    double dmax = c.vmax, dmin = c.vmin;
    if (!(std::isfinite(dmax) && std::isfinite(dmin) && dmax > dmin)) {
      const double nd = c.ndisp > 0 ? c.ndisp : 256;
      dmax = nd;
      dmin = nd / 10.0;
    }
    const double a = fb / (dmax + c.camera.doffs), b = fb / (std::max(dmin, 0.1) + c.camera.doffs);
    if (!(a > 0 && b > a)) continue;
    zmin = std::min(zmin, a);
    zmax = std::max(zmax, b);
  }
  DepthRange r;
  if (!(zmax > zmin && std::isfinite(zmin))) return r;
  r.zmin = std::floor(zmin / 100.0) * 100.0;
  r.zmax = std::ceil(zmax / 100.0) * 100.0;
  static const double steps[] = {10, 20, 25, 50, 100, 200, 250, 500, 1000};
  r.res = 1000;
  for (double s : steps)
    if ((r.zmax - r.zmin) / s <= 60.0 + 1e-9) {
      r.res = s;
      break;
    }
  while ((r.zmax - r.zmin) / r.res > 60.0 + 1e-9) r.res *= 2;
  return r;
}

DepthRange default_depth_range(DatasetKind k, const std::vector<PairSpec>& pairs) {
  switch (k) {
    case DatasetKind::Kitti2015:
    case DatasetKind::Kitti2012: return {7.0, 50.0, 0.15};
    case DatasetKind::Rsrd: return {2.0, 8.0, 0.15};
    case DatasetKind::SceneFlow: return {};
    case DatasetKind::Middlebury: {
      std::vector<MiddleburyCalib> cs;
      for (const auto& p : pairs) {
        MiddleburyCalib c;
        c.camera = p.camera;
        c.ndisp = p.ndisp;
        c.vmin = p.vmin;
        c.vmax = p.vmax;
        cs.push_back(c);
      }
      return middlebury_depth_range(cs);
    }
  }
  return {};
}

}  // namespace dvanet::eval
