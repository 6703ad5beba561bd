// Does a trained model's history carry evidence of where the surfaces are? A diagnostic of the cost volume's
// input (docs/results.md §4). Every frame of a split is streamed with the test-time protocol; each history frame's
// pre-fusion BEV, read as a feature volume (the cost volume's layout, C = E / Z channels per voxel), is sampled at
// the current frame's voxels by the cost-volume op (scale 1: the voxel itself, warped into the history frame) and
// compared with the current frame's BEV at the same voxel by the cosine similarity of their channels. Where a
// camera saw a surface, both frames saw the same surface point; along a ray through free space they saw whatever
// lay behind it, which the ego's motion changes. So features that keep appearance are more alike at occupied
// voxels than at free ones: the evidence a cost volume can learn to read. Per history offset it gives the mean
// similarity at occupied and at free voxels (ground truth, camera-visible, the history sample in range) and the
// AUC, the chance that an occupied voxel is more alike than a free one (0.5: no evidence).
//
//   ./build/cvtocc inspect-history --config RUN/config.yaml --ckpt RUN/train/model.safetensors --data WORLD
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include <c10/core/Device.h>

#include "cvtocc/config/experiment_config.h"

namespace cvtocc {

struct HistoryEvidenceRow {
  int64_t offset = 0;                    ///< frames back (0.1 s each at 10 Hz)
  int64_t occupied = 0, free = 0;        ///< voxels counted
  double occupied_mean = 0, free_mean = 0;  ///< mean cosine similarity
  double auc = 0.5;                      ///< P(similarity at an occupied voxel > at a free one), ties counted half
  /// The same for the occupied voxels above the ground's level (the objects, without the road surface)
  int64_t objects = 0;
  double objects_mean = 0, objects_auc = 0.5;
};

struct HistoryEvidence {
  std::vector<HistoryEvidenceRow> rows;  ///< one per test offset, oldest first
  int64_t frames = 0;                    ///< frames with at least one history frame
};

struct HistoryEvidenceOptions {
  std::filesystem::path data, weights;
  std::string split = "val";
  int64_t max_frames = 0;  ///< 0: the whole split
  c10::Device device{c10::kCPU};
};

/// The AUC of two histograms over the same bins (ascending): P(a > b) + P(a = b) / 2, bins as ties.
double histogram_auc(const std::vector<int64_t>& a, const std::vector<int64_t>& b);

/// Streams the split through the config's network (a BEV-family one) with the weights; see above.
HistoryEvidence measure_history_evidence(const ExperimentConfig& cfg, const HistoryEvidenceOptions& opts);

}  // namespace cvtocc
