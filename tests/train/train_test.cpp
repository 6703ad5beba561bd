#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/core/error.h"
#include "cvtocc/data/safetensors.h"
#include "cvtocc/train/adamw.h"
#include "cvtocc/train/checkpoint.h"
#include "cvtocc/train/lr_schedule.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

struct TwoLayer : torch::nn::Module {
  TwoLayer() {
    img_backbone = register_module("img_backbone", torch::nn::Linear(4, 3));
    head = register_module("head", torch::nn::Linear(3, 2));
    frozen = register_parameter("frozen", torch::ones({2}), /*requires_grad=*/false);
  }
  torch::Tensor forward(const torch::Tensor& x) { return head(torch::tanh(img_backbone(x))); }
  torch::nn::Linear img_backbone{nullptr}, head{nullptr};
  torch::Tensor frozen;
};

TEST(AdamW, GroupsPutTheBackboneApartAndLeaveFrozenParametersOut) {
  TwoLayer m;
  const auto groups = parameter_groups(m, 0.1);
  ASSERT_EQ(groups.size(), 2u);
  EXPECT_EQ(groups[0].name, "backbone");
  EXPECT_DOUBLE_EQ(groups[0].lr_mult, 0.1);
  EXPECT_EQ(groups[0].params.size(), 2u);
  EXPECT_EQ(groups[0].params[0].first, "img_backbone.weight");
  EXPECT_EQ(groups[1].params.size(), 2u);  // head.weight, head.bias; "frozen" is left out
}

TEST(AdamW, MatchesTorchAdamWWithGroupLearningRates) {
  torch::manual_seed(0);
  TwoLayer ours, theirs;
  {
    torch::NoGradGuard g;
    for (size_t i = 0; i < ours.parameters().size(); ++i) theirs.parameters()[i].copy_(ours.parameters()[i]);
  }
  OptimizerConfig cfg;
  cfg.lr = 1e-2;
  cfg.weight_decay = 0.05;
  AdamW mine(parameter_groups(ours, 0.1), cfg);
  std::vector<torch::optim::OptimizerParamGroup> tg;
  tg.emplace_back(std::vector<torch::Tensor>{theirs.img_backbone->weight, theirs.img_backbone->bias},
                  std::make_unique<torch::optim::AdamWOptions>(1e-3));
  tg.emplace_back(std::vector<torch::Tensor>{theirs.head->weight, theirs.head->bias},
                  std::make_unique<torch::optim::AdamWOptions>(1e-2));
  for (auto& g : tg) static_cast<torch::optim::AdamWOptions&>(g.options()).weight_decay(0.05);
  torch::optim::AdamW reference(tg, torch::optim::AdamWOptions(1e-2).weight_decay(0.05));
  for (int step = 0; step < 6; ++step) {
    const auto x = torch::randn({5, 4});
    mine.zero_grad();
    ours.forward(x).pow(2).sum().backward();
    mine.step();
    reference.zero_grad();
    theirs.forward(x).pow(2).sum().backward();
    reference.step();
  }
  for (size_t i = 0; i < ours.parameters().size(); ++i) {
    EXPECT_LT((ours.parameters()[i] - theirs.parameters()[i]).abs().max().item<float>(), 1e-6) << i;
  }
}

// The one-pass update against the reference's ATen calls: the same parameters and optimizer state after several
// steps, float32 to rounding and float64 tightly, on sizes that are not multiples of any vector width; with and
// without weight decay.
TEST(AdamW, FusedUpdateMatchesTheReference) {
  for (auto dtype : {torch::kFloat32, torch::kFloat64}) {
    for (double decay : {0.0, 0.05}) {
      torch::manual_seed(3);
      const std::vector<std::vector<int64_t>> shapes{{7}, {3, 5}, {64, 33}, {2, 3, 3, 3}, {40000}};
      std::vector<torch::Tensor> a, b;
      for (const auto& shape : shapes) {
        a.push_back(torch::randn(shape, dtype).requires_grad_());
        b.push_back(a.back().detach().clone().requires_grad_());
      }
      const auto group = [](const std::vector<torch::Tensor>& ps) {
        ParamGroup g{"others", 1.0, {}};
        for (size_t i = 0; i < ps.size(); ++i) g.params.emplace_back("p" + std::to_string(i), ps[i]);
        return std::vector<ParamGroup>{g};
      };
      OptimizerConfig cfg;
      cfg.lr = 1e-2;
      cfg.weight_decay = decay;
      AdamW fused(group(a), cfg), reference(group(b), cfg);
      reference.set_fused(false);
      for (int step = 0; step < 5; ++step) {
        for (size_t i = 0; i < a.size(); ++i) {
          const auto g = torch::randn(a[i].sizes(), dtype) * (step + 1);
          a[i].mutable_grad() = g.clone();
          b[i].mutable_grad() = g.clone();
        }
        fused.step();
        reference.step();
      }
      const double tol = dtype == torch::kFloat32 ? 1e-6 : 1e-13;
      for (size_t i = 0; i < a.size(); ++i) {
        EXPECT_LT((a[i] - b[i]).abs().max().item<double>(), tol) << i;
      }
      const auto sa = fused.state(), sb = reference.state();
      ASSERT_EQ(sa.size(), sb.size());
      for (size_t k = 0; k < sa.size(); ++k) {
        EXPECT_EQ(sa[k].first, sb[k].first);
        const double scale = std::max(1.0, sb[k].second.abs().max().item<double>());
        EXPECT_LT((sa[k].second - sb[k].second).abs().max().item<double>(), tol * scale) << sa[k].first;
      }
    }
  }
}

