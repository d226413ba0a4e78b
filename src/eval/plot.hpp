// The WRDE figure of dvanet_eval: relative depth error (%) against depth, one curve per method, the
// near / medium / far segments shaded, as in the paper's figures. Drawn with OpenCV (no other
// plotting dependency); text is ASCII.
#pragma once
#include <cstdint>
#include <limits>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace dvanet::eval {

struct PlotSeries {
  std::string label;
  std::vector<double> z;      // bin centres, increasing
  std::vector<double> value;  // relative error, percent (NaN: a gap in the curve)
};

struct PlotOptions {
  int width = 960, height = 600;
  std::string title = "Relative depth error";
  std::string x_label = "Depth (m)";
  std::string y_label = "Relative depth error (%)";
  // Depth ranges of the near, medium and far segments to shade; NaN = not shown.
  double segments[3][2] = {{std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()},
                           {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()},
                           {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()}};
  std::string message;  // written in the middle of the plot area (e.g. why there is no curve)
};

// Where data lands in the image.
struct PlotFrame {
  cv::Rect area;             // the plot area in pixels
  double x0 = 0, x1 = 1;     // data range of the x axis
  double y0 = 0, y1 = 1;     // data range of the y axis
  std::vector<double> xticks, yticks;
  cv::Point to_pixel(double x, double y) const;
};

// "Nice" tick values (steps of 1, 2, 2.5 or 5 x 10^k) covering [lo, hi] with about `target` ticks;
// the first tick is <= lo and the last >= hi. lo == hi is widened. At least 2 ticks.
std::vector<double> nice_ticks(double lo, double hi, int target);

// Axis ranges: x over the series' z and the shaded segments, y from 0 over the finite values.
PlotFrame plot_frame(const std::vector<PlotSeries>& series, const PlotOptions& options);

// The colour (BGR) of series i, and the segments' shading colours (BGR).
cv::Scalar series_color(int i);
cv::Scalar segment_color(int segment);

// Renders the figure: CV_8UC3, BGR, options.width x options.height (at least 320 x 240).
cv::Mat render_plot(const std::vector<PlotSeries>& series, const PlotOptions& options);

// PNG bytes of render_plot(); write with io::write_file_atomic.
std::vector<uint8_t> encode_plot_png(const std::vector<PlotSeries>& series, const PlotOptions& options);

}  // namespace dvanet::eval
