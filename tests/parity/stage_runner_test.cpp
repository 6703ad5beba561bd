#include "cvtocc/parity/stage_runner.h"

#include <cmath>
#include <map>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/core/error.h"
#include "cvtocc/synth/camera_rig.h"
#include "../test_util.h"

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

TEST(StageRunner, SoloFusionStagesComposeToTheModel) {
  const auto cfg = tiny("solofusion");
  torch::manual_seed(0);
  const auto images = torch::rand({5, 3, 96, 160}) * 255;
  const auto size = torch::tensor({96, 160}, torch::kInt64);
  const auto eye = torch::eye(4, torch::kFloat64);
  const auto model = as_map(run(cfg, "model", {{"images", images}, {"ego2img", cameras()}, {"image_size", size}}));
  const auto feats = run(cfg, "backbone", {{"images", images}});
  ASSERT_EQ(feats.size(), 4u);
  const auto neck = as_map(run(cfg, "neck", feats));
  ASSERT_EQ(neck.at("level0").sizes(), (std::vector<int64_t>{5, 64, 6, 10}));
  ASSERT_EQ(neck.at("stereo_features").sizes(), (std::vector<int64_t>{5, 16, 24, 40}));
  const auto vt = as_map(run(cfg, "view_transformer", {{"level0", neck.at("level0")}, {"ego2img", cameras()}, {"image_size", size}}));
  // A scene's first frame: the stereo matches the frame against itself.
  const auto stereo = as_map(run(cfg, "stereo_depth", {{"depth_logits", vt.at("depth_logits")},
                                                       {"stereo_features", neck.at("stereo_features")},
                                                       {"prev_stereo_features", neck.at("stereo_features")},
                                                       {"ego2img", cameras()}, {"prev_ego2img", cameras()},
                                                       {"cur2prev", eye}, {"image_size", size}}));
  const auto fused = as_map(run(cfg, "bev_fusion", {{"depth_logits", vt.at("depth_logits") + stereo.at("stereo_logits")},
                                                    {"context", vt.at("context")}, {"ego2img", cameras()},
                                                    {"ego2global", eye}}));
  EXPECT_TRUE(torch::allclose(fused.at("bev"), model.at("bev").t().reshape({1, 16, 50, 50}), 1e-4, 1e-4));
  const auto logits = as_map(run(cfg, "head", {{"bev_fused", fused.at("bev_fused")}})).at("logits");
  EXPECT_TRUE(torch::allclose(logits, model.at("logits"), 1e-4, 1e-4));
  // The BEVFormer family's stages are refused by name.
  EXPECT_NE(test::error_message([&] { run(cfg, "encoder", {}); }).find("not one of SOLOFusion's"), std::string::npos);
  EXPECT_NE(test::error_message([&] { run(tiny(), "stereo_depth", {}); }).find("belongs to SOLOFusion"), std::string::npos);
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
    if (name == "cvtocc" || name == "warp_concat") {
      // The fused BEV follows the history where the history sees the grid, and only there.
      auto other = bev.clone();
      other.narrow(0, 0, 2).normal_();
      const auto changed = as_map(run(tiny(name), "temporal_fusion", {{"bev", other}, {"ego2global", poses}}));
      EXPECT_FALSE(torch::allclose(changed.at("bev_fused"), out.at("bev_fused"), 1e-4, 1e-4)) << name;
      auto far = poses.clone();
      far[0][0][3] = 1000.0;
      far[1][0][3] = 1000.0;
      const auto a = as_map(run(tiny(name), "temporal_fusion", {{"bev", bev}, {"ego2global", far}}));
      const auto b = as_map(run(tiny(name), "temporal_fusion", {{"bev", other}, {"ego2global", far}}));
      EXPECT_TRUE(torch::equal(a.at("bev_fused"), b.at("bev_fused"))) << name;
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

// The loss stage on a hand-made case whose values follow from the official loss by hand: three voxels, uniform
// logits, a ROAD (13) voxel, a free (15) voxel and an invalid one whose extreme refine logits must not count.
TEST(StageRunner, LossStage) {
  const auto logits = torch::zeros({3, 1, 1, 16});
  const auto labels = torch::tensor({13, 15, 0}, torch::kInt64).view({3, 1, 1});
  const auto valid = torch::tensor({1, 1, 0}, torch::kInt64).view({3, 1, 1});
  const auto refine = torch::tensor({0.0, 0.0, 2.0, -2.0, -50.0, 50.0}).view({3, 1, 1, 2});
  const auto out = as_map(run(tiny("cvtocc"), "loss", {{"logits", logits}, {"labels", labels}, {"valid", valid},
                                                       {"refine_logits", refine}}));
  // CE-OHEM with the official Waymo weights (w_ROAD = 3.4607400626606317, w_free = 1; the stage does not refit
  // them): each valid voxel's CE is ln 16, so the weighted losses are [w_ROAD ln 16, ln 16]; their mean plus
  // top_weight 4 times the mean of the k = max(floor(0.2 · 2), 1) = 1 hardest.
  const double ce = std::log(16.0), w_road = 3.4607400626606317;
  EXPECT_NEAR(out.at("loss_occ").item<double>(), (w_road * ce + ce) / 2 + 4 * w_road * ce, 1e-4);  // 44.5647
  // The refine focal loss (γ 2, α 0.25) times λ = 500, a mean over the 2 valid voxels × 2 channels: the ROAD
  // voxel is occupied (target [0, 1]) at logits (0, 0); the free one (target [1, 0]) at logits (2, −2).
  const double ln2 = std::log(2.0), s = 1 / (1 + std::exp(2.0)), bce = std::log(1 + std::exp(-2.0));
  const double focal = 0.75 * 0.25 * ln2 + 0.25 * 0.25 * ln2 + 0.25 * s * s * bce + 0.75 * s * s * bce;
  EXPECT_NEAR(out.at("loss_refine").item<double>(), 500 * focal / 4, 1e-4);  // 21.8863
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
