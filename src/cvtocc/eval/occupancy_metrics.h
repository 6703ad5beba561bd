// The paper's numbers from a confusion matrix (spec §5.2, paper Table 1 and Table 3).
//   headline mIoU: Waymo — the 14 classes without free and motorcycle (the paper's 27.37 for CVT-Occ);
//                  nuScenes — the 17 non-free classes.
//   non-free mIoU: every class but free.
//   binary: classes 0..free−1 merged into "occupied"; the IoU of occupied (Table 3 "Non-Free") and of free.
#pragma once

#include <string>
#include <vector>

#include "cvtocc/data/manifest.h"
#include "cvtocc/eval/confusion_matrix.h"

namespace cvtocc {

/// The class indices the headline mIoU averages, in the paper's Table 1 column order.
std::vector<int64_t> headline_classes(LabelFormat format, int64_t num_classes, int64_t free_label);

struct OccupancyScores {
  double miou = 0.0;          ///< headline
  double miou_nonfree = 0.0;
  std::vector<double> iou;    ///< per class (NaN: absent from GT and prediction)
  double occupied_iou = 0.0;  ///< binary occupied vs free
  double free_iou = 0.0;
  int64_t voxels = 0;         ///< valid voxels counted
};

OccupancyScores score(const ConfusionMatrix& m, LabelFormat format, int64_t free_label);

}  // namespace cvtocc
