// A tiny model overfits one synthetic sample: a few AdamW steps on CE-OHEM (+ the refine loss with history)
// must lower the loss.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/losses/occupancy_losses.h"
#include "cvtocc/models/occupancy_network.h"

namespace cvtocc {
namespace {

ModelConfig tiny(FusionKind kind) {
  ModelConfig m;
  m.backbone.depth = 18;
  m.backbone.style = "pytorch";
  m.backbone.frozen_stages = -1;
  m.backbone.dcn_stages = {0, 0, 0, 1};
  m.backbone.norm_eval = false;
  m.backbone.norm_requires_grad = true;
  m.neck.out_channels = m.encoder.embed_dims = 32;
  m.encoder.num_layers = 1;
  m.encoder.num_heads = 4;
  m.encoder.ffn_channels = 64;
  m.encoder.dropout = 0.0;
  m.decoder.conv_num = 1;
  m.decoder.aspp_dilations = {1, 2};
  m.decoder.pillar_h = 2;
  m.positional_height_rows = 4;
  m.fusion.kind = kind;
  m.fusion.slots = 2;
  m.fusion.temporal_net_plan = {4, 8, 8, 4};
  return m;
}

torch::Tensor front_cameras(int64_t N, double w, double h) {
  std::vector<torch::Tensor> mats;
  for (int64_t c = 0; c < N; ++c) {
    const double yaw = 2.0 * M_PI * c / N;
    auto R = torch::tensor({{std::sin(yaw), -std::cos(yaw), 0.0}, {0.0, 0.0, -1.0}, {std::cos(yaw), std::sin(yaw), 0.0}},
                           torch::kFloat64);
    auto E = torch::eye(4, torch::kFloat64);
    E.slice(0, 0, 3).slice(1, 0, 3).copy_(R);
    auto K = torch::eye(4, torch::kFloat64);
    K[0][0] = K[1][1] = w / 2;
    K[0][2] = w / 2;
    K[1][2] = h / 2;
    mats.push_back(torch::matmul(K, E));
  }
  return torch::stack(mats);
}

void expect_falling_loss(FusionKind kind) {
  torch::manual_seed(7);
  GridConfig grid;
  grid.voxel_size = {3.2, 3.2, 1.6};  // 25 x 25 x 4
  OccupancyNetwork net(tiny(kind), grid);
  net->train();
  OccupancyLossConfig loss_cfg;
  torch::optim::AdamW opt(net->parameters(), torch::optim::AdamWOptions(2e-3).weight_decay(0.01));
  const auto images = torch::rand({5, 3, 64, 96}) * 255;
  const auto ego2img = front_cameras(5, 96, 64);
  // Labels: ground (class 10) at z = 0, free (15) above, a "car" block (class 1) near the ego.
  auto labels = torch::full({25, 25, 4}, 15, torch::kInt64);
  labels.select(2, 0).fill_(10);
  labels.slice(0, 13, 16).slice(1, 11, 14).slice(2, 1, 3).fill_(1);
  const auto valid = torch::ones({25, 25, 4}, torch::kBool);
  torch::Tensor history, poses;
  if (kind != FusionKind::None) {
    history = torch::randn({1, 625, 32});
    poses = torch::eye(4, torch::kFloat64).repeat({2, 1, 1});
    poses[0][0][3] = -1.0;
  }
  std::vector<double> losses;
  for (int step = 0; step < 8; ++step) {
    const auto out = net->forward(images, ego2img, 64, 96, history, poses);
    const auto terms = occupancy_losses(loss_cfg, out.logits, labels, valid, out.refine_logits);
    auto total = torch::zeros({});
    for (const auto& [k, v] : terms) total = total + v;
    opt.zero_grad();
    total.backward();
    opt.step();
    losses.push_back(total.item<double>());
    ASSERT_TRUE(std::isfinite(losses.back()));
  }
  EXPECT_LT(losses.back(), 0.7 * losses.front()) << losses.front() << " -> " << losses.back();
}

TEST(TinyTraining, SingleFrameLossFalls) { expect_falling_loss(FusionKind::None); }
TEST(TinyTraining, CostVolumeLossFalls) { expect_falling_loss(FusionKind::CostVolume); }

}  // namespace
}  // namespace cvtocc
