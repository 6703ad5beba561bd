// The training step's fast paths against its plain paths (issue 34): from the same weights one step of each in
// float64 gives the same loss and every gradient to 1e-9 relative, for CVT-Occ and BEVFormer with a history; and
// the bfloat16 option (core/precision.h) gives a step near the float32 one, float32 gradients, and leaves
// autocast as it found it.
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <map>
#include <memory>
#include <stdexcept>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/core/autocast_state.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/precision.h"
#include "cvtocc/models/solofusion_network.h"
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

// `weight_noise` > 0: every weight multiplied by 1 + u, u uniform in ±weight_noise (drawn from `noise_seed`), the
// conditioning control of the bfloat16 tests.
StepRun run_step(const ModelConfig& model, torch::ScalarType type, bool fast, TrainingPrecision precision,
                 double weight_noise = 0.0, uint64_t noise_seed = 0) {
  torch::manual_seed(5);  // the same weights for every run
  auto net = make_occupancy_model(model, step_grid());
  net->reset_parameters();
  net->to(type);
  if (weight_noise > 0) {
    torch::manual_seed(noise_seed);
    torch::NoGradGuard no_grad;
    for (auto& p : net->parameters()) p.mul_(1 + weight_noise * (2 * torch::rand_like(p) - 1));
  }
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

// How far bfloat16 may move a gradient depends on how sensitive the network's float32 gradient is at these weights:
// the control moves every float32 weight by bfloat16's rounding error (a relative 2^-9) and takes the float32
// gradient again. Per top-level module (and over all parameters), bfloat16's distance from the float32 gradient
// (1 − cosine) must stay within 5 times the controls' (two draws, averaged), and its cosine positive: a lost, cut or
// sign-flipped gradient gives a cosine near 0 or below, while rounding that compounds through the layers gives a
// small multiple of the control's (2-3 for each family when this was written).
void expect_bfloat16_within_its_conditioning(const ModelConfig& model) {
  const auto f32 = run_step(model, torch::kFloat32, true, TrainingPrecision::Float32);
  const auto bf16 = run_step(model, torch::kFloat32, true, TrainingPrecision::BFloat16);
  const std::vector<StepRun> controls = {
      run_step(model, torch::kFloat32, true, TrainingPrecision::Float32, 1.0 / 512, 99),
      run_step(model, torch::kFloat32, true, TrainingPrecision::Float32, 1.0 / 512, 7)};
  // Per module ("" for all): sums of a·b, a·a and b·b against the float32 gradient b.
  auto sums = [&](const StepRun& a) {
    std::map<std::string, std::array<double, 3>> out;
    EXPECT_EQ(a.grads.size(), f32.grads.size());
    for (size_t i = 0; i < std::min(a.grads.size(), f32.grads.size()); ++i) {
      EXPECT_EQ(a.grads[i].first, f32.grads[i].first);
      const auto x = a.grads[i].second.to(torch::kFloat64), y = f32.grads[i].second.to(torch::kFloat64);
      const std::array<double, 3> d{(x * y).sum().item<double>(), (x * x).sum().item<double>(),
                                    (y * y).sum().item<double>()};
      const auto& name = a.grads[i].first;
      for (const std::string& key : {std::string(), name.substr(0, name.find('.'))}) {
        for (int k = 0; k < 3; ++k) out[key][k] += d[k];
      }
    }
    return out;
  };
  auto cosine = [](const std::array<double, 3>& s) { return s[0] / std::sqrt(s[1] * s[2]); };
  // Per parameter where the controls say its gradient is well conditioned (a bias summed over every position may
  // not be: the controls put some below 0): a sign flip or a lost gradient of one parameter shows there.
  for (size_t i = 0; i < f32.grads.size() && i < bf16.grads.size(); ++i) {
    auto one = [&](const StepRun& a) {
      const auto x = a.grads[i].second.to(torch::kFloat64), y = f32.grads[i].second.to(torch::kFloat64);
      return cosine({(x * y).sum().item<double>(), (x * x).sum().item<double>(), (y * y).sum().item<double>()});
    };
    if (f32.grads[i].second.abs().max().item<float>() == 0.0f) continue;
    if (std::min(one(controls[0]), one(controls[1])) > 0.8) EXPECT_GT(one(bf16), 0.3) << f32.grads[i].first;
  }
  const auto b = sums(bf16);
  const auto c0 = sums(controls[0]), c1 = sums(controls[1]);
  for (const auto& [module, s] : b) {
    const double cos_bf16 = cosine(s);
    const double control = 1 - (cosine(c0.at(module)) + cosine(c1.at(module))) / 2;
    const std::string what = module.empty() ? "all parameters" : module;
    // The table docs/performance.md §6 quotes: bfloat16's cosine, the controls' mean cosine, the distances' ratio.
    std::printf("  %-26s bfloat16 %.3f  controls %.3f  ratio %.1f\n", what.c_str(), cos_bf16, 1 - control,
                (1 - cos_bf16) / control);
    EXPECT_GT(cos_bf16, 0.0) << what;
    EXPECT_LT(1 - cos_bf16, 5 * control) << what << ": bfloat16's cosine " << cos_bf16 << ", the controls' "
                                          << 1 - control;
  }
}

TEST(TrainingStepPrecision, BFloat16StaysWithinWhatTheFloat32GradientsConditioningAllows) {
  expect_bfloat16_within_its_conditioning(step_model(FusionKind::CostVolume));
  expect_bfloat16_within_its_conditioning(step_model(FusionKind::TemporalSelfAttention));
  ModelConfig m = testing::tiny_solofusion_model();
  m.solofusion.bev_encoder_strides = {1, 1};  // the test's 25 x 25 BEV is odd
  expect_bfloat16_within_its_conditioning(m);
}

// SOLOFusion under bfloat16: its gradients disagree with float32's more than the other families' do (a cosine of
// 0.67 in the backbone at this initialisation, against 0.92 for CVT-Occ), because its float32 gradient is itself
// that sensitive: moving the weights by bfloat16's rounding error alone gives 0.89 there (CVT-Occ: 0.96), and
// bfloat16 moves it by the same small multiple of that as it does CVT-Occ's (the test above). This was refused
// until that was found. Its step takes the option like the others, and a stream it trains keeps float32 state.
TEST(TrainingStepPrecision, BFloat16SoloFusionStepsAStreamAndKeepsItsStateFloat32) {
  ModelConfig m = testing::tiny_solofusion_model();
  m.solofusion.bev_encoder_strides = {1, 1};
  expect_bfloat16_step_near_float32(m, 0.9, -1.0);  // per parameter: the conditioning test above says how near
  torch::manual_seed(5);
  auto net = make_occupancy_model(m, step_grid());
  net->reset_parameters();
  OptimizerConfig ocfg;
  AdamW optimizer(parameter_groups(*net, ocfg.backbone_lr_mult), ocfg);
  const Sample all = step_sample(torch::kFloat32);
  auto stream = net->new_stream({});
  StepSync sync;
  sync.streams.push_back(stream.get());
  for (int64_t t = 1; t < 3; ++t) {  // frames 1 and 2 of the scene: the second continues the first's stream
    Sample s = all;
    s.images = all.images.slice(0, t, t + 1);
    s.ego2img = all.ego2img.slice(0, t, t + 1);
    s.ego2global = all.ego2global.slice(0, t, t + 1);
    s.prev_bev_exists = all.prev_bev_exists.slice(0, t, t + 1);
    s.indices = {t};
    s.scenes = {"scene"};
    s.frame_indices = {t};
    const auto out = training_step(*net, optimizer, OccupancyLossConfig{}, std::vector<const Sample*>{&s}, 1e-3,
                                   ocfg.grad_clip, sync, TrainingPrecision::BFloat16);
    EXPECT_TRUE(std::isfinite(out.loss));
    EXPECT_TRUE(out.update.applied);
    EXPECT_EQ(out.history_frames, t == 1 ? 0 : static_cast<int64_t>(m.solofusion.history_indices.size()));
    const auto& h = dynamic_cast<const SoloFusionHistory&>(*stream);
    ASSERT_FALSE(h.bevs.empty());
    for (const auto& b : h.bevs) EXPECT_EQ(b.scalar_type(), torch::kFloat32);
    for (const auto& f : h.stereo_features) EXPECT_EQ(f.scalar_type(), torch::kFloat32);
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

