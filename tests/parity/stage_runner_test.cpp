#include "cvtocc/parity/stage_runner.h"

#include <map>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/core/error.h"
#include "cvtocc/synth/camera_rig.h"

namespace cvtocc {
namespace {

ExperimentConfig tiny(const std::string& name = "bevformer_wotsa") {
  return load_experiment_config(std::string(CVTOCC_SOURCE_DIR) + "/configs/tiny/" + name + ".yaml");
}

std::map<std::string, torch::Tensor> as_map(const NamedTensors& t) { return {t.begin(), t.end()}; }

NamedTensors run(const ExperimentConfig& cfg, const std::string& stage, const NamedTensors& in, bool grad = false) {
  torch::manual_seed(11);  // the same initialisation for every stage
  StageRunOptions o;
  o.grad = grad;
  return run_stage(cfg, stage, in, "inputs.safetensors", {}, "", o);
}

torch::Tensor cameras() { return stack_ego2img(synth::make_rig(synth::RigKind::Waymo5, 160, 96)); }

TEST(StageRunner, StagesComposeToTheModel) {
  const auto cfg = tiny();
  torch::manual_seed(0);
  const auto images = torch::rand({5, 3, 96, 160}) * 255;
  const auto size = torch::tensor({96, 160}, torch::kInt64);
  const auto model = as_map(run(cfg, "model", {{"images", images}, {"ego2img", cameras()}, {"image_size", size}}));
  const auto feats = run(cfg, "backbone", {{"images", images}});
  ASSERT_EQ(feats.size(), 3u);
  auto levels = run(cfg, "neck", feats);
  ASSERT_EQ(levels.size(), 4u);
  levels.emplace_back("ego2img", cameras());
  levels.emplace_back("image_size", size);
  const auto bev = as_map(run(cfg, "encoder", levels)).at("bev");
  const auto fused = as_map(run(cfg, "temporal_fusion", {{"bev", bev.unsqueeze(0)},
                                                         {"ego2global", torch::eye(4, torch::kFloat64).unsqueeze(0)}}));
  const auto logits = as_map(run(cfg, "decoder", {{"bev_fused", fused.at("bev_fused")}})).at("logits");
  EXPECT_TRUE(torch::allclose(bev, model.at("bev"), 1e-4, 1e-4));
  EXPECT_TRUE(torch::allclose(logits, model.at("logits"), 1e-4, 1e-4));
  const auto head = as_map(run(cfg, "head", levels));
  EXPECT_TRUE(torch::allclose(head.at("logits"), model.at("logits"), 1e-4, 1e-4));
}

TEST(StageRunner, TemporalFusionForEveryKind) {
  torch::manual_seed(1);
  const auto bev = torch::randn({3, 2500, 64});
  auto poses = torch::eye(4, torch::kFloat64).repeat({3, 1, 1});
  poses[0][0][3] = -3.2;
  poses[1][0][3] = -1.6;
  for (const std::string name : {"bevformer_wotsa", "cvtocc", "warp_concat", "bevformer"}) {
    const auto out = as_map(run(tiny(name), "temporal_fusion", {{"bev", bev}, {"ego2global", poses}}));
    ASSERT_TRUE(out.count("bev_fused")) << name;
    EXPECT_EQ(out.at("bev_fused").sizes(), (std::vector<int64_t>{2500, 64})) << name;
    EXPECT_EQ(out.count("refine_logits"), name == "cvtocc" ? 1u : 0u) << name;
    if (name == "cvtocc") { EXPECT_EQ(out.at("refine_logits").sizes(), (std::vector<int64_t>{50, 50, 8, 2})); }
    if (name == "bevformer_wotsa" || name == "bevformer") {
      EXPECT_TRUE(torch::equal(out.at("bev_fused"), bev[2])) << name;
    }
    if (name == "bevformer") {
      EXPECT_TRUE(torch::equal(out.at("prev_bev"), bev[1]));  // unaligned, as official
    }
  }
}

TEST(StageRunner, GradientsOfInputsAndParameters) {
  const auto out = as_map(run(tiny(), "decoder", {{"bev_fused", torch::randn({2500, 64})}}, /*grad=*/true));
  ASSERT_TRUE(out.count("grad.input.bev_fused"));
  EXPECT_EQ(out.at("grad.input.bev_fused").sizes(), (std::vector<int64_t>{2500, 64}));
  EXPECT_TRUE(out.count("grad.param.predicter.2.weight"));
  EXPECT_TRUE(out.count("grad.param.decoder.deconv.conv.weight"));
  // The gradient of Σ logits w.r.t. the last bias is the number of voxels.
  EXPECT_NEAR(out.at("grad.param.predicter.2.bias")[0].item<double>(), 50 * 50 * 8, 1e-3);
}

TEST(StageRunner, LossStage) {
  const auto logits = torch::randn({50, 50, 8, 16});
  const auto labels = torch::randint(0, 16, {50, 50, 8}, torch::kInt64);
  const auto valid = torch::rand({50, 50, 8}) > 0.5;
  const auto out = as_map(run(tiny("cvtocc"), "loss", {{"logits", logits}, {"labels", labels}, {"valid", valid},
                                                       {"refine_logits", torch::randn({50, 50, 8, 2})}}));
  EXPECT_TRUE(out.count("loss_occ"));
  EXPECT_GT(out.at("loss_refine").item<double>(), 0.0);
}

TEST(StageRunner, BadInputsAndWeightsAreNamed) {
  const auto cfg = tiny();
  try {
    run(cfg, "decoder", {{"bev", torch::zeros({2500, 64})}});
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("inputs.safetensors: missing input tensor 'bev_fused'"), std::string::npos)
        << e.what();
  }
  try {
    run_stage(cfg, "decoder", {{"bev_fused", torch::zeros({2500, 64})}}, "in", {{"predicter.0.weight", torch::zeros({3})}},
              "w.safetensors", {});
    FAIL();
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("w.safetensors: weights do not match stage 'decoder'"), std::string::npos) << m;
    EXPECT_NE(m.find("mis-shaped: predicter.0.weight"), std::string::npos) << m;
    EXPECT_NE(m.find("missing: decoder."), std::string::npos) << m;
  }
}

}  // namespace
}  // namespace cvtocc