TEST(AdamW, GradientNormMatchesTheReference) {
  torch::manual_seed(4);
  const std::vector<torch::Tensor> grads{torch::randn({100003}), torch::randn({3, 7}) * 1e3,
                                         torch::randn({5}, torch::kFloat64), torch::randn({4, 6}).t()};
  const double fast = gradient_norm(grads), ref = gradient_norm_reference(grads);
  EXPECT_NEAR(fast, ref, 1e-12 * ref);
  EXPECT_EQ(gradient_norm({}), 0.0);
  EXPECT_TRUE(std::isnan(gradient_norm({torch::full({3}, std::nanf(""))})));
}

TEST(AdamW, StateRoundTripsAndBadStateIsNamed) {
  torch::manual_seed(1);
  TwoLayer m;
  AdamW a(parameter_groups(m, 0.1), {});
  m.forward(torch::randn({3, 4})).sum().backward();
  a.step();
  const auto state = a.state();
  EXPECT_EQ(state.size(), 12u);  // 4 parameters x (exp_avg, exp_avg_sq, step)
  AdamW b(parameter_groups(m, 0.1), {});
  b.load_state(state, "ckpt.safetensors");
  const auto again = b.state();
  ASSERT_EQ(again.size(), state.size());
  for (size_t i = 0; i < state.size(); ++i) {
    EXPECT_EQ(again[i].first, state[i].first);
    EXPECT_TRUE(torch::equal(again[i].second, state[i].second));
  }
  auto bad = state;
  bad[0].second = torch::zeros({7});
  EXPECT_NE(test::error_message([&] { b.load_state(bad, "ckpt.safetensors"); }).find("ckpt.safetensors"), std::string::npos);
  NamedTensors unknown{{"optimizer/exp_avg/nope", torch::zeros({1})}};
  EXPECT_NE(test::error_message([&] { b.load_state(unknown, "ckpt.safetensors"); }).find("nope"), std::string::npos);
}

// A parameter that got a gradient once keeps a zeroed one (zero_grad), so a step that gives it none still updates
// it (decay, momentum). A run resumed from the state must update the same parameters: before load_state restored
// the gradients, a fresh process skipped them, and a run stopped before a frame without history (no gradient to
// the refinement) resumed to other losses.
TEST(AdamW, AResumedRunUpdatesTheParametersTheStraightRunUpdates) {
  torch::manual_seed(2);
  TwoLayer straight, resumed;
  OptimizerConfig cfg;
  cfg.weight_decay = 0.01;
  AdamW a(parameter_groups(straight, 0.1), cfg);
  const auto x = torch::randn({3, 4});
  a.zero_grad();
  straight.forward(x).sum().backward();
  a.step();
  // The checkpoint: weights and optimizer state into a fresh model and optimizer.
  {
    torch::NoGradGuard no_grad;
    for (const auto& item : straight.named_parameters()) resumed.named_parameters()[item.key()].copy_(item.value());
  }
  AdamW b(parameter_groups(resumed, 0.1), cfg);
  b.load_state(a.state(), "ckpt.safetensors");
  for (const auto& p : b.parameters()) {
    ASSERT_TRUE(p.grad().defined());
    EXPECT_EQ(p.grad().abs().max().item<float>(), 0.0f);
  }
  EXPECT_FALSE(resumed.frozen.grad().defined());
  // The next step gives the head no gradient: both runs still update it, to the same bits.
  const auto head_before = straight.head->weight.clone();
  for (auto* run : {&a, &b}) {
    auto& m = run == &a ? straight : resumed;
    run->zero_grad();
    torch::tanh(m.img_backbone(x)).sum().backward();
    run->step();
  }
  EXPECT_FALSE(torch::equal(straight.head->weight, head_before));
  for (const auto& item : straight.named_parameters()) {
    EXPECT_TRUE(torch::equal(item.value(), resumed.named_parameters()[item.key()])) << item.key();
  }
  const auto sa = a.state(), sb = b.state();
  ASSERT_EQ(sa.size(), sb.size());
  for (size_t i = 0; i < sa.size(); ++i) EXPECT_TRUE(torch::equal(sa[i].second, sb[i].second)) << sa[i].first;
}

