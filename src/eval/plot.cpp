// The WRDE figure (see plot.hpp).
#include "eval/plot.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "dvanet/errors.hpp"

namespace dvanet::eval {

namespace {

const int kFont = cv::FONT_HERSHEY_SIMPLEX;

std::string tick_label(double v, double step) {
  char b[48];
  int dec = 0;
  if (step < 1) dec = std::min(6, int(std::ceil(-std::log10(step) - 1e-9)));
  if (std::fabs(v) < step * 1e-6) v = 0;
  // steps of 2.5 x 10^k need one more decimal
  const double m = step / std::pow(10.0, std::floor(std::log10(step) + 1e-12));
  if (std::fabs(m - 2.5) < 1e-6 && step < 10) ++dec;
  std::snprintf(b, sizeof b, "%.*f", dec, v);
  return b;
}

void text(cv::Mat& im, const std::string& s, cv::Point org, double scale, const cv::Scalar& c, int thick = 1) {
  cv::putText(im, s, org, kFont, scale, c, thick, cv::LINE_AA);
}

cv::Size text_size(const std::string& s, double scale, int thick = 1) {
  int base = 0;
  return cv::getTextSize(s, kFont, scale, thick, &base);
}

}  // namespace

cv::Point PlotFrame::to_pixel(double x, double y) const {
  const double fx = (x - x0) / (x1 - x0), fy = (y - y0) / (y1 - y0);
  return {int(std::lround(area.x + fx * (area.width - 1))), int(std::lround(area.y + (1.0 - fy) * (area.height - 1)))};
}

std::vector<double> nice_ticks(double lo, double hi, int target) {
  if (!std::isfinite(lo) || !std::isfinite(hi)) lo = 0, hi = 1;
  if (hi < lo) std::swap(lo, hi);
  if (hi - lo < 1e-12 * std::max(1.0, std::fabs(hi))) {
    const double d = std::max(1e-9, std::fabs(hi) * 0.1);
    lo -= d;
    hi += d;
    if (lo < 0 && hi - d >= 0 && hi - d - d >= 0) lo = 0;
  }
  target = std::max(2, target);
  const double raw = (hi - lo) / target;
  const double p = std::pow(10.0, std::floor(std::log10(raw)));
  double step = 10 * p;
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0})
    if (m * p >= raw * (1 - 1e-9)) {
      step = m * p;
      break;
    }
  const double first = std::floor(lo / step + 1e-9) * step;
  const double last = std::ceil(hi / step - 1e-9) * step;
  std::vector<double> t;
  for (int i = 0;; ++i) {
    const double v = first + i * step;
    t.push_back(v);
    if (v >= last - step * 1e-9 || i > 1000) break;
  }
  if (t.size() < 2) t.push_back(t.back() + step);
  return t;
}

PlotFrame plot_frame(const std::vector<PlotSeries>& series, const PlotOptions& o) {
  PlotFrame f;
  const int W = std::max(320, o.width), H = std::max(240, o.height);
  const int left = 86, right = 24, top = 48, bottom = 64;
  f.area = cv::Rect(left, top, W - left - right, H - top - bottom);
  double xl = INFINITY, xh = -INFINITY, yh = 0;
  for (const auto& s : series)
    for (size_t i = 0; i < s.z.size() && i < s.value.size(); ++i) {
      if (!std::isfinite(s.z[i])) continue;
      xl = std::min(xl, s.z[i]);
      xh = std::max(xh, s.z[i]);
      if (std::isfinite(s.value[i])) yh = std::max(yh, s.value[i]);
    }
  for (const auto& seg : o.segments)
    if (std::isfinite(seg[0]) && std::isfinite(seg[1])) {
      xl = std::min(xl, seg[0]);
      xh = std::max(xh, seg[1]);
    }
  if (!(xh >= xl)) xl = 0, xh = 1;
  f.xticks = nice_ticks(xl, xh, 8);
  f.yticks = nice_ticks(0.0, yh > 0 ? yh * 1.05 : 1.0, 6);
  f.x0 = f.xticks.front();
  f.x1 = f.xticks.back();
  f.y0 = f.yticks.front();
  f.y1 = f.yticks.back();
  return f;
}

