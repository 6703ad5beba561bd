#include "cvtocc/eval/confusion_matrix.h"

#include <cmath>
#include <limits>

#include <torch/torch.h>

#include "cvtocc/core/error.h"

namespace cvtocc {

ConfusionMatrix::ConfusionMatrix(int64_t num_classes) {
  CVTOCC_CHECK(num_classes >= 1, "ConfusionMatrix: expected at least one class, got ", num_classes);
  counts_ = torch::zeros({num_classes, num_classes}, torch::kInt64);
}

ConfusionMatrix ConfusionMatrix::from_counts(const torch::Tensor& counts) {
  CVTOCC_CHECK(counts.dim() == 2 && counts.size(0) == counts.size(1), "ConfusionMatrix: expected a square count matrix, got ",
               counts.sizes());
  ConfusionMatrix m(counts.size(0));
  m.counts_ = counts.to(torch::kInt64).clone();
  return m;
}

void ConfusionMatrix::add(const torch::Tensor& gt, const torch::Tensor& pred, const torch::Tensor& mask) {
  CVTOCC_CHECK(gt.sizes() == pred.sizes(), "ConfusionMatrix: ground truth ", gt.sizes(), " and prediction ",
               pred.sizes(), " differ in shape");
  const int64_t C = num_classes();
  auto g = gt.to(torch::kLong).reshape(-1), p = pred.to(torch::kLong).reshape(-1);
  if (mask.defined()) {
    CVTOCC_CHECK(mask.sizes() == gt.sizes(), "ConfusionMatrix: mask ", mask.sizes(), " differs in shape from ",
                 gt.sizes());
    const auto m = mask.to(torch::kBool).reshape(-1);
    g = g.masked_select(m);
    p = p.masked_select(m);
  }
  if (g.numel() == 0) return;
  CVTOCC_CHECK(g.min().item<int64_t>() >= 0 && g.max().item<int64_t>() < C && p.min().item<int64_t>() >= 0 &&
                   p.max().item<int64_t>() < C,
               "ConfusionMatrix: labels outside 0..", C - 1);
  counts_ += torch::bincount(g * C + p, {}, C * C).view({C, C});
}

void ConfusionMatrix::merge(const ConfusionMatrix& other) {
  CVTOCC_CHECK(other.num_classes() == num_classes(), "ConfusionMatrix: cannot merge ", other.num_classes(),
               " classes into ", num_classes());
  counts_ += other.counts_;
}

int64_t ConfusionMatrix::total() const { return counts_.sum().item<int64_t>(); }

double ConfusionMatrix::iou(int64_t c) const {
  const auto acc = counts_.accessor<int64_t, 2>();
  int64_t row = 0, col = 0;
  for (int64_t j = 0; j < num_classes(); ++j) {
    row += acc[c][j];
    col += acc[j][c];
  }
  const int64_t tp = acc[c][c], denom = row + col - tp;
  return denom == 0 ? std::numeric_limits<double>::quiet_NaN() : static_cast<double>(tp) / static_cast<double>(denom);
}

std::vector<double> ConfusionMatrix::ious() const {
  std::vector<double> out;
  for (int64_t c = 0; c < num_classes(); ++c) out.push_back(iou(c));
  return out;
}

double nanmean(const std::vector<double>& values, const std::vector<int64_t>& indices) {
  double sum = 0;
  int64_t n = 0;
  for (int64_t i : indices) {
    if (std::isnan(values.at(i))) continue;
    sum += values[i];
    ++n;
  }
  return n == 0 ? std::numeric_limits<double>::quiet_NaN() : sum / static_cast<double>(n);
}

}  // namespace cvtocc
