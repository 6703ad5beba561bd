#include "cvtocc/losses/occupancy_losses.h"

#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace cvtocc {
namespace {

TEST(CeOhem, LiteralValue) {
  // ℓ = 3·log(1 + e^-2), 3·log(1 + e); k = max(floor(0.2·2), 1) = 1: mean + 4·max.
  const auto logits = torch::tensor({2.0, 0.0, 0.0, 1.0}, torch::kFloat64).view({2, 2});
  const auto labels = torch::tensor({0, 0}, torch::kInt64);
  EXPECT_NEAR(ce_ohem_loss(logits, labels, {3.0, 1.0}).item<double>(), 17.91942479806047, 1e-12);
}

TEST(CeOhem, MatchesItsDefinitionOnRandomInputs) {
  torch::manual_seed(1);
  const auto logits = torch::randn({57, 16}, torch::kFloat64);
  const auto labels = torch::randint(0, 16, {57}, torch::kInt64);
  const auto& w = waymo_class_weights();
  std::vector<double> per;
  for (int64_t i = 0; i < 57; ++i) {
    const auto row = logits[i];
    const double lse = torch::logsumexp(row, 0).item<double>();
    const int64_t y = labels[i].item<int64_t>();
    per.push_back(w[static_cast<size_t>(y)] * (lse - row[y].item<double>()));
  }
  double mean = 0;
  for (double v : per) mean += v / 57;
  std::sort(per.rbegin(), per.rend());
  double top = 0;
  for (int i = 0; i < 11; ++i) top += per[static_cast<size_t>(i)] / 11;  // floor(0.2 · 57) = 11
  EXPECT_NEAR(ce_ohem_loss(logits, labels, w).item<double>(), mean + 4 * top, 1e-10);
  EXPECT_EQ(w.size(), 16u);
  EXPECT_DOUBLE_EQ(w[13], 3.4607400626606317);
}

TEST(RefineFocal, LiteralValueAndGradient) {
  // Free voxel (target one-hot [1, 0]): −α(1−σ(0.5))² log σ(0.5) and −(1−α)σ(−1)² log(1−σ(−1)), mean of 2.
  auto logits = torch::tensor({0.5, -1.0}, torch::kFloat64).view({1, 2}).requires_grad_();
  const auto occupied = torch::tensor({false});
  const auto loss = refine_focal_loss(logits, occupied);
  EXPECT_NEAR(loss.item<double>(), 0.016943457880363198, 1e-12);
  loss.backward();
  // The closed-form derivatives (p = σ(x), γ = 2, α = 0.25, halved by the mean over the 2 channels):
  // target 1: α (1 − p)^γ (γ p ln p − (1 − p)); target 0: (1 − α) p^γ (p − γ (1 − p) ln(1 − p)).
  const auto sig = [](double x) { return 1 / (1 + std::exp(-x)); };
  const double p0 = sig(0.5), p1 = sig(-1.0);
  const double d0 = 0.25 * std::pow(1 - p0, 2) * (2 * p0 * std::log(p0) - (1 - p0)) / 2;
  const double d1 = 0.75 * std::pow(p1, 2) * (p1 - 2 * (1 - p1) * std::log(1 - p1)) / 2;
  EXPECT_NEAR(logits.grad()[0][0].item<double>(), d0, 1e-12);  // -0.0172421246688643
  EXPECT_NEAR(logits.grad()[0][1].item<double>(), d1, 1e-12);  // 0.01971792374158523
  // An occupied voxel (target [0, 1]) at the same logits: the roles of the channels and of α swap.
  const auto occ = refine_focal_loss(logits.detach(), torch::tensor({true}));
  EXPECT_NEAR(occ.item<double>(),
              (-0.75 * p0 * p0 * std::log(1 - p0) - 0.25 * std::pow(1 - p1, 2) * std::log(p1)) / 2, 1e-12);  // 0.2292629
}

TEST(OccupancyLosses, OnlyValidVoxelsCount) {
  torch::manual_seed(2);
  auto logits = torch::randn({4, 3, 2, 16}, torch::kFloat64);
  auto refine = torch::randn({4, 3, 2, 2}, torch::kFloat64);
  const auto labels = torch::randint(0, 16, {4, 3, 2}, torch::kInt64);
  auto valid = torch::zeros({4, 3, 2}, torch::kBool);
  valid[1].fill_(true);
  OccupancyLossConfig cfg;
  const auto a = occupancy_losses(cfg, logits, labels, valid, refine);
  // Changing invalid voxels changes nothing.
  auto logits2 = logits.clone(), refine2 = refine.clone();
  logits2[0].fill_(100.0);
  refine2[3].fill_(-50.0);
  const auto b = occupancy_losses(cfg, logits2, labels, valid, refine2);
  EXPECT_DOUBLE_EQ(a.at("loss_occ").item<double>(), b.at("loss_occ").item<double>());
  EXPECT_DOUBLE_EQ(a.at("loss_refine").item<double>(), b.at("loss_refine").item<double>());
  // The refine term is λ times the focal loss over the valid voxels, target = label != free.
  const auto m = valid.reshape(-1);
  const auto expected = 500.0 * refine_focal_loss(refine.reshape({-1, 2}).index({m}), labels.reshape(-1).index({m}) != 15);
  EXPECT_NEAR(a.at("loss_refine").item<double>(), expected.item<double>(), 1e-12);
  // No refine logits: a zero that keeps the graph.
  auto l = logits.clone().requires_grad_();
  const auto none = occupancy_losses(cfg, l, labels, valid, torch::Tensor());
  EXPECT_EQ(none.at("loss_refine").item<double>(), 0.0);
  const auto zero = none.at("loss_refine");
  ASSERT_TRUE(zero.requires_grad());  // a constant zero would have no graph
  zero.backward();
  ASSERT_TRUE(l.grad().defined());
  EXPECT_EQ(l.grad().abs().sum().item<double>(), 0.0);
  // nuScenes: plain mean CE over the valid voxels.
  cfg.kind = OccupancyLossKind::CrossEntropy;
  const auto ce = occupancy_losses(cfg, logits, labels, valid, refine).at("loss_occ");
  const auto ref = torch::nn::functional::cross_entropy(logits.reshape({-1, 16}).index({m}), labels.reshape(-1).index({m}));
  EXPECT_NEAR(ce.item<double>(), ref.item<double>(), 1e-12);
  // No valid voxel at all: zero, not NaN.
  EXPECT_EQ(occupancy_losses(cfg, logits, labels, torch::zeros_like(valid), refine).at("loss_occ").item<double>(), 0.0);
}

}  // namespace
}  // namespace cvtocc

TEST(PowerClassWeights, FollowTheFrequencyRatioWithFreeAtOne) {
  // free 1000 voxels; class 0: 10 (ratio 100), class 1: 1000 (ratio 1), class 2: none.
  const auto w = cvtocc::power_class_weights({10, 1000, 0, 1000}, 0.5);
  ASSERT_EQ(w.size(), 4u);
  EXPECT_DOUBLE_EQ(w[0], 10.0);
  EXPECT_DOUBLE_EQ(w[1], 1.0);
  EXPECT_DOUBLE_EQ(w[2], 10.0);  // absent: the largest present weight
  EXPECT_DOUBLE_EQ(w[3], 1.0);
  const auto flat = cvtocc::power_class_weights({10, 1000, 0, 1000}, 0.0);
  for (double x : flat) EXPECT_DOUBLE_EQ(x, 1.0);
}
