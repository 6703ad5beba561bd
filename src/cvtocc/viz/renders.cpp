#include "cvtocc/viz/renders.h"

#include <algorithm>
#include <cmath>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <torch/torch.h>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/data/png_writer.h"

namespace cvtocc {

namespace {
const cv::Scalar kUnobserved(196, 196, 196);  // hatched; distinct from building (70) and free (236)
const cv::Scalar kFree(236, 236, 236);  // light: general_object is black in the Waymo palette
cv::Scalar bgr(const std::array<uint8_t, 3>& c) { return cv::Scalar(c[0], c[1], c[2]); }

// Contiguous uint8 labels and bool mask (undefined mask = all valid), the inputs of both voxel renders.
std::pair<torch::Tensor, torch::Tensor> labels_and_mask(const torch::Tensor& semantics, const torch::Tensor& valid) {
  const auto sem = semantics.to(torch::kUInt8).contiguous();
  const auto val = (valid.defined() ? valid : torch::ones_like(semantics, torch::kBool)).to(torch::kBool).contiguous();
  return {sem, val};
}
}  // namespace

std::vector<std::array<uint8_t, 3>> class_palette(LabelFormat format, int64_t num_classes) {
  if (format == LabelFormat::Occ3dWaymo && num_classes == 16) return waymo_class_colors_bgr();
  if (format == LabelFormat::Occ3dNuscenes && num_classes == 18) {
    // The Occ3D-nuScenes visualisation colours (RGB in their tools), as BGR.
    return {{0, 0, 0},       {153, 153, 255}, {0, 192, 255},  {255, 255, 0},  {240, 150, 30},  {255, 255, 0},
            {0, 60, 200},    {0, 0, 255},     {0, 240, 255},  {0, 60, 135},   {160, 32, 240},  {255, 0, 255},
            {75, 0, 175},    {75, 0, 75},     {80, 240, 150}, {0, 230, 230},  {0, 175, 0},     {255, 255, 255}};
  }
  std::vector<std::array<uint8_t, 3>> p;
  for (int64_t c = 0; c < num_classes; ++c) {
    cv::Mat hsv(1, 1, CV_8UC3, cv::Scalar(static_cast<double>((c * 37) % 180), 200, 230)), out;
    cv::cvtColor(hsv, out, cv::COLOR_HSV2BGR);
    const auto v = out.at<cv::Vec3b>(0, 0);
    p.push_back({v[0], v[1], v[2]});
  }
  p.back() = {255, 255, 255};
  return p;
}

cv::Mat render_bev(const torch::Tensor& semantics, const torch::Tensor& valid, int64_t free_label,
                   const std::vector<std::array<uint8_t, 3>>& palette, int scale) {
  const auto [sem, val] = labels_and_mask(semantics, valid);
  const int64_t X = sem.size(0), Y = sem.size(1), Z = sem.size(2);
  const uint8_t* s = sem.data_ptr<uint8_t>();
  const bool* v = val.data_ptr<bool>();
  cv::Mat img(static_cast<int>(X * scale), static_cast<int>(Y * scale), CV_8UC3, kFree);
  for (int64_t i = 0; i < X; ++i) {
    for (int64_t j = 0; j < Y; ++j) {
      bool any_valid = false;
      int64_t top = -1;
      for (int64_t k = Z - 1; k >= 0; --k) {
        const int64_t idx = (i * Y + j) * Z + k;
        if (!v[idx]) continue;
        any_valid = true;
        if (s[idx] != free_label) {
          top = s[idx];
          break;
        }
      }
      // x forward = up (row 0 is the far front), y left = left (column 0 is y max).
      const cv::Rect cell(static_cast<int>((Y - 1 - j) * scale), static_cast<int>((X - 1 - i) * scale), scale, scale);
      if (!any_valid) {
        img(cell).setTo(kUnobserved);
        if (scale >= 4) cv::line(img, cell.tl(), cell.br() - cv::Point(1, 1), cv::Scalar(140, 140, 140), 1);
      } else if (top >= 0) {
        img(cell).setTo(bgr(palette.at(static_cast<size_t>(top))));
      }
    }
  }
  // The ego vehicle at the centre.
  cv::circle(img, cv::Point(img.cols / 2, img.rows / 2), std::max(2, scale), cv::Scalar(0, 0, 255), -1);
  return img;
}

cv::Mat render_voxels(const torch::Tensor& semantics, const torch::Tensor& valid, int64_t free_label,
                      const std::vector<std::array<uint8_t, 3>>& palette, int width) {
  const auto [sem, val] = labels_and_mask(semantics, valid);
  const int64_t X = sem.size(0), Y = sem.size(1), Z = sem.size(2);
  const uint8_t* s = sem.data_ptr<uint8_t>();
  const bool* v = val.data_ptr<bool>();
  // Isometric projection of voxel corner (i, j, k): screen x from (i − j), screen y from (i + j) and height.
  const double u = static_cast<double>(width) / static_cast<double>(X + Y + 2) * 0.98;
  const double zscale = u * 1.2;
  const int height = static_cast<int>(u * 0.5 * static_cast<double>(X + Y + 2) + zscale * static_cast<double>(Z) + 10);
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const double ox = u * static_cast<double>(Y + 1), oy = zscale * static_cast<double>(Z) + 5;
  auto project = [&](double i, double j, double k) {
    // Viewed from behind-left of the ego: x forward goes up-right, y left goes up-left.
    return cv::Point(static_cast<int>(ox + (i - j) * u), static_cast<int>(oy + (X - i + Y - j) * u * 0.5 - k * zscale));
  };
  // Painter's order: far (large i + j) first, low first.
  std::vector<int64_t> order;
  for (int64_t idx = 0; idx < X * Y * Z; ++idx) {
    if (v[idx] && s[idx] != free_label) order.push_back(idx);
  }
  std::sort(order.begin(), order.end(), [&](int64_t a, int64_t b) {
    const int64_t ia = a / (Y * Z), ja = (a / Z) % Y, ka = a % Z;
    const int64_t ib = b / (Y * Z), jb = (b / Z) % Y, kb = b % Z;
    if (ia + ja != ib + jb) return ia + ja > ib + jb;
    return ka < kb;
  });
  for (int64_t idx : order) {
    const double i = static_cast<double>(idx / (Y * Z)), j = static_cast<double>((idx / Z) % Y),
                 k = static_cast<double>(idx % Z);
    const auto c = palette.at(s[idx]);
    const cv::Scalar top(c[0], c[1], c[2]), side1(c[0] * 0.75, c[1] * 0.75, c[2] * 0.75),
        side2(c[0] * 0.55, c[1] * 0.55, c[2] * 0.55);
    // The three faces seen from the viewer: top (k + 1), the i face (near side, i), the j face (j).
    const std::vector<cv::Point> top_face{project(i, j, k + 1), project(i + 1, j, k + 1), project(i + 1, j + 1, k + 1),
                                          project(i, j + 1, k + 1)};
    const std::vector<cv::Point> i_face{project(i, j, k), project(i, j + 1, k), project(i, j + 1, k + 1),
                                        project(i, j, k + 1)};
    const std::vector<cv::Point> j_face{project(i, j, k), project(i + 1, j, k), project(i + 1, j, k + 1),
                                        project(i, j, k + 1)};
    cv::fillConvexPoly(img, i_face, side1);
    cv::fillConvexPoly(img, j_face, side2);
    cv::fillConvexPoly(img, top_face, top);
  }
  return img;
}

cv::Mat render_legend(const std::vector<std::string>& classes, const std::vector<std::array<uint8_t, 3>>& palette,
                      int height) {
  const int row = std::max(14, std::min(22, height / static_cast<int>(classes.size() + 1)));
  cv::Mat img(std::max(height, row * static_cast<int>(classes.size() + 2)), 190, CV_8UC3, cv::Scalar(255, 255, 255));
  for (size_t c = 0; c <= classes.size(); ++c) {
    const int y = 6 + static_cast<int>(c) * row;
    const bool unobserved = c == classes.size();
    const cv::Scalar colour = unobserved ? kUnobserved : (c + 1 == classes.size() ? kFree : bgr(palette.at(c)));
    cv::rectangle(img, cv::Rect(6, y, row - 4, row - 4), colour, -1);
    cv::rectangle(img, cv::Rect(6, y, row - 4, row - 4), cv::Scalar(0, 0, 0), 1);
    std::string name = unobserved ? "unobserved" : classes[c];
    std::transform(name.begin(), name.end(), name.begin(), [](unsigned char ch) { return std::tolower(ch); });
    cv::putText(img, name, cv::Point(row + 8, y + row - 7), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1,
                cv::LINE_AA);
  }
  return img;
}

cv::Mat render_cameras(const std::vector<cv::Mat>& images, const std::vector<std::string>& names, int height) {
  std::vector<cv::Mat> row;
  for (size_t n = 0; n < images.size(); ++n) {
    cv::Mat r;
    cv::resize(images[n], r, cv::Size(std::max(1, images[n].cols * height / images[n].rows), height), 0, 0,
               cv::INTER_AREA);
    if (n < names.size()) {
      cv::putText(r, names[n], cv::Point(4, 14), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(255, 255, 255), 1, cv::LINE_AA);
    }
    row.push_back(r);
  }
  cv::Mat out;
  cv::hconcat(row, out);
  return out;
}

cv::Mat render_training_curves(const std::filesystem::path& jsonl, const std::vector<std::string>& keys, int width,
                               int height) {
  std::istringstream in(read_text_file(jsonl));
  std::map<std::string, std::vector<std::pair<double, double>>> series;
  std::string line;
  int64_t lineno = 0;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty()) continue;
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(line);
    } catch (const nlohmann::json::exception&) {
      throw input_error(jsonl.string(), ":", lineno, ": not a JSON line");
    }
    if (!j.contains("step") || j.value("skipped", false)) continue;
    for (const auto& k : keys) {
      if (j.contains(k) && j[k].is_number()) series[k].emplace_back(j["step"].get<double>(), j[k].get<double>());
    }
  }
  if (series.empty()) throw input_error(jsonl.string(), ": no step with any of the plotted values");
  double x0 = 1e300, x1 = -1e300, y1 = 0;
  for (const auto& [k, pts] : series) {
    for (const auto& [x, y] : pts) {
      x0 = std::min(x0, x);
      x1 = std::max(x1, x);
      y1 = std::max(y1, y);
    }
  }
  if (x1 <= x0) x1 = x0 + 1;
  if (y1 <= 0) y1 = 1;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const int left = 60, right = 20, top = 30, bottom = 40;
  const int pw = width - left - right, ph = height - top - bottom;
  auto to_px = [&](double x, double y) {
    return cv::Point(left + static_cast<int>((x - x0) / (x1 - x0) * pw), top + ph - static_cast<int>(y / y1 * ph));
  };
  cv::rectangle(img, cv::Rect(left, top, pw, ph), cv::Scalar(0, 0, 0), 1);
  for (int t = 0; t <= 4; ++t) {
    const double y = y1 * t / 4.0, x = x0 + (x1 - x0) * t / 4.0;
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%.3g", y);
    cv::putText(img, buf, cv::Point(4, to_px(x0, y).y + 4), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
    cv::line(img, cv::Point(left, to_px(x0, y).y), cv::Point(left + pw, to_px(x0, y).y), cv::Scalar(225, 225, 225), 1);
    std::snprintf(buf, sizeof(buf), "%.0f", x);
    cv::putText(img, buf, cv::Point(to_px(x, 0).x - 10, top + ph + 16), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  }
  cv::putText(img, "step", cv::Point(left + pw / 2 - 12, height - 6), cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  const cv::Scalar colours[] = {{200, 80, 0}, {0, 130, 255}, {60, 170, 60}, {180, 0, 180}, {0, 0, 200}};
  int legend_x = left + 8;
  size_t n = 0;
  for (const auto& k : keys) {
    const auto it = series.find(k);
    if (it == series.end()) continue;
    const cv::Scalar colour = colours[n++ % 5];
    const auto& pts = it->second;
    for (size_t p = 1; p < pts.size(); ++p) {
      cv::line(img, to_px(pts[p - 1].first, pts[p - 1].second), to_px(pts[p].first, pts[p].second), colour, 1, cv::LINE_AA);
    }
    cv::putText(img, k, cv::Point(legend_x, 20), cv::FONT_HERSHEY_SIMPLEX, 0.45, colour, 1, cv::LINE_AA);
    legend_x += 12 + 9 * static_cast<int>(k.size());
  }
  return img;
}

cv::Mat titled(const cv::Mat& image, const std::string& title) {
  cv::Mat out(image.rows + 24, image.cols, CV_8UC3, cv::Scalar(255, 255, 255));
  image.copyTo(out(cv::Rect(0, 24, image.cols, image.rows)));
  cv::putText(out, title, cv::Point(6, 17), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1, cv::LINE_AA);
  return out;
}

void write_png(const std::filesystem::path& path, const cv::Mat& image) {
  write_text_atomically(path, encode_png(image));  // cv::imencode(".png", image)'s bytes
}

}  // namespace cvtocc
