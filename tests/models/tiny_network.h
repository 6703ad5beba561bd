// Shared fixtures of the network tests: the tiny family's model config (configs/tiny/bevformer_wotsa.yaml,
// as C++ for the suites below the config layer) and the synthetic Waymo-like camera rig.
#pragma once

#include <cmath>

#include <torch/optim/optimizer.h>
#include <torch/types.h>

#include "cvtocc/geometry/camera.h"
#include "cvtocc/losses/occupancy_losses.h"
#include "cvtocc/models/occupancy_network.h"
#include "cvtocc/models/solofusion_network.h"
#include "cvtocc/synth/camera_rig.h"

namespace cvtocc::testing {

/// The 50 x 50 x 8 grid of 1.6 x 1.6 x 0.8 m voxels.
inline GridConfig tiny_grid() {
  GridConfig g;
  g.voxel_size = {1.6, 1.6, 0.8};
  return g;
}

inline ModelConfig tiny_model(FusionKind kind = FusionKind::None) {
  ModelConfig m;
  m.backbone.depth = 18;
  m.backbone.style = ResNetStyle::Pytorch;
  m.backbone.frozen_stages = -1;
  m.backbone.dcn_stages = {0, 0, 0, 1};
  m.backbone.norm_eval = false;
  m.backbone.norm_requires_grad = true;
  m.neck.out_channels = 64;
  m.encoder.embed_dims = 64;
  m.encoder.num_layers = 2;
  m.encoder.num_heads = 4;
  m.encoder.ffn_channels = 128;
  m.encoder.dropout = 0.0;
  m.decoder.conv_num = 1;
  m.decoder.aspp_dilations = {1, 2};
  m.decoder.pillar_h = 2;
  m.decoder.predicter_hidden = 32;
  m.positional_height_rows = 8;
  m.fusion.kind = kind;
  m.fusion.slots = 3;
  m.fusion.temporal_net_plan = {4, 8, 8, 4};
  return m;
}

/// The tiny family's network, narrower still (the training tests'): 32 wide, one encoder layer, `slots` fusion
/// slots.
inline ModelConfig narrow_tiny_model(FusionKind kind, int64_t slots) {
  ModelConfig m = tiny_model(kind);
  m.neck.out_channels = m.encoder.embed_dims = 32;
  m.encoder.num_layers = 1;
  m.encoder.ffn_channels = 64;
  m.decoder.predicter_hidden = 0;
  m.positional_height_rows = 4;
  m.fusion.slots = slots;
  return m;
}

/// configs/tiny/solofusion.yaml's network: the tiny backbone and head with SOLOFusion's BEV path shrunk alike.
inline ModelConfig tiny_solofusion_model() {
  ModelConfig m = tiny_model();
  m.type = ModelType::SoloFusion;
  m.backbone.out_indices = {0, 1, 2, 3};
  auto& s = m.solofusion;
  s.neck_channels = {16, 16, 16, 16};
  s.view_transformer.depth_bins = {2.0, 58.0, 2.0};
  s.view_transformer.channels = 16;
  s.view_transformer.depth_channels = 32;
  s.view_transformer.depth_blocks = 1;
  s.stereo.channels = 16;
  s.stereo.groups = 4;
  s.stereo_neck_channels = {16, 16, 16, 16};
  s.pre_process_blocks = 1;
  s.fused_channels = 32;
  s.bev_encoder_blocks = {1, 1};
  s.bev_encoder_channels = {32, 64};
  s.bev_encoder_strides = {1, 2};
  s.bev_encoder_output_ids = {0, 1};
  s.bev_neck_channels = {32, 32};
  return m;
}

/// The scene the tiny-training tests overfit, on a 25 x 25 x 4 grid: ground (class 10) at z = 0, free (15)
/// above, a "car" block (class 1) near the ego.
inline torch::Tensor toy_labels() {
  auto labels = torch::full({25, 25, 4}, 15, torch::kInt64);
  labels.select(2, 0).fill_(10);
  labels.slice(0, 13, 16).slice(1, 11, 14).slice(2, 1, 3).fill_(1);
  return labels;
}

/// One optimiser step on the losses of `out` against `labels` (every voxel valid); the loss before the step.
inline double overfit_step(torch::optim::Optimizer& opt, const OccupancyLossConfig& cfg, const NetworkOutput& out,
                           const torch::Tensor& labels) {
  const auto valid = torch::ones(labels.sizes(), torch::kBool);
  auto total = torch::zeros({});
  for (const auto& [k, v] : occupancy_losses(cfg, out.logits, labels, valid, out.refine_logits)) total = total + v;
  opt.zero_grad();
  total.backward();
  opt.step();
  return total.item<double>();
}

/// ego2img (5, 4, 4) float64 of the synthetic Waymo-like rig for a front image of width x height.
inline torch::Tensor waymo_rig_ego2img(int64_t width, int64_t height) {
  return stack_ego2img(synth::make_rig(synth::RigKind::Waymo5, width, height));
}

}  // namespace cvtocc::testing