// A gradient with no update yet (every step so far skipped as non-finite) is state of its own.
TEST(AdamW, AGradientWithoutAnUpdateIsCarriedByTheState) {
  TwoLayer m, fresh;
  AdamW a(parameter_groups(m, 1.0), {});
  (m.forward(torch::randn({2, 4})).sum() * std::numeric_limits<float>::infinity()).backward();
  EXPECT_FALSE(guarded_step(a, 1.0, 35.0).applied);
  const auto state = a.state();
  ASSERT_EQ(state.size(), 4u);
  for (const auto& [key, t] : state) {
    EXPECT_EQ(key.rfind("optimizer/gradient_defined/", 0), 0u) << key;
    EXPECT_EQ(t.item<int64_t>(), 1);
  }
  AdamW b(parameter_groups(fresh, 1.0), {});
  b.load_state(state, "ckpt.safetensors");
  for (const auto& p : b.parameters()) {
    ASSERT_TRUE(p.grad().defined());
    EXPECT_EQ(p.grad().abs().max().item<float>(), 0.0f);
  }
  // An empty state (no step taken) leaves every gradient undefined, also one the model had before.
  b.load_state({}, "ckpt.safetensors");
  for (const auto& p : b.parameters()) EXPECT_FALSE(p.grad().defined());
  NamedTensors bad{{"optimizer/gradient_defined/head.weight", torch::ones({2}, torch::kInt64)}};
  EXPECT_NE(test::error_message([&] { b.load_state(bad, "ckpt.safetensors"); }).find("is not a scalar"),
            std::string::npos);
}

TEST(GuardedStep, SkipsNonFiniteLossesAndGradientsAndClips) {
  TwoLayer m;
  AdamW opt(parameter_groups(m, 1.0), {});
  const auto before = m.head->weight.clone();
  auto r = guarded_step(opt, std::nan(""), 35.0);
  EXPECT_FALSE(r.applied);
  EXPECT_EQ(r.skipped_because, "non-finite loss");
  (m.forward(torch::randn({2, 4})).sum() * std::numeric_limits<float>::infinity()).backward();
  r = guarded_step(opt, 1.0, 35.0);
  EXPECT_FALSE(r.applied);
  EXPECT_EQ(r.skipped_because, "non-finite gradient");
  EXPECT_TRUE(torch::equal(before, m.head->weight));
  // A finite step with a huge gradient is clipped to norm 1e-3.
  opt.zero_grad();
  (m.forward(torch::randn({2, 4})).sum() * 1e4).backward();
  double sq = 0;
  r = guarded_step(opt, 1.0, 1e-3);
  for (const auto& p : opt.parameters()) sq += p.grad().pow(2).sum().item<double>();
  EXPECT_TRUE(r.applied);
  EXPECT_GT(r.grad_norm, 1.0);
  EXPECT_NEAR(std::sqrt(sq), 1e-3, 1e-6);
}

TEST(LrSchedule, OfficialEpochMultipliersAndWarmup) {
  ScheduleConfig cfg;  // by epoch, warmup 100 from 1/3, floor 1e-3
  const LrSchedule s(cfg, 4e-4, 8, 1000);
  const double expected[] = {1.000, 0.962, 0.854, 0.692, 0.5005, 0.309, 0.147, 0.039};  // spec §4
  for (int e = 0; e < 8; ++e) EXPECT_NEAR(s.lr(e * 1000 + 500) / 4e-4, expected[e], 1e-3) << e;
  EXPECT_DOUBLE_EQ(s.lr(999), s.lr(100));  // constant within an epoch
  EXPECT_NEAR(s.lr(0), 4e-4 / 3, 1e-12);
  EXPECT_NEAR(s.lr(50), 4e-4 * (1 - 0.5 * 2.0 / 3.0), 1e-12);
  EXPECT_DOUBLE_EQ(s.lr(100), 4e-4);
  cfg.by = ScheduleUnit::Iteration;
  cfg.warmup_iters = 0;
  const LrSchedule it(cfg, 1.0, 2, 10);
  EXPECT_NEAR(it.lr(10), 1e-3 + (1 - 1e-3) * 0.5, 1e-12);  // half way through: cos(pi/2) = 0
  EXPECT_LT(it.lr(12), it.lr(11));
}

