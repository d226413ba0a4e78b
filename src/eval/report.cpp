// dvanet_eval's results (see report.hpp): the printed report, the JSON file and the WRDE plot.
#include "eval/report.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>

#include "eval/plot.hpp"
#include "io/outputs.hpp"

namespace dvanet::eval {
namespace dm = dvanet::metrics;

namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// ---- JSON: a small writer of the fixed layout of --json (numbers as %.17g, non-finite as null)

std::string json_num(double v) {
  if (!std::isfinite(v)) return "null";
  char b[64];
  std::snprintf(b, sizeof b, "%.17g", v);
  return b;
}

std::string json_str(const std::string& s) {
  std::string o = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') o += '\\', o += c;
    else if (static_cast<unsigned char>(c) < 0x20) {
      char b[8];
      std::snprintf(b, sizeof b, "\\u%04x", c);
      o += b;
    } else o += c;
  }
  return o + "\"";
}

using Entries = std::vector<std::pair<std::string, std::string>>;

std::string render(const Entries& e, const std::string& indent) {
  std::string o = "{\n";
  for (size_t i = 0; i < e.size(); ++i)
    o += indent + "  " + json_str(e[i].first) + ": " + e[i].second + (i + 1 < e.size() ? ",\n" : "\n");
  return o + indent + "}";
}

Entries method_entries(const MethodState& m) {
  const dm::DisparityMetrics d = m.disp.mean();
  const dm::DisparityMetrics p = m.disp.pooled();
  dm::WrdeResult w;
  if (m.wrde) w = m.wrde->result();
  Entries e;
  e.push_back({"method", json_str(m.spec.label)});
  if (!m.skipped.empty()) e.push_back({"skipped", json_str(m.skipped)});
  e.push_back({"epe", json_num(d.epe)});
  e.push_back({"bad1", json_num(d.bad1)});
  e.push_back({"bad2", json_num(d.bad2)});
  e.push_back({"bad3", json_num(d.bad3)});
  e.push_back({"bad4", json_num(d.bad4)});
  e.push_back({"d1", json_num(d.d1)});
  e.push_back({"wrde", json_num(w.wrde)});
  e.push_back({"wrde_near", json_num(w.near)});
  e.push_back({"wrde_medium", json_num(w.medium)});
  e.push_back({"wrde_far", json_num(w.far)});
  std::string c = "[";
  bool first = true;
  for (const auto& b : w.bins) {
    if (!b.kept) continue;
    c += std::string(first ? "" : ", ") + "{\"z\": " + json_num(b.z_centre) + ", \"rel_err\": " + json_num(b.rel_err()) +
         ", \"images\": " + std::to_string(b.images) + ", \"segment\": " +
         json_str(b.segment == 0 ? "near" : b.segment == 1 ? "medium" : "far") + ", \"weight\": " + json_num(b.weight) +
         "}";
    first = false;
  }
  e.push_back({"curve", c + "]"});
  e.push_back({"pairs", std::to_string(m.pairs)});
  e.push_back({"valid_pixels", std::to_string(d.valid_pixels)});
  e.push_back({"skipped_pairs", std::to_string(m.disp.skipped())});
  e.push_back({"wrde_images", std::to_string(w.images)});
  e.push_back({"wrde_kept_bins", std::to_string(w.kept_bins)});
  e.push_back({"ms_per_pair", json_num(m.pairs ? m.ms / m.pairs : kNaN)});
  e.push_back({"filled_fraction", json_num(m.pixels ? double(m.filled) / double(m.pixels) : kNaN)});
  e.push_back({"pooled", "{\"epe\": " + json_num(p.epe) + ", \"bad1\": " + json_num(p.bad1) + ", \"bad2\": " +
                             json_num(p.bad2) + ", \"bad3\": " + json_num(p.bad3) + ", \"bad4\": " + json_num(p.bad4) +
                             ", \"d1\": " + json_num(p.d1) + ", \"valid_pixels\": " + std::to_string(p.valid_pixels) +
                             "}"});
  return e;
}

// ---- text and plot

