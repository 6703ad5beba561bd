// The training step's fast paths against its plain paths (issue 34): from the same weights one step of each in
// float64 gives the same loss and every gradient to 1e-9 relative, for CVT-Occ and BEVFormer with a history; and
// the bfloat16 option (core/precision.h) gives a step near the float32 one, float32 gradients, and leaves
// autocast as it found it.
#include <cmath>
#include <memory>
#include <stdexcept>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/core/autocast_state.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/precision.h"
#include "cvtocc/train/adamw.h"
#include "cvtocc/train/training_step.h"
#include "../models/tiny_network.h"

namespace cvtocc {
namespace {

// The tiny family's network, narrower (tiny_training_test's), with three fusion slots: two history frames.
ModelConfig step_model(FusionKind kind) { return testing::narrow_tiny_model(kind, 3); }

GridConfig step_grid() {
  GridConfig g;
  g.voxel_size = {3.2, 3.2, 1.6};  // 25 x 25 x 4
  return g;
}

// Three frames of one scene, the ego 1.5 m further each frame; the toy scene's labels for the current one.
Sample step_sample(torch::ScalarType type) {
  constexpr int64_t T = 3, H = 64, W = 96;
  torch::manual_seed(11);
  Sample s;
  s.images = (torch::rand({T, 5, 3, H, W}) * 255).to(type);
  s.ego2img = testing::waymo_rig_ego2img(W, H).unsqueeze(0).repeat({T, 1, 1, 1});
  s.ego2global = torch::eye(4, torch::kFloat64).repeat({T, 1, 1});
  for (int64_t t = 0; t < T; ++t) s.ego2global[t][0][3] = 1.5 * static_cast<double>(t);
  s.prev_bev_exists = torch::tensor({false, true, true});
  s.indices = {0, 1, 2};
  s.scenes = {"scene", "scene", "scene"};
  s.frame_indices = {0, 1, 2};
  s.image_height = H;
  s.image_width = W;
  s.semantics = testing::toy_labels().to(torch::kUInt8);
  s.valid = torch::ones({25, 25, 4}, torch::kBool);
  return s;
}

struct StepRun {
  double loss = 0;
  std::vector<std::pair<std::string, torch::Tensor>> grads;
  int64_t history_frames = 0;
};

StepRun run_step(const ModelConfig& model, torch::ScalarType type, bool fast, TrainingPrecision precision) {
  torch::manual_seed(5);  // the same weights for every run
  auto net = make_occupancy_model(model, step_grid());
  net->reset_parameters();
  net->to(type);
  net->set_fast_paths(fast);
  OptimizerConfig ocfg;
  AdamW optimizer(parameter_groups(*net, ocfg.backbone_lr_mult), ocfg);
  optimizer.set_fused(fast);
  Sample sample = step_sample(type);
  StepSync sync;
  std::unique_ptr<StreamState> stream;
  if (net->trains_by_streaming()) {
    // SOLOFusion trains one frame at a time against its stream's state: the current frame, a fresh stream.
    sample.images = sample.images.slice(0, 2);
    sample.ego2img = sample.ego2img.slice(0, 2);
    sample.ego2global = sample.ego2global.slice(0, 2);
    sample.prev_bev_exists = sample.prev_bev_exists.slice(0, 2);
    sample.indices = {2};
    sample.scenes = {"scene"};
    sample.frame_indices = {2};
    stream = net->new_stream({});
    sync.streams.push_back(stream.get());
  }
  const auto out = training_step(*net, optimizer, OccupancyLossConfig{}, std::vector<const Sample*>{&sample}, 1e-3,
                                 ocfg.grad_clip, sync, precision);
  StepRun r;
  r.loss = out.loss;
  r.history_frames = out.history_frames;
  for (const auto& p : net->named_parameters()) {
    if (p.value().grad().defined()) r.grads.emplace_back(p.key(), p.value().grad().clone());
  }
  return r;
}

double relative_error(const torch::Tensor& a, const torch::Tensor& b) {
  const auto x = a.to(torch::kFloat64), y = b.to(torch::kFloat64);
  return (x - y).abs().max().item<double>() / std::max(1e-300, y.abs().max().item<double>());
}

void expect_fast_equals_plain_in_float64(FusionKind kind) {
  const auto fast = run_step(step_model(kind), torch::kFloat64, true, TrainingPrecision::Float32);
  const auto plain = run_step(step_model(kind), torch::kFloat64, false, TrainingPrecision::Float32);
  ASSERT_EQ(fast.history_frames, 2);  // the history pass ran: its fast paths are under test too
  EXPECT_LT(std::abs(fast.loss - plain.loss), 1e-9 * std::abs(plain.loss)) << fast.loss << " vs " << plain.loss;
  ASSERT_EQ(fast.grads.size(), plain.grads.size());
  ASSERT_GT(fast.grads.size(), 50u);
  for (size_t i = 0; i < fast.grads.size(); ++i) {
    ASSERT_EQ(fast.grads[i].first, plain.grads[i].first);
    const auto& g = plain.grads[i].second;
    if (g.abs().max().item<double>() == 0.0) {
      EXPECT_EQ(fast.grads[i].second.abs().max().item<double>(), 0.0) << fast.grads[i].first;
      continue;
    }
    EXPECT_LT(relative_error(fast.grads[i].second, g), 1e-9) << fast.grads[i].first;
  }
}

TEST(TrainingStepFastPaths, CvtOccEqualsThePlainPathsInFloat64) {
  expect_fast_equals_plain_in_float64(FusionKind::CostVolume);
}

TEST(TrainingStepFastPaths, BevFormerEqualsThePlainPathsInFloat64) {
  expect_fast_equals_plain_in_float64(FusionKind::TemporalSelfAttention);
}

// bfloat16 is an approximation: the loss within 2 %, yet not float32's (autocast did act), the gradient pointing
// the same way (its cosine with the float32 gradient over all parameters, and per parameter for those with a
// gradient), each float32, and autocast off again after the step. At this random initialisation a gradient is a
// small sum of large terms of both signs, so bfloat16's rounding shows: for CVT-Occ the cosine was 0.95 over all
// parameters, 0.78 at the least (a neck bias, a sum over every position) when this test was written; a lost or
// wrong gradient (the autocast cache's, a sign) gives 0 or less. Every network family takes the option: CVT-Occ,
// BEVFormer (temporal self-attention) and SOLOFusion (stereo, voxel pooling, its own encoder).
void expect_bfloat16_step_near_float32(const ModelConfig& model, double min_cosine = 0.9,
                                       double min_parameter_cosine = 0.7) {
  const auto f32 = run_step(model, torch::kFloat32, true, TrainingPrecision::Float32);
  const auto bf16 = run_step(model, torch::kFloat32, true, TrainingPrecision::BFloat16);
  EXPECT_FALSE(active_autocast_type(torch::kCPU).has_value());
  EXPECT_NE(bf16.loss, f32.loss);
  EXPECT_LT(std::abs(bf16.loss - f32.loss), 0.02 * std::abs(f32.loss)) << bf16.loss << " vs " << f32.loss;
  // Every parameter gets its gradient (autocast's cast cache would hand the forward the history pass's casts).
  ASSERT_EQ(bf16.grads.size(), f32.grads.size());
  ASSERT_GT(f32.grads.size(), 20u);
  double dot = 0, na = 0, nb = 0;
  for (size_t i = 0; i < f32.grads.size(); ++i) {
    ASSERT_EQ(bf16.grads[i].first, f32.grads[i].first);
    EXPECT_EQ(bf16.grads[i].second.scalar_type(), torch::kFloat32) << bf16.grads[i].first;
    const auto a = bf16.grads[i].second.to(torch::kFloat64), b = f32.grads[i].second.to(torch::kFloat64);
    const double ab = (a * b).sum().item<double>(), aa = (a * a).sum().item<double>(), bb = (b * b).sum().item<double>();
    if (bb > 0) EXPECT_GT(ab / std::sqrt(aa * bb), min_parameter_cosine) << bf16.grads[i].first;
    dot += ab;
    na += aa;
    nb += bb;
  }
  EXPECT_GT(dot / std::sqrt(na * nb), min_cosine);
}

TEST(TrainingStepPrecision, BFloat16CvtOccStepIsNearTheFloat32Step) {
  expect_bfloat16_step_near_float32(step_model(FusionKind::CostVolume));
}

TEST(TrainingStepPrecision, BFloat16BevFormerStepIsNearTheFloat32Step) {
  expect_bfloat16_step_near_float32(step_model(FusionKind::TemporalSelfAttention));
}

// SOLOFusion's bfloat16 step ran (the stereo grid and its custom ops take float32) but its gradients disagreed
// with float32's beyond rounding (a cosine of 0.67 in most backbone layers, below 0 in one parameter) when this
// was written: the option is refused for it, in one line, until that is understood.
TEST(TrainingStepPrecision, BFloat16IsRefusedForSoloFusion) {
  ModelConfig m = testing::tiny_solofusion_model();
  m.solofusion.bev_encoder_strides = {1, 1};  // the test's 25 x 25 BEV is odd
  EXPECT_NO_THROW(run_step(m, torch::kFloat32, true, TrainingPrecision::Float32));
  try {
    run_step(m, torch::kFloat32, true, TrainingPrecision::BFloat16);
    ADD_FAILURE() << "bfloat16 SOLOFusion was not refused";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("not available for SOLOFusion"), std::string::npos) << e.what();
  }
  EXPECT_FALSE(active_autocast_type(torch::kCPU).has_value());
}

TEST(TrainingStepPrecision, ScopesAndIslandsNestAndRestore) {
  EXPECT_FALSE(active_autocast_type(torch::kCPU).has_value());
  {
    const AutocastScope off(TrainingPrecision::Float32, torch::kCPU);
    EXPECT_FALSE(active_autocast_type(torch::kCPU).has_value());
  }
  {
    const AutocastScope on(TrainingPrecision::BFloat16, torch::kCPU);
    ASSERT_TRUE(active_autocast_type(torch::kCPU).has_value());
    EXPECT_EQ(*active_autocast_type(torch::kCPU), torch::kBFloat16);
    const auto a = torch::randn({8, 8}), b = torch::randn({8, 8});
    EXPECT_EQ(torch::mm(a, b).scalar_type(), torch::kBFloat16);
    {
      const Float32Island island;
      EXPECT_FALSE(active_autocast_type(torch::kCPU).has_value());
      EXPECT_EQ(torch::mm(a, b).scalar_type(), torch::kFloat32);
    }
    EXPECT_EQ(torch::mm(a, b).scalar_type(), torch::kBFloat16);
    EXPECT_EQ(float32_input(torch::mm(a, b)).scalar_type(), torch::kFloat32);
  }
  EXPECT_FALSE(active_autocast_type(torch::kCPU).has_value());
  EXPECT_EQ(torch::mm(torch::randn({2, 2}), torch::randn({2, 2})).scalar_type(), torch::kFloat32);
  // Scopes nest (the inner one's exit leaves the outer one on), and an exception leaves through the destructors.
  {
    const AutocastScope outer(TrainingPrecision::BFloat16, torch::kCPU);
    { const AutocastScope inner(TrainingPrecision::BFloat16, torch::kCPU); }
    EXPECT_TRUE(active_autocast_type(torch::kCPU).has_value());
  }
  EXPECT_FALSE(active_autocast_type(torch::kCPU).has_value());
  try {
    const AutocastScope on(TrainingPrecision::BFloat16, torch::kCPU);
    const Float32Island island;
    throw std::runtime_error("out");
  } catch (const std::runtime_error&) {
  }
  EXPECT_FALSE(active_autocast_type(torch::kCPU).has_value());
  EXPECT_EQ(torch::mm(torch::randn({2, 2}), torch::randn({2, 2})).scalar_type(), torch::kFloat32);
  // A device autocast has no switch for is refused in one line.
  EXPECT_THROW(AutocastScope(TrainingPrecision::BFloat16, torch::Device("meta")), c10::Error);
}

}  // namespace
}  // namespace cvtocc