TEST(Checkpoint, CarriesAStreamingHistoryEntryByEntry) {
  const auto dir = test::temp_dir();
  Checkpoint c;
  c.model = {{"a.weight", torch::randn({2, 3})}};
  c.progress = {5, 0, 5, 0, 9};
  c.config_yaml = "grid: {}\n";
  c.cvtocc_version = "0.1.0";
  // 12 BEV entries (more than 10: the files' name order is 0, 1, 10, 11, 2, ...), 2 stereo maps.
  c.streams.resize(1);
  auto& st = c.streams[0];
  for (int i = 0; i < 12; ++i) {
    st.bevs.push_back(torch::randn({1, 3, 4, 5}));
    st.bev_ego2global.push_back(torch::eye(4, torch::kFloat64) * (i + 1));
    st.ages.push_back(i == 11 ? 10 : i);
  }
  for (int i = 0; i < 2; ++i) {
    st.stereo_features.push_back(torch::randn({5, 4, 2, 3}));
    st.stereo_ego2img.push_back(torch::randn({5, 4, 4}, torch::kFloat64));
    st.stereo_ego2global.push_back(torch::randn({4, 4}, torch::kFloat64));
  }
  st.scene = "scene-7";
  st.frame_index = 4;
  save_checkpoint(dir / "c.safetensors", c);
  const auto back = load_checkpoint(dir / "c.safetensors");
  EXPECT_EQ(back.streams.at(0).scene, "scene-7");
  EXPECT_EQ(back.streams.at(0).frame_index, 4);
  ASSERT_EQ(back.streams.at(0).bevs.size(), 12u);
  for (size_t i = 0; i < 12; ++i) {
    EXPECT_TRUE(torch::equal(back.streams.at(0).bevs[i], st.bevs[i])) << i;
    EXPECT_TRUE(torch::equal(back.streams.at(0).bev_ego2global[i], st.bev_ego2global[i])) << i;
  }
  EXPECT_EQ(back.streams.at(0).ages, st.ages);
  ASSERT_EQ(back.streams.at(0).stereo_features.size(), 2u);
  EXPECT_TRUE(torch::equal(back.streams.at(0).stereo_ego2img[1], st.stereo_ego2img[1]));
  // A history without its ages (written before they were kept) is refused with the reason, not resumed wrongly.
  Checkpoint ageless = c;
  ageless.streams[0].ages.clear();
  save_checkpoint(dir / "a.safetensors", ageless);
  EXPECT_NE(test::error_message([&] { load_checkpoint(dir / "a.safetensors"); }).find("12 BEVs and 0 ages"),
            std::string::npos);
  EXPECT_EQ(back.model.size(), 1u);  // the stream is not a model tensor
  EXPECT_EQ(load_model_weights(dir / "c.safetensors").size(), 1u);
  // A hole in a list is named.
  NamedTensors holed = {{"a.weight", torch::zeros({1})}, {"stream/bevs/1", torch::zeros({1})},
                        {"stream/bev_ego2global/0", torch::zeros({1})}, {"stream/bev_ego2global/1", torch::zeros({1})}};
  save_safetensors(dir / "h.safetensors", holed,
                   {{"format", kCheckpointFormat}, {"version", std::to_string(kCheckpointVersion)},
                    {"progress", R"({"step":1,"epoch":0,"epoch_position":1,"nonfinite_steps":0,"seed":1,"stream_scene":"s"})"},
                    {"config", ""}, {"cvtocc_version", "0"}});
  EXPECT_NE(test::error_message([&] { load_checkpoint(dir / "h.safetensors"); }).find("stream entry stream/bevs/0 is missing"),
            std::string::npos);
  // Three streams (data.temporal.streams), one not begun yet, under streams/<k>/…, each with its scene and frame.
  Checkpoint three = c;
  three.streams.resize(3);
  three.streams[2] = st;
  three.streams[2].scene = "scene-9";
  three.streams[2].ages.back() = 11;
  save_checkpoint(dir / "t.safetensors", three);
  const auto t = load_checkpoint(dir / "t.safetensors");
  ASSERT_EQ(t.streams.size(), 3u);
  EXPECT_EQ(t.streams[0].scene, "scene-7");
  EXPECT_TRUE(t.streams[1].empty());
  EXPECT_EQ(t.streams[2].scene, "scene-9");
  EXPECT_EQ(t.streams[2].ages.back(), 11);
  EXPECT_TRUE(torch::equal(t.streams[2].bevs[11], st.bevs[11]));
  EXPECT_TRUE(torch::equal(t.streams[2].stereo_ego2global[1], st.stereo_ego2global[1]));
  // An entry no stream takes is refused by name, not dropped; an older checkpoint of another network (an empty
  // stream_scene) has no stream.
  NamedTensors stray = {{"a.weight", torch::zeros({1})}, {"streams/0/bevs/x", torch::zeros({1})}};
  save_safetensors(dir / "s.safetensors", stray,
                   {{"format", kCheckpointFormat}, {"version", std::to_string(kCheckpointVersion)},
                    {"progress", R"({"step":1,"epoch":0,"epoch_position":1,"nonfinite_steps":0,"seed":1,"streams":[{"scene":"s","frame":0}]})"},
                    {"config", ""}, {"cvtocc_version", "0"}});
  EXPECT_NE(test::error_message([&] { load_checkpoint(dir / "s.safetensors"); }).find("streams/0/bevs/x"),
            std::string::npos);
  save_safetensors(dir / "o.safetensors", {{"a.weight", torch::zeros({1})}},
                   {{"format", kCheckpointFormat}, {"version", std::to_string(kCheckpointVersion)},
                    {"progress", R"({"step":1,"epoch":0,"epoch_position":1,"nonfinite_steps":0,"seed":1,"stream_scene":"","stream_frame":-1})"},
                    {"config", ""}, {"cvtocc_version", "0"}});
  EXPECT_TRUE(load_checkpoint(dir / "o.safetensors").streams.empty());
}

