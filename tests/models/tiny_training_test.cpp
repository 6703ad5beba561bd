// A tiny model overfits one synthetic sample: a few AdamW steps on CE-OHEM (+ the refine loss with history)
// must lower the loss.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/losses/occupancy_losses.h"
#include "cvtocc/models/occupancy_network.h"
#include "tiny_network.h"

namespace cvtocc {
namespace {

// The tiny family's network, narrower still: 32 wide, one encoder layer, two fusion slots.
ModelConfig tiny(FusionKind kind) { return testing::narrow_tiny_model(kind, 2); }

void expect_falling_loss(FusionKind kind) {
  torch::manual_seed(7);
  GridConfig grid;
  grid.voxel_size = {3.2, 3.2, 1.6};  // 25 x 25 x 4
  OccupancyNetwork net(tiny(kind), grid);
  net->train();
  OccupancyLossConfig loss_cfg;
  torch::optim::AdamW opt(net->parameters(), torch::optim::AdamWOptions(2e-3).weight_decay(0.01));
  const auto images = torch::rand({5, 3, 64, 96}) * 255;
  const auto ego2img = testing::waymo_rig_ego2img(96, 64);
  const auto labels = testing::toy_labels();
  torch::Tensor history, poses;
  if (kind != FusionKind::None) {
    history = torch::randn({1, 625, 32});
    poses = torch::eye(4, torch::kFloat64).repeat({2, 1, 1});
    poses[0][0][3] = -1.0;
  }
  std::vector<double> losses;
  for (int step = 0; step < 8; ++step) {
    losses.push_back(testing::overfit_step(opt, loss_cfg, net->forward(images, ego2img, 64, 96, history, poses), labels));
    ASSERT_TRUE(std::isfinite(losses.back()));
  }
  EXPECT_LT(losses.back(), 0.7 * losses.front()) << losses.front() << " -> " << losses.back();
}

TEST(TinyTraining, SingleFrameLossFalls) { expect_falling_loss(FusionKind::None); }
TEST(TinyTraining, CostVolumeLossFalls) { expect_falling_loss(FusionKind::CostVolume); }

}  // namespace
}  // namespace cvtocc
