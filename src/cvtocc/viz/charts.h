// Charts for result tables (OpenCV, PNG): grouped bars with error bars, and lines with error bars.
#pragma once

#include <string>
#include <vector>

#include <opencv2/core.hpp>

namespace cvtocc {

/// One series of a chart: a value and an error (± half-length of the error bar, NaN = none) per group / point.
struct ChartSeries {
  std::string name;
  std::vector<double> x;       ///< line charts: the x of each point (bar charts ignore it)
  std::vector<double> value;   ///< NaN = missing
  std::vector<double> error;   ///< empty or NaN = no error bar
};

/// Grouped bars: groups along x, one bar per series in each group, error bars, a legend, a y axis from 0.
cv::Mat render_bar_chart(const std::string& title, const std::string& y_label, const std::vector<std::string>& groups,
                         const std::vector<ChartSeries>& series, int width, int height);

/// Lines with markers and error bars against numeric x, a legend, a y axis fitted to the values.
cv::Mat render_line_chart(const std::string& title, const std::string& x_label, const std::string& y_label,
                          const std::vector<ChartSeries>& series, int width, int height);

}  // namespace cvtocc