TEST(Checkpoint, RoundTripsAndRejectsForeignFiles) {
  const auto dir = test::temp_dir();
  Checkpoint c;
  c.model = {{"a.weight", torch::randn({2, 3})}, {"a.running_mean", torch::randn({3})}};
  c.optimizer = {{"optimizer/exp_avg/a.weight", torch::randn({2, 3})},
                 {"optimizer/exp_avg_sq/a.weight", torch::rand({2, 3})},
                 {"optimizer/step/a.weight", torch::tensor(int64_t{7})}};
  c.torch_rng = torch::randint(0, 255, {16}, torch::kUInt8);
  c.progress = {42, 3, 5, 1, 77};
  c.config_yaml = "grid: {}\n";
  c.cvtocc_version = "0.1.0";
  save_checkpoint(dir / "c.safetensors", c);
  const auto back = load_checkpoint(dir / "c.safetensors");
  EXPECT_EQ(back.progress.step, 42);
  EXPECT_EQ(back.progress.epoch, 3);
  EXPECT_EQ(back.progress.epoch_position, 5);
  EXPECT_EQ(back.progress.nonfinite_steps, 1);
  EXPECT_EQ(back.progress.seed, 77u);
  EXPECT_EQ(back.config_yaml, c.config_yaml);
  ASSERT_EQ(back.model.size(), 2u);
  EXPECT_TRUE(torch::equal(back.model[0].second, c.model[0].second));
  EXPECT_EQ(back.optimizer.size(), 3u);
  EXPECT_TRUE(torch::equal(back.torch_rng, c.torch_rng));
  EXPECT_TRUE(back.streams.empty());
  // The model part is also a weights file.
  const auto weights = load_model_weights(dir / "c.safetensors");
  EXPECT_EQ(weights.size(), 2u);
  EXPECT_EQ(checkpoint_config_yaml(dir / "c.safetensors"), c.config_yaml);
  // A plain weights file is not a checkpoint; a missing file is named.
  save_safetensors(dir / "w.safetensors", {{"a.weight", torch::zeros({1})}});
  EXPECT_NE(test::error_message([&] { load_checkpoint(dir / "w.safetensors"); }).find("not a cvtocc training checkpoint"), std::string::npos);
  EXPECT_NE(test::error_message([&] { load_model_weights(dir / "missing.safetensors"); }).find("missing.safetensors"), std::string::npos);
}

}  // namespace
}  // namespace cvtocc
