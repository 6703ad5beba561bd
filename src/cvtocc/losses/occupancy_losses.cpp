#include "cvtocc/losses/occupancy_losses.h"

#include <algorithm>
#include <cmath>

#include <torch/torch.h>

#include "cvtocc/core/error.h"

namespace cvtocc {

const std::vector<double>& waymo_class_weights() {
  static const std::vector<double> w = {
      21.996729830048952, 7.504469780801267, 10.597629961083673, 12.18107968968811,  15.143940258446506,
      13.035521328502758, 9.861234292376812, 13.64431851057796,  15.121236434460473, 21.996729830048952,
      6.201671013759701,  5.7420517938838325, 9.768712859518626, 3.4607400626606317, 4.152268220983671,
      1.0};
  return w;
}

void OccupancyLossConfig::visit(ConfigVisitor& v) {
  enum_field(v, "kind", kind, {{"ce_ohem", OccupancyLossKind::CeOhem}, {"cross_entropy", OccupancyLossKind::CrossEntropy}},
             "occupancy loss: CE with OHEM and class weights (Waymo) or plain CE (nuScenes)");
  field(v, "class_weights", class_weights, "CE-OHEM weight per class (empty: none); default: the official Waymo weights");
  field(v, "class_weight_power", class_weight_power,
        "> 0: the trainer replaces class_weights by (n_free / n_c)^power fitted to the train split's class "
        "histogram over the valid voxels; 0: as given");
  field(v, "top_ratio", top_ratio, "OHEM: fraction of the hardest voxels");
  field(v, "top_weight", top_weight, "OHEM: weight of the hardest voxels' mean loss");
  field(v, "use_refine_loss", use_refine_loss,
        "the CVT refine loss: train the cost volume's 2-channel refine logits (when the fusion returns them)");
  field(v, "refine_weight", refine_weight, "lambda of the refine loss (Waymo 500, nuScenes 10)");
  field(v, "focal_gamma", focal_gamma, "refine focal loss gamma");
  field(v, "focal_alpha", focal_alpha, "refine focal loss alpha");
  v.check(top_ratio > 0 && top_ratio <= 1, "top_ratio", "must be in (0, 1]");
  v.check(top_weight >= 0, "top_weight", "must be non-negative");
  v.check(refine_weight >= 0, "refine_weight", "must be non-negative");
  v.check(focal_gamma >= 0, "focal_gamma", "must be non-negative");
  v.check(focal_alpha >= 0 && focal_alpha <= 1, "focal_alpha", "must be in [0, 1]");
  v.check(std::all_of(class_weights.begin(), class_weights.end(), [](double w) { return w >= 0; }), "class_weights",
          "must be non-negative");
  v.check(class_weight_power >= 0 && class_weight_power <= 2, "class_weight_power", "must be in [0, 2]");
}

std::vector<double> power_class_weights(const std::vector<int64_t>& counts, double power) {
  TORCH_CHECK(counts.size() >= 2, "power_class_weights: expected at least 2 classes, got ", counts.size());
  const double n_free = static_cast<double>(counts.back());
  TORCH_CHECK(n_free > 0, "power_class_weights: the free class has no voxel");
  std::vector<double> w(counts.size(), 0.0);
  double largest = 1.0;
  for (size_t c = 0; c + 1 < counts.size(); ++c) {
    if (counts[c] > 0) {
      w[c] = std::pow(n_free / static_cast<double>(counts[c]), power);
      largest = std::max(largest, w[c]);
    }
  }
  for (size_t c = 0; c + 1 < counts.size(); ++c) {
    if (counts[c] == 0) w[c] = largest;
  }
  w.back() = 1.0;
  return w;
}

torch::Tensor ce_ohem_loss(const torch::Tensor& logits, const torch::Tensor& labels,
                           const std::vector<double>& class_weights, double top_ratio, double top_weight) {
  TORCH_CHECK(logits.dim() == 2 && labels.dim() == 1 && labels.size(0) == logits.size(0),
              "ce_ohem_loss: expected logits (N, C) and labels (N), got ", logits.sizes(), " and ", labels.sizes());
  TORCH_CHECK(class_weights.empty() || static_cast<int64_t>(class_weights.size()) == logits.size(1),
              "ce_ohem_loss: expected ", logits.size(1), " class weights, got ", class_weights.size());
  const int64_t n = logits.size(0);
  if (n == 0) return logits.sum() * 0;
  const auto y = labels.to(torch::kInt64);
  auto per_voxel = -torch::log_softmax(logits, 1).gather(1, y.unsqueeze(1)).squeeze(1);  // (N)
  if (!class_weights.empty()) {
    const auto w = torch::tensor(class_weights, logits.options());
    per_voxel = per_voxel * w.index_select(0, y);
  }
  const int64_t k = std::max<int64_t>(static_cast<int64_t>(std::floor(top_ratio * static_cast<double>(n))), 1);
  const auto hardest = std::get<0>(torch::topk(per_voxel, k));
  return per_voxel.mean() + top_weight * hardest.mean();
}

torch::Tensor mean_cross_entropy(const torch::Tensor& logits, const torch::Tensor& labels) {
  TORCH_CHECK(logits.dim() == 2 && labels.dim() == 1 && labels.size(0) == logits.size(0),
              "mean_cross_entropy: expected logits (N, C) and labels (N), got ", logits.sizes(), " and ", labels.sizes());
  if (logits.size(0) == 0) return logits.sum() * 0;
  return -torch::log_softmax(logits, 1).gather(1, labels.to(torch::kInt64).unsqueeze(1)).mean();
}

torch::Tensor refine_focal_loss(const torch::Tensor& logits, const torch::Tensor& occupied, double gamma, double alpha) {
  TORCH_CHECK(logits.dim() == 2 && logits.size(1) == 2 && occupied.dim() == 1 && occupied.size(0) == logits.size(0),
              "refine_focal_loss: expected logits (N, 2) and occupied (N), got ", logits.sizes(), " and ",
              occupied.sizes());
  if (logits.size(0) == 0) return logits.sum() * 0;
  const auto occ = occupied.to(logits.scalar_type());
  const auto target = torch::stack({1 - occ, occ}, 1);  // one-hot: channel 1 = occupied
  const auto p = torch::sigmoid(logits);
  // mmdet: BCE-with-logits · (α t + (1 − α)(1 − t)) · p_t^γ with p_t = (1 − p) t + p (1 − t).
  const auto bce = -(target * torch::log_sigmoid(logits) + (1 - target) * torch::log_sigmoid(-logits));
  const auto pt = (1 - p) * target + p * (1 - target);
  const auto weight = (alpha * target + (1 - alpha) * (1 - target)) * pt.pow(gamma);
  return (bce * weight).mean();
}

std::map<std::string, torch::Tensor> occupancy_losses(const OccupancyLossConfig& cfg, const torch::Tensor& logits,
                                                      const torch::Tensor& labels, const torch::Tensor& valid,
                                                      const torch::Tensor& refine_logits) {
  TORCH_CHECK(logits.dim() == 4 && labels.sizes() == logits.sizes().slice(0, 3) && valid.sizes() == labels.sizes(),
              "occupancy_losses: expected logits (X, Y, Z, C), labels and valid (X, Y, Z), got ", logits.sizes(), ", ",
              labels.sizes(), ", ", valid.sizes());
  const int64_t c = logits.size(3);
  const auto mask = valid.to(torch::kBool).reshape(-1);
  const auto flat_logits = logits.reshape({-1, c}).index({mask});
  const auto flat_labels = labels.reshape(-1).index({mask}).to(torch::kInt64);
  std::map<std::string, torch::Tensor> out;
  out["loss_occ"] = cfg.kind == OccupancyLossKind::CeOhem
                        ? ce_ohem_loss(flat_logits, flat_labels, cfg.class_weights, cfg.top_ratio, cfg.top_weight)
                        : mean_cross_entropy(flat_logits, flat_labels);
  if (cfg.use_refine_loss && refine_logits.defined()) {
    TORCH_CHECK(refine_logits.dim() == 4 && refine_logits.size(3) == 2 &&
                    refine_logits.sizes().slice(0, 3) == labels.sizes(),
                "occupancy_losses: expected refine logits (X, Y, Z, 2), got ", refine_logits.sizes());
    const auto r = refine_logits.reshape({-1, 2}).index({mask});
    out["loss_refine"] = cfg.refine_weight * refine_focal_loss(r, flat_labels != c - 1, cfg.focal_gamma, cfg.focal_alpha);
  } else {
    out["loss_refine"] = logits.sum() * 0;  // keeps every parameter in the graph, as the official head does
  }
  return out;
}

}  // namespace cvtocc
