#include "cvtocc/eval/occupancy_metrics.h"

#include <limits>

#include <torch/torch.h>

namespace cvtocc {

std::vector<int64_t> headline_classes(LabelFormat format, int64_t num_classes, int64_t free_label) {
  std::vector<int64_t> out;
  for (int64_t c = 0; c < num_classes; ++c) {
    if (c == free_label) continue;
    if (format == LabelFormat::Occ3dWaymo && c == 9) continue;  // MOTORCYCLE (spec §5.2)
    out.push_back(c);
  }
  return out;
}

OccupancyScores score(const ConfusionMatrix& m, LabelFormat format, int64_t free_label) {
  OccupancyScores s;
  s.iou = m.ious();
  s.miou = nanmean(s.iou, headline_classes(format, m.num_classes(), free_label));
  std::vector<int64_t> nonfree;
  for (int64_t c = 0; c < m.num_classes(); ++c) {
    if (c != free_label) nonfree.push_back(c);
  }
  s.miou_nonfree = nanmean(s.iou, nonfree);
  // The 2 x 2 matrix of occupied (0) vs free (1).
  const auto occupied = torch::ones({m.num_classes()}, torch::kLong);
  occupied[free_label] = 0;
  const auto to_binary = torch::stack({occupied, 1 - occupied}, 1);  // (C, 2): class -> [occupied, free]
  const auto binary = to_binary.t().matmul(m.counts()).matmul(to_binary);
  const auto b = ConfusionMatrix::from_counts(binary);
  s.occupied_iou = b.iou(0);
  s.free_iou = b.iou(1);
  s.voxels = m.total();
  return s;
}

}  // namespace cvtocc
