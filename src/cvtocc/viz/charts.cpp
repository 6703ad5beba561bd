#include "cvtocc/viz/charts.h"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include <opencv2/imgproc.hpp>

namespace cvtocc {

namespace {

const cv::Scalar kColours[] = {{180, 119, 31}, {14, 127, 255}, {44, 160, 44}, {40, 39, 214},
                               {189, 103, 148}, {75, 86, 140}, {194, 119, 227}, {127, 127, 127}};
const cv::Scalar kBlack(0, 0, 0), kGrid(225, 225, 225);

void text(cv::Mat& img, const std::string& s, cv::Point p, double scale = 0.42, const cv::Scalar& c = kBlack) {
  cv::putText(img, s, p, cv::FONT_HERSHEY_SIMPLEX, scale, c, 1, cv::LINE_AA);
}

int text_width(const std::string& s, double scale = 0.42) {
  int base = 0;
  return cv::getTextSize(s, cv::FONT_HERSHEY_SIMPLEX, scale, 1, &base).width;
}

// A "nice" step for about n ticks over [0, span].
double tick_step(double span, int n) {
  const double raw = span / n, mag = std::pow(10.0, std::floor(std::log10(raw)));
  for (double m : {1.0, 2.0, 2.5, 5.0, 10.0}) {
    if (m * mag >= raw) return m * mag;
  }
  return 10 * mag;
}

struct Frame {
  int left = 56, right = 16, top = 34, bottom = 64;
  double y0 = 0, y1 = 1;
  int w = 0, h = 0;
  int pw() const { return w - left - right; }
  int ph() const { return h - top - bottom; }
  int py(double y) const { return top + ph() - static_cast<int>(std::lround((y - y0) / (y1 - y0) * ph())); }
};

void axes(cv::Mat& img, const Frame& f, const std::string& title, const std::string& y_label) {
  text(img, title, {f.left, 20}, 0.5);
  const double step = tick_step(f.y1 - f.y0, 5);
  for (double y = std::ceil(f.y0 / step) * step; y <= f.y1 + 1e-9; y += step) {
    const int py = f.py(y);
    cv::line(img, {f.left, py}, {f.left + f.pw(), py}, kGrid, 1);
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%g", std::round(y * 100) / 100);
    text(img, buf, {f.left - 6 - text_width(buf), py + 4});
  }
  cv::rectangle(img, cv::Rect(f.left, f.top, f.pw(), f.ph()), kBlack, 1);
  // The y label, written vertically.
  const int tw = text_width(y_label);
  cv::Mat label(18, tw + 4, CV_8UC3, cv::Scalar(255, 255, 255));
  text(label, y_label, {2, 13});
  cv::Mat rotated;
  cv::rotate(label, rotated, cv::ROTATE_90_COUNTERCLOCKWISE);
  const int y = std::max(0, f.top + f.ph() / 2 - rotated.rows / 2);
  if (y + rotated.rows <= img.rows) rotated.copyTo(img(cv::Rect(2, y, rotated.cols, rotated.rows)));
}

void legend(cv::Mat& img, const std::vector<ChartSeries>& series, int x, int y) {
  for (size_t s = 0; s < series.size(); ++s) {
    const cv::Scalar c = kColours[s % 8];
    cv::rectangle(img, cv::Rect(x, y - 9, 10, 10), c, cv::FILLED);
    text(img, series[s].name, {x + 14, y});
    x += 28 + text_width(series[s].name);
  }
}

double err_at(const ChartSeries& s, size_t i) { return i < s.error.size() ? s.error[i] : NAN; }

}  // namespace

cv::Mat render_bar_chart(const std::string& title, const std::string& y_label, const std::vector<std::string>& groups,
                         const std::vector<ChartSeries>& series, int width, int height) {
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  Frame f;
  f.w = width;
  f.h = height;
  double top = 0, bottom = 0;  // the axis spans 0 and every bar with its error bar (drops may be negative)
  for (const auto& s : series) {
    for (size_t i = 0; i < s.value.size(); ++i) {
      if (std::isnan(s.value[i])) continue;
      const double e = err_at(s, i), ee = std::isnan(e) ? 0 : e;
      top = std::max(top, s.value[i] + ee);
      bottom = std::min(bottom, s.value[i] - ee);
    }
  }
  const double span = top - bottom > 0 ? top - bottom : 1;
  f.y1 = top > 0 ? top + 0.12 * span : (bottom < 0 ? 0.12 * span : 1);
  f.y0 = bottom < 0 ? bottom - 0.12 * span : 0;
  axes(img, f, title, y_label);
  const int ng = std::max<int>(1, static_cast<int>(groups.size())), ns = std::max<int>(1, static_cast<int>(series.size()));
  const double gw = static_cast<double>(f.pw()) / ng, bw = gw * 0.8 / ns;
  for (int g = 0; g < ng; ++g) {
    const int gx = f.left + static_cast<int>(g * gw);
    if (g < static_cast<int>(groups.size())) {
      const std::string& name = groups[static_cast<size_t>(g)];
      text(img, name, {gx + static_cast<int>(gw / 2) - text_width(name, 0.38) / 2, f.top + f.ph() + 16}, 0.38);
    }
    for (int s = 0; s < ns && s < static_cast<int>(series.size()); ++s) {
      const auto& ser = series[static_cast<size_t>(s)];
      if (g >= static_cast<int>(ser.value.size()) || std::isnan(ser.value[static_cast<size_t>(g)])) continue;
      const double v = ser.value[static_cast<size_t>(g)];
      const int x0 = gx + static_cast<int>(gw * 0.1 + s * bw), x1 = static_cast<int>(x0 + bw) - 1;
      cv::rectangle(img, cv::Point(x0, f.py(v)), cv::Point(x1, f.py(0)), kColours[s % 8], cv::FILLED);
      const double e = err_at(ser, static_cast<size_t>(g));
      if (!std::isnan(e) && e > 0) {
        const int xm = (x0 + x1) / 2;
        cv::line(img, {xm, f.py(v - e)}, {xm, f.py(v + e)}, kBlack, 1, cv::LINE_AA);
        cv::line(img, {xm - 3, f.py(v - e)}, {xm + 3, f.py(v - e)}, kBlack, 1);
        cv::line(img, {xm - 3, f.py(v + e)}, {xm + 3, f.py(v + e)}, kBlack, 1);
      }
      char buf[32];
      std::snprintf(buf, sizeof(buf), "%.1f", v);
      const double ee = std::isnan(e) ? 0 : e;  // the label beyond the bar's end and its error bar
      if (bw >= 22) {
        text(img, buf, {(x0 + x1) / 2 - text_width(buf, 0.35) / 2, v < 0 ? f.py(v - ee) + 12 : f.py(v + ee) - 4}, 0.35);
      }
    }
  }
  legend(img, series, f.left, height - 14);
  return img;
}

cv::Mat render_line_chart(const std::string& title, const std::string& x_label, const std::string& y_label,
                          const std::vector<ChartSeries>& series, int width, int height) {
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  Frame f;
  f.w = width;
  f.h = height;
  double x0 = 1e300, x1 = -1e300, lo = 1e300, hi = -1e300;
  for (const auto& s : series) {
    for (size_t i = 0; i < s.value.size() && i < s.x.size(); ++i) {
      if (std::isnan(s.value[i])) continue;
      const double e = std::isnan(err_at(s, i)) ? 0 : err_at(s, i);
      x0 = std::min(x0, s.x[i]);
      x1 = std::max(x1, s.x[i]);
      lo = std::min(lo, s.value[i] - e);
      hi = std::max(hi, s.value[i] + e);
    }
  }
  if (x0 > x1) {
    x0 = 0;
    x1 = 1;
    lo = 0;
    hi = 1;
  }
  if (x1 <= x0) x1 = x0 + 1;
  const double pad = std::max((hi - lo) * 0.15, 0.5);
  f.y0 = std::max(0.0, lo - pad);
  f.y1 = hi + pad;
  axes(img, f, title, y_label);
  const double xpad = (x1 - x0) * 0.06;
  auto px = [&](double x) { return f.left + static_cast<int>(std::lround((x - x0 + xpad) / (x1 - x0 + 2 * xpad) * f.pw())); };
  std::vector<double> xs;
  for (const auto& s : series) xs.insert(xs.end(), s.x.begin(), s.x.end());
  std::sort(xs.begin(), xs.end());
  xs.erase(std::unique(xs.begin(), xs.end()), xs.end());
  for (double x : xs) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%g", x);
    text(img, buf, {px(x) - text_width(buf) / 2, f.top + f.ph() + 16});
  }
  text(img, x_label, {f.left + f.pw() / 2 - text_width(x_label) / 2, f.top + f.ph() + 34});
  for (size_t s = 0; s < series.size(); ++s) {
    const auto& ser = series[s];
    const cv::Scalar c = kColours[s % 8];
    cv::Point prev(-1, -1);
    for (size_t i = 0; i < ser.value.size() && i < ser.x.size(); ++i) {
      if (std::isnan(ser.value[i])) {
        prev = {-1, -1};
        continue;
      }
      const cv::Point p(px(ser.x[i]) + static_cast<int>(s) * 3, f.py(ser.value[i]));
      if (prev.x >= 0) cv::line(img, prev, p, c, 2, cv::LINE_AA);
      cv::circle(img, p, 4, c, cv::FILLED, cv::LINE_AA);
      const double e = err_at(ser, i);
      if (!std::isnan(e) && e > 0) {
        cv::line(img, {p.x, f.py(ser.value[i] - e)}, {p.x, f.py(ser.value[i] + e)}, c, 1, cv::LINE_AA);
        cv::line(img, {p.x - 3, f.py(ser.value[i] - e)}, {p.x + 3, f.py(ser.value[i] - e)}, c, 1);
        cv::line(img, {p.x - 3, f.py(ser.value[i] + e)}, {p.x + 3, f.py(ser.value[i] + e)}, c, 1);
      }
      prev = p;
    }
  }
  legend(img, series, f.left, height - 10);
  return img;
}

}  // namespace cvtocc
