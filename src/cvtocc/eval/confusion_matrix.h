// The Occ3D metric's one global confusion matrix (spec §5.1, §5.2): counts[g, p] over the valid voxels of every
// frame, rows ground truth, columns prediction, free included. Summed over frames, never averaged per frame.
#pragma once

#include <cstdint>
#include <vector>

#include <torch/types.h>

namespace cvtocc {

class ConfusionMatrix {
 public:
  explicit ConfusionMatrix(int64_t num_classes);
  /// From a (C, C) integer count matrix (rows GT, columns prediction).
  static ConfusionMatrix from_counts(const torch::Tensor& counts);
  /// Counts the voxels where mask is true. gt and pred: integer tensors of one shape with values in
  /// [0, num_classes); mask: bool of the same shape (undefined = all).
  void add(const torch::Tensor& gt, const torch::Tensor& pred, const torch::Tensor& mask = {});
  void merge(const ConfusionMatrix& other);
  /// (C, C) int64.
  const torch::Tensor& counts() const { return counts_; }
  int64_t num_classes() const { return counts_.size(0); }
  int64_t total() const;
  /// IoU_c = M_cc / (Σ_j M_cj + Σ_i M_ic − M_cc); NaN when the class is absent from both (0 / 0).
  double iou(int64_t c) const;
  std::vector<double> ious() const;

 private:
  torch::Tensor counts_;
};

/// The mean of the non-NaN values among `indices` (numpy nanmean); NaN if all are NaN.
double nanmean(const std::vector<double>& values, const std::vector<int64_t>& indices);

}  // namespace cvtocc