cv::Scalar series_color(int i) {
  static const cv::Scalar c[] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44},  {40, 39, 214},  {189, 103, 148},
                                 {75, 86, 140},  {194, 119, 227}, {127, 127, 127}, {34, 189, 188}, {207, 190, 23}};
  return c[size_t(i) % (sizeof c / sizeof c[0])];
}

cv::Scalar segment_color(int s) {
  static const cv::Scalar c[] = {{225, 245, 225}, {205, 240, 250}, {225, 225, 250}};
  return c[std::clamp(s, 0, 2)];
}

cv::Mat render_plot(const std::vector<PlotSeries>& series, const PlotOptions& o) {
  const PlotFrame f = plot_frame(series, o);
  const int W = std::max(320, o.width), H = std::max(240, o.height);
  cv::Mat im(H, W, CV_8UC3, cv::Scalar(255, 255, 255));
  const cv::Rect& a = f.area;
  const cv::Scalar black(0, 0, 0), grid(225, 225, 225), dark(60, 60, 60);

  // segments (their names are drawn after the legend, at the top of each band)
  static const char* seg_names[] = {"near", "medium", "far"};
  int seg_px[3][2] = {{-1, -1}, {-1, -1}, {-1, -1}};
  for (int s = 0; s < 3; ++s) {
    const double z0 = o.segments[s][0], z1 = o.segments[s][1];
    if (!(std::isfinite(z0) && std::isfinite(z1) && z1 > z0)) continue;
    const int px0 = std::clamp(f.to_pixel(z0, 0).x, a.x, a.x + a.width - 1);
    const int px1 = std::clamp(f.to_pixel(z1, 0).x, a.x, a.x + a.width - 1);
    if (px1 <= px0) continue;
    cv::rectangle(im, cv::Rect(px0, a.y, px1 - px0, a.height), segment_color(s), cv::FILLED);
    seg_px[s][0] = px0;
    seg_px[s][1] = px1;
  }

  // grid and ticks
  const double xstep = f.xticks.size() > 1 ? f.xticks[1] - f.xticks[0] : 1;
  const double ystep = f.yticks.size() > 1 ? f.yticks[1] - f.yticks[0] : 1;
  for (double t : f.xticks) {
    const cv::Point p = f.to_pixel(t, f.y0);
    cv::line(im, {p.x, a.y}, {p.x, a.y + a.height - 1}, grid, 1);
    cv::line(im, {p.x, a.y + a.height - 1}, {p.x, a.y + a.height + 4}, black, 1);
    const std::string s = tick_label(t, xstep);
    const cv::Size ts = text_size(s, 0.45);
    text(im, s, {p.x - ts.width / 2, a.y + a.height + 8 + ts.height}, 0.45, black);
  }
  for (double t : f.yticks) {
    const cv::Point p = f.to_pixel(f.x0, t);
    cv::line(im, {a.x, p.y}, {a.x + a.width - 1, p.y}, grid, 1);
    cv::line(im, {a.x - 5, p.y}, {a.x, p.y}, black, 1);
    const std::string s = tick_label(t, ystep);
    const cv::Size ts = text_size(s, 0.45);
    text(im, s, {a.x - 9 - ts.width, p.y + ts.height / 2}, 0.45, black);
  }
  cv::rectangle(im, a, black, 1);

  // labels and title
  {
    const cv::Size ts = text_size(o.x_label, 0.55);
    text(im, o.x_label, {a.x + (a.width - ts.width) / 2, H - 14}, 0.55, black);
    const cv::Size ys = text_size(o.y_label, 0.55);
    cv::Mat lab(ys.height + 10, ys.width + 4, CV_8UC3, cv::Scalar(255, 255, 255));
    text(lab, o.y_label, {2, ys.height + 3}, 0.55, black);
    cv::Mat rot;
    cv::rotate(lab, rot, cv::ROTATE_90_COUNTERCLOCKWISE);
    const int ry = std::max(0, a.y + (a.height - rot.rows) / 2);
    const int rx = 8;
    if (ry + rot.rows <= H && rx + rot.cols <= W) rot.copyTo(im(cv::Rect(rx, ry, rot.cols, rot.rows)));
    const cv::Size tt = text_size(o.title, 0.65, 2);
    text(im, o.title, {std::max(4, (W - tt.width) / 2), 30}, 0.65, black, 2);
  }

  // curves
  for (size_t k = 0; k < series.size(); ++k) {
    const auto& s = series[k];
    const cv::Scalar c = series_color(int(k));
    std::vector<cv::Point> run;
    auto flush = [&]() {
      if (run.size() > 1) cv::polylines(im, run, false, c, 2, cv::LINE_AA);
      run.clear();
    };
    const size_t n = std::min(s.z.size(), s.value.size());
    for (size_t i = 0; i < n; ++i) {
      if (!std::isfinite(s.z[i]) || !std::isfinite(s.value[i])) {
        flush();
        continue;
      }
      run.push_back(f.to_pixel(s.z[i], std::min(s.value[i], f.y1)));
    }
    flush();
    for (size_t i = 0; i < n; ++i)
      if (std::isfinite(s.z[i]) && std::isfinite(s.value[i]))
        cv::circle(im, f.to_pixel(s.z[i], std::min(s.value[i], f.y1)), 3, c, cv::FILLED, cv::LINE_8);
  }

  // legend (top left of the plot area)
  cv::Rect legend;
  if (!series.empty()) {
    int lw = 0;
    for (const auto& s : series) lw = std::max(lw, text_size(s.label, 0.5).width);
    const int row = 22, bx = a.x + 10, by = a.y + 10;
    legend = cv::Rect(bx, by, lw + 52, int(series.size()) * row + 8);
    cv::rectangle(im, legend, cv::Scalar(255, 255, 255), cv::FILLED);
    cv::rectangle(im, legend, cv::Scalar(160, 160, 160), 1);
    for (size_t k = 0; k < series.size(); ++k) {
      const int y = by + 4 + int(k) * row + row / 2;
      cv::line(im, {bx + 8, y}, {bx + 36, y}, series_color(int(k)), 2, cv::LINE_AA);
      cv::circle(im, {bx + 22, y}, 3, series_color(int(k)), cv::FILLED, cv::LINE_8);
      text(im, series[k].label, {bx + 44, y + 5}, 0.5, black);
    }
  }
  // segment names at the top of their bands, below the legend where they would overlap it
  for (int s = 0; s < 3; ++s) {
    const int px0 = seg_px[s][0], px1 = seg_px[s][1];
    if (px0 < 0) continue;
    const cv::Size ts = text_size(seg_names[s], 0.5);
    if (ts.width + 6 >= px1 - px0) continue;
    cv::Rect r((px0 + px1 - ts.width) / 2, a.y + 6, ts.width, ts.height + 4);
    if (legend.area() > 0 && (r & legend).area() > 0) r.y = legend.y + legend.height + 6;
    text(im, seg_names[s], {r.x, r.y + ts.height}, 0.5, dark);
  }
  if (!o.message.empty()) {
    const cv::Size ts = text_size(o.message, 0.55);
    text(im, o.message, {a.x + std::max(4, (a.width - ts.width) / 2), a.y + a.height / 2}, 0.55, cv::Scalar(0, 0, 160));
  }
  return im;
}

std::vector<uint8_t> encode_plot_png(const std::vector<PlotSeries>& series, const PlotOptions& o) {
  const cv::Mat im = render_plot(series, o);
  std::vector<uint8_t> png;
  if (!cv::imencode(".png", im, png)) throw Error("cannot encode the plot as PNG");
  return png;
}

}  // namespace dvanet::eval