void print_table(const Run& run) {
  std::printf("\n%-12s %6s %11s %9s %8s %8s %8s %8s %8s %8s %8s %8s %8s %9s\n", "method", "pairs", "valid px",
              "EPE px", ">1px %", ">2px %", ">3px %", ">4px %", "D1 %", "WRDE %", "near %", "medium %", "far %",
              "ms/pair");
  for (const auto& m : run.methods) {
    if (!m.skipped.empty()) {
      std::printf("%-12s skipped: %s\n", m.spec.label.c_str(), m.skipped.c_str());
      continue;
    }
    const dm::DisparityMetrics d = m.disp.mean();
    dm::WrdeResult w;
    if (m.wrde) w = m.wrde->result();
    std::printf("%-12s %6d %11llu %9s %8s %8s %8s %8s %8s %8s %8s %8s %8s %9s\n", m.spec.label.c_str(), m.pairs,
                static_cast<unsigned long long>(d.valid_pixels), fmt("%.4f", d.epe).c_str(),
                fmt("%.3f", 100 * d.bad1).c_str(), fmt("%.3f", 100 * d.bad2).c_str(), fmt("%.3f", 100 * d.bad3).c_str(),
                fmt("%.3f", 100 * d.bad4).c_str(), fmt("%.3f", 100 * d.d1).c_str(), fmt("%.3f", w.wrde).c_str(),
                fmt("%.3f", w.near).c_str(), fmt("%.3f", w.medium).c_str(), fmt("%.3f", w.far).c_str(),
                fmt("%.1f", m.pairs ? m.ms / m.pairs : kNaN).c_str());
  }
}

void print_curves(const Run& run) {
  for (const auto& m : run.methods) {
    if (!m.wrde || !m.skipped.empty()) continue;
    const dm::WrdeResult w = m.wrde->result();
    std::printf("\ncurve of %s (kept bins):\n  %12s %12s %8s %8s %9s\n", m.spec.label.c_str(),
                ("z " + run.unit).c_str(), "rel err %", "images", "segment", "weight");
    for (const auto& b : w.bins)
      if (b.kept)
        std::printf("  %12.4g %12.4f %8d %8s %9.5f\n", b.z_centre, b.rel_err(), b.images,
                    b.segment == 0 ? "near" : b.segment == 1 ? "medium" : "far", b.weight);
    if (w.kept_bins == 0) std::printf("  (none)\n");
  }
}

void wrde_notes(Run* run) {
  if (!run->wrde) return;
  for (const auto& m : run->methods) {
    if (!m.wrde || !m.skipped.empty()) continue;
    const dm::WrdeResult w = m.wrde->result();
    if (w.kept_bins == 0) {
      int best = 0;
      for (const auto& b : w.bins) best = std::max(best, b.images);
      char b[512];
      std::snprintf(b, sizeof b,
                    "%s: no WRDE: no depth bin was seen in >= %d images (%d evaluated, the best bin in %d); the paper's "
                    "rule keeps bins with >= 10 images: use --min-images %d%s",
                    m.spec.label.c_str(), run->wcfg.min_images, w.images, best, std::max(1, best),
                    w.images == 1 ? " for a single pair" : "");
      run->notes.push_back(b);
    }
    if (m.wrde->nonpositive_estimates() > 0)
      run->notes.push_back(m.spec.label + ": " + std::to_string(m.wrde->nonpositive_estimates()) +
                           " pixels in the WRDE region have an estimate <= -doffs or non-finite (depth infinite or "
                           "negative), which makes their relative error infinite or above 100 %");
  }
}

void write_plot(const Run& run, const std::string& path) {
  std::vector<PlotSeries> series;
  PlotOptions po;
  bool seg_set = false;
  for (const auto& m : run.methods) {
    if (!m.wrde || !m.skipped.empty()) continue;
    const dm::WrdeResult w = m.wrde->result();
    PlotSeries s;
    s.label = m.spec.label;
    if (std::isfinite(w.wrde)) {
      char b[64];
      std::snprintf(b, sizeof b, " (WRDE %.2f%%)", w.wrde);
      s.label += b;
    }
    for (const auto& b : w.bins)
      if (b.kept) {
        s.z.push_back(b.z_centre);
        s.value.push_back(b.rel_err());
      }
    if (!seg_set && w.kept_bins > 0) {
      for (int k = 0; k < 3; ++k)
        for (int j = 0; j < 2; ++j) po.segments[k][j] = w.seg_z[k][j];
      seg_set = true;
    }
    series.push_back(std::move(s));
  }
  po.title = "Relative depth error" + (run.dataset.empty() ? std::string() : " - " + run.dataset);
  po.x_label = "Depth (" + run.unit + ")";
  if (!run.wrde) po.message = "no WRDE: no camera or depth range";
  else if (!seg_set) {
    char b[160];
    std::snprintf(b, sizeof b, "no depth bin with >= %d images (see --min-images)", run.wcfg.min_images);
    po.message = b;
  }
  io::write_file_atomic(path, encode_plot_png(series, po));
}

}  // namespace

void add_wrde_notes(Run* run) { wrde_notes(run); }

