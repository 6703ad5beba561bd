// The occupancy losses of CVT-Occ (spec §3.11), all over the valid voxels only.
//
//   Waymo:    loss_occ_ceohem  = mean(ℓ) + 4 · mean(top 20 % of ℓ),  ℓ_i = w_{y_i} · CE(x_i, y_i)  (not / Σw)
//             refine_feat_loss = 500 · mean over N·2 of sigmoid focal(γ = 2, α = 0.25) on the 2 refine logits,
//                                target one-hot of "occupied" (label ≠ free): channel 1 occupied, channel 0 free
//   nuScenes: loss_occ         = CE averaged over mask_camera voxels (no class weights); refine × 10
#pragma once

#include <map>
#include <string>
#include <vector>

#include <torch/types.h>

#include "cvtocc/core/config.h"

namespace cvtocc {

/// The official Waymo class weights, indices 0..15 (spec §3.11).
const std::vector<double>& waymo_class_weights();

/// Weights fitted to class frequencies: w_c = (n_free / n_c)^power, free = 1; a class with no voxel gets the
/// largest weight of the classes that have some. counts (C) over the valid voxels, free = C − 1.
std::vector<double> power_class_weights(const std::vector<int64_t>& counts, double power);

/// Class-weighted cross entropy with online hard example mining. logits (N, C), labels (N) int64,
/// class_weights (C) or empty for none. An empty N gives 0 (still connected to the graph).
torch::Tensor ce_ohem_loss(const torch::Tensor& logits, const torch::Tensor& labels,
                           const std::vector<double>& class_weights, double top_ratio = 0.2, double top_weight = 4.0);

/// Mean cross entropy (no class weights): the nuScenes occupancy loss over the valid voxels.
torch::Tensor mean_cross_entropy(const torch::Tensor& logits, const torch::Tensor& labels);

/// mmdet's sigmoid focal loss on two logits per voxel, mean over N·2 elements. logits (N, 2), occupied (N) bool.
torch::Tensor refine_focal_loss(const torch::Tensor& logits, const torch::Tensor& occupied, double gamma = 2.0,
                                double alpha = 0.25);

enum class OccupancyLossKind { CeOhem, CrossEntropy };

struct OccupancyLossConfig {
  OccupancyLossKind kind = OccupancyLossKind::CeOhem;
  std::vector<double> class_weights = waymo_class_weights();
  double class_weight_power = 0.0;
  double top_ratio = 0.2;
  double top_weight = 4.0;
  bool use_refine_loss = true;
  double refine_weight = 500.0;
  double focal_gamma = 2.0;
  double focal_alpha = 0.25;

  void visit(ConfigVisitor& v);
};

/// All loss terms of one sample.
///   logits (X, Y, Z, C), labels (X, Y, Z) integer (free = C − 1), valid (X, Y, Z) bool,
///   refine_logits (X, Y, Z, 2) or undefined (no refine term: 0 · Σ logits, as the official head).
/// Keys: "loss_occ" (the occupancy term) and "loss_refine".
std::map<std::string, torch::Tensor> occupancy_losses(const OccupancyLossConfig& cfg, const torch::Tensor& logits,
                                                      const torch::Tensor& labels, const torch::Tensor& valid,
                                                      const torch::Tensor& refine_logits);

}  // namespace cvtocc