std::string fmt(const char* f, double v) {
  if (std::isnan(v)) return "-";
  if (std::isinf(v)) return v > 0 ? "inf" : "-inf";
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

void enable_wrde(Run* run, const Camera& cam, const DepthRange& range, int min_images, int min_pixels) {
  run->wrde = true;
  run->wcfg.focal = cam.focal;
  run->wcfg.baseline = cam.baseline;
  run->wcfg.doffs = cam.doffs;
  run->wcfg.zmin = range.zmin;
  run->wcfg.zmax = range.zmax;
  run->wcfg.res = range.res;
  run->wcfg.min_images = min_images;
  run->wcfg.min_pixels = min_pixels;
  run->wcfg.validate();
}

void add_pair(MethodState& m, double max_disp_gt, const std::vector<float>& est, const std::vector<float>& gt,
              const std::vector<uint8_t>& extra, int w, int h, const dm::DepthCamera* cam) {
  const std::vector<uint8_t> valid = dm::valid_mask(gt, max_disp_gt, extra.empty() ? nullptr : &extra);
  m.disp.add(dm::disparity_metrics(est, gt, valid));
  if (m.wrde) {
    // WRDE as the original: every ground-truth pixel > 0.1 (the subset mask zeroes the others).
    const std::vector<float>* g = &gt;
    std::vector<float> masked;
    if (!extra.empty()) {
      masked = gt;
      for (size_t i = 0; i < masked.size(); ++i)
        if (!extra[i]) masked[i] = 0;
      g = &masked;
    }
    if (cam) m.wrde->add(est.data(), g->data(), w, h, *cam);
    else m.wrde->add(est.data(), g->data(), w, h);
  }
  ++m.pairs;
}

std::string run_json(const Run& run) {
  Entries e;
  e.push_back({"evaluated", json_str(run.what)});
  if (!run.dataset.empty()) e.push_back({"dataset", json_str(run.dataset)});
  // the first method that ran, at the top level
  const MethodState* top = nullptr;
  for (const auto& m : run.methods)
    if (m.skipped.empty()) {
      top = &m;
      break;
    }
  if (!top && !run.methods.empty()) top = &run.methods[0];
  if (top)
    for (auto& kv : method_entries(*top)) e.push_back(kv);
  e.push_back({"max_disp_gt", json_num(run.max_disp_gt > 0 ? run.max_disp_gt : kNaN)});
  if (run.wrde) {
    const auto& c = run.wcfg;
    e.push_back({"wrde_config", "{\"zmin\": " + json_num(c.zmin) + ", \"zmax\": " + json_num(c.zmax) +
                                    ", \"res\": " + json_num(c.res) + ", \"bins\": " + std::to_string(c.bins()) +
                                    ", \"unit\": " + json_str(run.unit) + ", \"min_images\": " +
                                    std::to_string(c.min_images) + ", \"min_pixels\": " + std::to_string(c.min_pixels) +
                                    ", \"border\": " + json_num(c.border) + ", \"camera\": " +
                                    json_str(run.camera_note) + "}"});
  } else {
    e.push_back({"wrde_config", "null"});
  }
  std::string notes = "[";
  for (size_t i = 0; i < run.notes.size(); ++i) notes += (i ? ", " : "") + json_str(run.notes[i]);
  e.push_back({"notes", notes + "]"});
  std::string ms = "[\n";
  for (size_t i = 0; i < run.methods.size(); ++i)
    ms += "    " + render(method_entries(run.methods[i]), "    ") + (i + 1 < run.methods.size() ? ",\n" : "\n");
  e.push_back({"methods", ms + "  ]"});
  return render(e, "") + "\n";
}

void finish_report(Run& run, const ReportOptions& o) {
  wrde_notes(&run);
  std::printf("dvanet_eval: %s\n", run.what.c_str());
  std::printf("valid pixels: finite ground truth with 0.1 < gt%s%s\n",
              run.max_disp_gt > 0 ? (" < " + fmt("%g", run.max_disp_gt)).c_str() : "", o.noc ? ", non-occluded" : "");
  if (run.wrde) {
    const auto& c = run.wcfg;
    const double last = c.zmin + c.bins() * c.res;
    const std::string upto =
        std::fabs(last - c.zmax) > 1e-9 * std::max(1.0, std::fabs(c.zmax)) ? ", the last ending at " + fmt("%g", last) : "";
    std::printf("WRDE: depth %g..%g %s in %g %s bins (%d%s), %s; border %g%%, an image counts in a bin with > %d "
                "pixels, a bin is kept with >= %d images\n",
                c.zmin, c.zmax, run.unit.c_str(), c.res, run.unit.c_str(), c.bins(), upto.c_str(),
                run.camera_note.c_str(), 100 * c.border, c.min_pixels, c.min_images);
  } else {
    std::printf("WRDE: not computed (%s)\n", run.camera_note.c_str());
  }
  print_table(run);
  if (o.curve) print_curves(run);
  for (const auto& n : run.notes) std::printf("note: %s\n", n.c_str());
  if (!o.json.empty()) io::write_file_atomic(o.json, [&] {
      const std::string s = run_json(run);
      return std::vector<uint8_t>(s.begin(), s.end());
    }());
  if (!o.plot.empty()) write_plot(run, o.plot);
}

}  // namespace dvanet::eval
