#include "cvtocc/models/occupancy_network.h"

#include <algorithm>
#include <map>
#include <tuple>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/core/error.h"
#include "cvtocc/core/op_profile.h"
#include "cvtocc/models/bev_history.h"
#include "cvtocc/models/state_dict.h"
#include "cvtocc/ops/modulated_deform_conv.h"
#include "tiny_network.h"

namespace cvtocc {
namespace {

using testing::tiny_grid;
using testing::tiny_model;

// bench model's full history (random_stream): random BEVs at the entries the fusion reads, one shared storage for
// the others. A step on a copy of it fuses exactly those entries, as a forward with them does, and leaves the state
// it was copied from as it was.
TEST(OccupancyNetwork, RandomStreamIsAFullHistoryTheStepReads) {
  torch::manual_seed(0);
  OccupancyNetwork net(tiny_model(FusionKind::CostVolume), tiny_grid());  // 3 slots
  net->eval();
  torch::NoGradGuard no_grad;
  StreamOptions o;
  o.offsets = {4, 2, 0};
  ASSERT_EQ(net->stream_length(o), 4);
  std::vector<torch::Tensor> p;
  for (int64_t i = 0; i < 5; ++i) {
    auto m = torch::eye(4, torch::kFloat64);
    m[0][3] = 0.8 * static_cast<double>(i);
    p.push_back(m);
  }
  const auto poses = torch::stack(p);
  StreamFrame f;
  f.images = torch::rand({5, 3, 96, 160}) * 255;
  f.ego2img = testing::waymo_rig_ego2img(160, 96);
  f.ego2global = poses[4];
  f.image_h = 96;
  f.image_w = 160;
  const auto state = net->random_stream(o, poses.slice(0, 0, 4), f.ego2img, 96, 160);
  const BevHistory& h = dynamic_cast<const BevHistoryStream&>(*state).history;
  ASSERT_EQ(h.size(), 4);
  const auto sel = h.select(poses[4], {2500, 64}, torch::TensorOptions().dtype(torch::kFloat32));
  ASSERT_EQ(sel.size(), 2);  // frames t − 4 and t − 2
  EXPECT_TRUE(torch::equal(sel.ego2global, torch::stack({poses[0], poses[2], poses[4]})));
  EXPECT_GT(sel.bevs[0].abs().sum().item<double>(), 0.0);
  EXPECT_GT(sel.bevs[1].abs().sum().item<double>(), 0.0);
  const auto copy = state->clone();
  const auto out = net->stream_step(f, *copy);
  EXPECT_EQ(out.history_frames, 2);
  const auto ref = net->forward(f.images, f.ego2img, 96, 160, sel.bevs, sel.ego2global);
  EXPECT_TRUE(torch::equal(out.logits, ref.logits));
  EXPECT_EQ(h.size(), 4);
  EXPECT_TRUE(torch::equal(h.select(poses[4], {2500, 64}, torch::TensorOptions()).bevs, sel.bevs));
  // Its copy took the frame (the oldest entry dropped): two frames on, the frame's BEV is the one at t − 2.
  const BevHistory& after = dynamic_cast<const BevHistoryStream&>(*copy).history;
  EXPECT_EQ(after.size(), 4);
  BevHistory next = after;
  next.push(torch::zeros({2500, 64}), poses[4]);
  EXPECT_TRUE(torch::equal(next.select(poses[4], {2500, 64}, torch::TensorOptions()).bevs[1], out.bev));
  EXPECT_EQ(net->random_stream(o, {}, f.ego2img, 96, 160)->empty(), true);
}

TEST(OccupancyNetwork, TinyShapesThroughEveryStage) {
  torch::manual_seed(0);
  OccupancyNetwork net(tiny_model(), tiny_grid());
  net->eval();
  torch::NoGradGuard no_grad;
  const auto images = torch::rand({5, 3, 96, 160}) * 255;
  const auto feats = net->image_features(images);
  ASSERT_EQ(feats.size(), 4u);
  const std::vector<std::vector<int64_t>> sizes{{12, 20}, {6, 10}, {3, 5}, {2, 3}};
  for (size_t l = 0; l < 4; ++l) {
    EXPECT_EQ(feats[l].sizes(), (std::vector<int64_t>{5, 64, sizes[l][0], sizes[l][1]}));
  }
  const auto ego2img = testing::waymo_rig_ego2img(160, 96);
  const auto bev = net->encode(feats, ego2img, 96, 160);
  EXPECT_EQ(bev.sizes(), (std::vector<int64_t>{2500, 64}));
  const auto logits = net->decode(bev);
  EXPECT_EQ(logits.sizes(), (std::vector<int64_t>{50, 50, 8, 16}));
  EXPECT_TRUE(torch::isfinite(logits).all().item<bool>());
  const auto out = net->forward(images, ego2img, 96, 160, {}, {});
  EXPECT_TRUE(torch::allclose(out.logits, logits));
  EXPECT_FALSE(out.refine_logits.defined());
}

// Five random tiny images, the synthetic rig, two random history BEVs and the ego driving 1 m per frame along x.
std::tuple<torch::Tensor, torch::Tensor, torch::Tensor, torch::Tensor> tiny_inputs_with_history() {
  const auto history = torch::randn({2, 2500, 64});
  auto poses = torch::eye(4, torch::kFloat64).repeat({3, 1, 1});
  poses[0][0][3] = -2.0;
  poses[1][0][3] = -1.0;
  return {torch::rand({5, 3, 96, 160}) * 255, testing::waymo_rig_ego2img(160, 96), history, poses};
}

/// Every BatchNorm's running statistics away from (0, 1) as a trained network's: means in ±mean_range, variances
/// in [0.5, 2]; with `affine` also γ in [0.5, 1.5] and β in ±0.3. So that folding a norm into its conv matters.
void trained_looking_norms(torch::nn::Module& net, double mean_range, bool affine) {
  torch::NoGradGuard no_grad;
  const auto set = [&](torch::Tensor& mean, torch::Tensor& var, torch::Tensor& weight, torch::Tensor& bias) {
    mean.uniform_(-mean_range, mean_range);
    var.uniform_(0.5, 2.0);
    if (!affine) return;
    weight.uniform_(0.5, 1.5);
    bias.uniform_(-0.3, 0.3);
  };
  for (const auto& m : net.modules(false)) {
    if (auto* bn = m->as<torch::nn::BatchNorm2d>()) set(bn->running_mean, bn->running_var, bn->weight, bn->bias);
    if (auto* bn = m->as<torch::nn::BatchNorm3d>()) set(bn->running_mean, bn->running_var, bn->weight, bn->bias);
  }
}

// The network names its layer ranges and counts their work in one place: every range its forward opens under the
// profiler is one of layer_macs's, in the same order, and the counts add up to the stages' where both count.
TEST(OccupancyNetwork, LayerMacsNameTheRangesTheForwardOpens) {
  torch::manual_seed(3);
  OccupancyNetwork net(tiny_model(FusionKind::CostVolume), tiny_grid());
  net->eval();
  torch::NoGradGuard no_grad;
  const auto [images, ego2img, history, poses] = tiny_inputs_with_history();
  OpProfiler profiler;
  profiler.start();
  net->forward(images, ego2img, 96, 160, history, poses);
  std::vector<std::string> opened;
  for (const auto& op : profiler.stop()) {
    if (op.name.rfind(layer_scope(""), 0) == 0) opened.push_back(op.name);
  }
  const LayerMacsList ranges = net->layer_macs(96, 160);
  std::vector<std::string> named;
  for (const auto& r : ranges) {
    named.push_back(r.scope);
    EXPECT_GT(r.macs, 0) << r.scope;
  }
  std::sort(opened.begin(), opened.end());
  auto sorted = named;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(opened, sorted);
  EXPECT_EQ(named.front(), "layer img_backbone.stem");
  EXPECT_EQ(named.back(), "layer decoder");
  std::map<std::string, int64_t> stage;
  for (const auto& [name, macs] : net->macs_per_stage(96, 160)) stage[name] = macs;
  int64_t backbone = 0, neck = 0;
  for (const auto& r : ranges) {
    if (r.scope.rfind("layer img_backbone.", 0) == 0) backbone += r.macs;
    if (r.scope == "layer img_neck") neck += r.macs;
  }
  EXPECT_EQ(backbone, stage.at("backbone"));
  EXPECT_EQ(neck, stage.at("neck"));
}

TEST(OccupancyNetwork, FusionKindsRunWithHistory) {
  for (auto kind : {FusionKind::CostVolume, FusionKind::WarpConcat, FusionKind::TemporalSelfAttention}) {
    torch::manual_seed(1);
    OccupancyNetwork net(tiny_model(kind), tiny_grid());
    net->eval();
    torch::NoGradGuard no_grad;
    const auto [images, ego2img, history, poses] = tiny_inputs_with_history();
    const auto out = net->forward(images, ego2img, 96, 160, history, poses);
    const std::string name = enum_name(kind, fusion_kind_names());
    EXPECT_EQ(out.logits.sizes(), (std::vector<int64_t>{50, 50, 8, 16})) << name;
    EXPECT_EQ(out.refine_logits.defined(), kind == FusionKind::CostVolume);
    if (kind == FusionKind::CostVolume) { EXPECT_EQ(out.refine_logits.sizes(), (std::vector<int64_t>{50, 50, 8, 2})); }
    // The prediction depends on the history...
    const auto other = torch::randn({2, 2500, 64});
    EXPECT_FALSE(torch::equal(net->forward(images, ego2img, 96, 160, other, poses).logits, out.logits)) << name;
    // ... and, for the aligned fusions, only where the history sees the current grid: posed 1 km away, any
    // history gives the same prediction (TSA's previous BEV is unaligned, as the official code has it).
    if (kind != FusionKind::TemporalSelfAttention) {
      auto far = poses.clone();
      far[0][0][3] = 1000.0;
      far[1][0][3] = 1000.0;
      EXPECT_TRUE(torch::equal(net->forward(images, ego2img, 96, 160, other, far).logits,
                               net->forward(images, ego2img, 96, 160, history, far).logits))
          << name;
    }
  }
}

// The inference fast paths (BatchNorm folded in the backbone and the 3-D ConvModules, channels-last image
// features, the cost volume fused with conv_head) against the plain paths, in float64 with trained-looking
// BatchNorm statistics: the same prediction to rounding, for every fusion kind.
TEST(OccupancyNetwork, InferenceFastPathsMatchThePlainPaths) {
  for (auto kind : {FusionKind::CostVolume, FusionKind::WarpConcat, FusionKind::None}) {
    torch::manual_seed(5);
    OccupancyNetwork net(tiny_model(kind), tiny_grid());
    net->to(torch::kFloat64);
    trained_looking_norms(*net, 0.2, false);
    net->eval();
    torch::NoGradGuard no_grad;
    auto [images, ego2img, history, poses] = tiny_inputs_with_history();
    images = images.to(torch::kFloat64);
    history = history.to(torch::kFloat64);
    net->set_fast_paths(true);
    const auto fast = net->forward(images, ego2img, 96, 160, history, poses);
    net->set_fast_paths(false);
    const auto plain = net->forward(images, ego2img, 96, 160, history, poses);
    const std::string name = enum_name(kind, fusion_kind_names());
    const double scale = std::max(1.0, plain.logits.abs().max().item<double>());
    EXPECT_LT((fast.logits - plain.logits).abs().max().item<double>(), 1e-9 * scale) << name;
    EXPECT_FALSE(torch::equal(fast.logits, plain.logits)) << name << ": the fast paths did not run";
    if (kind == FusionKind::CostVolume) {
      EXPECT_LT((fast.refine_logits - plain.refine_logits).abs().max().item<double>(), 1e-9 * scale);
    }
  }
}

// Stage timing (what `bench model` reports) is the forward pass itself: the same outputs, four stages in order.
TEST(OccupancyNetwork, StageTimingTimesTheForwardPassWithoutChangingIt) {
  torch::manual_seed(3);
  OccupancyNetwork net(tiny_model(FusionKind::CostVolume), tiny_grid());
  net->eval();
  torch::NoGradGuard no_grad;
  const auto [images, ego2img, history, poses] = tiny_inputs_with_history();
  const auto plain = net->forward(images, ego2img, 96, 160, history, poses);
  EXPECT_TRUE(plain.stage_seconds.empty());
  net->set_stage_timing(true);
  const auto timed = net->forward(images, ego2img, 96, 160, history, poses);
  EXPECT_TRUE(torch::equal(timed.logits, plain.logits));
  EXPECT_TRUE(torch::equal(timed.refine_logits, plain.refine_logits));
  ASSERT_EQ(timed.stage_seconds.size(), 4u);
  const char* names[] = {"backbone+neck", "encoder", "temporal_fusion", "decoder"};
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(timed.stage_seconds[i].first, names[i]);
    EXPECT_GE(timed.stage_seconds[i].second, 0.0);
  }
}

TEST(OccupancyNetwork, CameraCentreLineOfSightChangesOnlyTheCostVolume) {
  torch::NoGradGuard no_grad;
  const auto images = torch::rand({5, 3, 96, 160}) * 255;
  const auto ego2img = testing::waymo_rig_ego2img(160, 96);
  const auto history = torch::randn({2, 2500, 64});
  auto poses = torch::eye(4, torch::kFloat64).repeat({3, 1, 1});
  poses[0][0][3] = -3.0;
  poses[1][0][3] = -1.5;
  auto cfg = tiny_model(FusionKind::CostVolume);
  torch::manual_seed(4);
  OccupancyNetwork ego(cfg, tiny_grid());
  cfg.fusion.line_of_sight = LineOfSight::CameraCentre;
  OccupancyNetwork cam(cfg, tiny_grid());
  cam->eval();
  ego->eval();
  {
    auto src = ego->named_parameters(true);
    auto dst = cam->named_parameters(true);
    for (const auto& p : src) dst[p.key()].copy_(p.value());
  }
  const auto a = ego->forward(images, ego2img, 96, 160, history, poses);
  const auto b = cam->forward(images, ego2img, 96, 160, history, poses);
  EXPECT_TRUE(torch::equal(a.bev, b.bev));  // the encoder is untouched
  EXPECT_GT((a.refine_logits - b.refine_logits).abs().max().item<float>(), 0.f);
  // Origins: camera centres for the voxels in front, the ego origin behind (the Waymo rig looks forward).
  const auto origins = cam->line_of_sight_origins(ego2img, 96, 160);
  ASSERT_EQ(origins.sizes(), (std::vector<int64_t>{8, 50, 50, 3}));
  EXPECT_GT(origins.abs().sum().item<double>(), 0.0);
  EXPECT_EQ(origins[0][25][0].abs().sum().item<double>(), 0.0);  // x = -39.2 m, behind every camera
}

TEST(OccupancyNetwork, PillarReferencePointsAtPaperScale) {
  const VoxelGrid grid;  // Occ3D 200 x 200 x 16
  const auto ref = pillar_reference_points(grid, 4);
  EXPECT_EQ(ref.sizes(), (std::vector<int64_t>{4, 40000, 3}));
  const std::vector<double> z{-0.5, 1.3, 3.1, 4.9};
  for (int a = 0; a < 4; ++a) EXPECT_NEAR(ref[a][0][2].item<double>(), z[a], 1e-5);
  // q = h·W + w: q = 1 is (w = 1, h = 0), q = 200 is (w = 0, h = 1).
  EXPECT_NEAR(ref[0][0][0].item<double>(), -39.8, 1e-5);
  EXPECT_NEAR(ref[0][1][0].item<double>(), -39.4, 1e-5);
  EXPECT_NEAR(ref[0][200][1].item<double>(), -39.4, 1e-5);
}

TEST(OccupancyNetwork, PositionalEncodingLayout) {
  LearnedPositionalEncoding pe(9, 3, 4, 5);  // 9 -> 3, 3, 3
  const auto pos = pe->forward();
  ASSERT_EQ(pos.sizes(), (std::vector<int64_t>{12, 9}));
  const int64_t h = 2, w = 1;
  const auto expected = torch::cat({pe->col_embed->weight[w], pe->row_embed->weight[h], pe->height_embed->weight[0]});
  EXPECT_TRUE(torch::equal(pos[h * 4 + w], expected));
}

// A spatial cross-attention of width 8 over two levels (4 x 5 and 2 x 3: 26 values per camera) in double, its
// parameters perturbed so that the attention weights are not the official init's uniform ones.
SpatialCrossAttention two_level_attention_in_double() {
  DeformableAttentionOptions o;
  o.embed_dims = 8;
  o.num_heads = 2;
  o.num_levels = 2;
  o.num_points = 4;
  o.num_anchors = 2;
  SpatialCrossAttention sca(o, 0.0);
  sca->to(torch::kFloat64);
  torch::NoGradGuard no_grad;
  for (auto& p : sca->parameters()) p.add_(torch::randn_like(p) * 0.3);
  return sca;
}
const torch::Tensor& two_level_shapes() {
  static const auto shapes = torch::tensor({4, 5, 2, 3}, torch::kInt64).view({2, 2});
  return shapes;
}
const torch::Tensor& two_level_starts() {
  static const auto starts = torch::tensor({0, 20}, torch::kInt64);
  return starts;
}

// The rebatched per-camera attention equals the dense formula: for every camera, every query attends; the
// results of the cameras that see the query are summed and divided by their count. Both paths (fast and plain).
TEST(SpatialCrossAttention, RebatchEqualsDenseFormulaInDouble) {
  torch::manual_seed(2);
  auto sca = two_level_attention_in_double();
  torch::NoGradGuard no_grad;
  const int64_t Q = 11, N = 3;
  const auto& shapes = two_level_shapes();
  const auto& starts = two_level_starts();
  const auto value = torch::randn({N, 26, 8}, torch::kFloat64);
  const auto query = torch::randn({Q, 8}, torch::kFloat64);
  const auto refs = torch::rand({N, Q, 2, 2}, torch::kFloat64);
  auto mask = torch::rand({N, Q, 2}) > 0.6;
  mask[0][3].fill_(false);
  mask[1][3].fill_(false);
  mask[2][3].fill_(false);  // query 3: seen by no camera -> output_proj(0) + query
  const auto dense = sca->deformable_attention->forward(query.unsqueeze(0).expand({N, Q, 8}).contiguous(), value, refs,
                                                        shapes, starts);  // (N, Q, E)
  const auto visible = mask.any(-1).to(torch::kFloat64).unsqueeze(-1);
  const auto slots = (dense * visible).sum(0) / visible.sum(0).clamp_min(1);
  const auto expected = sca->output_proj(slots) + query;
  for (bool fast : {true, false}) {
    sca->set_fast_path(fast);
    const auto out = sca->forward(query, value, refs, mask, shapes, starts);
    EXPECT_TRUE(torch::allclose(out, expected, 1e-12, 1e-12)) << "fast path " << fast;
    EXPECT_TRUE(torch::allclose(out[3], sca->output_proj->bias + query[3], 1e-12, 1e-12)) << "fast path " << fast;
  }
}

// The fast path (one gather of every frame's and camera's visible queries, the projections on the distinct
// queries, one index_add) against the plain per-camera rebatch, in double, for one frame and for three frames at
// once (each frame as if alone): outputs, and the gradients of the queries, the values and every parameter.
TEST(SpatialCrossAttention, FastPathEqualsThePlainRebatchInDouble) {
  torch::manual_seed(12);
  auto sca = two_level_attention_in_double();
  const auto& shapes = two_level_shapes();
  const auto& starts = two_level_starts();
  const int64_t Q = 13, N = 3;
  for (int64_t F : {1, 3}) {
    SCOPED_TRACE("frames " + std::to_string(F));
    const auto value = torch::randn({F * N, 26, 8}, torch::kFloat64).requires_grad_(true);
    auto query = torch::randn({F, Q, 8}, torch::kFloat64);
    if (F == 1) query = query[0];
    query.requires_grad_(true);
    const auto refs = torch::rand({F * N, Q, 2, 2}, torch::kFloat64);
    auto mask = torch::rand({F * N, Q, 2}) > 0.6;
    mask.select(1, 3).fill_(false);  // query 3: seen by no camera of any frame
    mask[1].fill_(false);            // camera 1 of frame 0 sees nothing
    if (F == 3) mask.narrow(0, N, N).fill_(false);  // frame 1 sees nothing at all
    const auto weights = torch::randn({F * Q * 8}, torch::kFloat64);
    auto run = [&](bool fast) {
      sca->set_fast_path(fast);
      for (auto& p : sca->parameters()) p.mutable_grad() = torch::Tensor();
      query.mutable_grad() = torch::Tensor();
      value.mutable_grad() = torch::Tensor();
      const auto out = sca->forward(query, value, refs, mask, shapes, starts);
      (out.reshape(-1) * weights).sum().backward();
      std::vector<torch::Tensor> r{out.detach(), query.grad().clone(), value.grad().clone()};
      for (const auto& p : sca->parameters()) r.push_back(p.grad().clone());
      return r;
    };
    const auto plain = run(false), fast = run(true);
    ASSERT_EQ(plain.size(), fast.size());
    EXPECT_EQ(fast[0].sizes(), query.sizes());
    for (size_t i = 0; i < plain.size(); ++i) {
      SCOPED_TRACE("tensor " + std::to_string(i));
      EXPECT_GT(plain[i].abs().max().item<double>(), 0.0);
      EXPECT_TRUE(torch::allclose(fast[i], plain[i], 1e-12, 1e-12));
    }
    // The three frames at once equal each frame alone.
    if (F == 3) {
      torch::NoGradGuard no_grad;
      const auto out = sca->forward(query, value, refs, mask, shapes, starts);
      for (int64_t f = 0; f < F; ++f) {
        const auto alone = sca->forward(query[f], value.narrow(0, f * N, N), refs.narrow(0, f * N, N),
                                        mask.narrow(0, f * N, N), shapes, starts);
        EXPECT_TRUE(torch::allclose(out[f], alone, 1e-12, 1e-12));
      }
    }
  }
  // No camera sees any query: both paths give output_proj(0) + query.
  {
    torch::NoGradGuard no_grad;
    const auto value = torch::randn({N, 26, 8}, torch::kFloat64);
    const auto query = torch::randn({Q, 8}, torch::kFloat64);
    const auto refs = torch::rand({N, Q, 2, 2}, torch::kFloat64);
    const auto none = torch::zeros({N, Q, 2}, torch::kBool);
    const auto expected = sca->output_proj->bias + query;
    for (bool fast : {true, false}) {
      sca->set_fast_path(fast);
      EXPECT_TRUE(torch::allclose(sca->forward(query, value, refs, none, shapes, starts), expected, 1e-12, 1e-12))
          << "fast path " << fast;
    }
  }
  sca->set_fast_path(true);
}

TEST(SpatialCrossAttention, GradientMatchesFiniteDifferences) {
  torch::manual_seed(3);
  DeformableAttentionOptions o;
  o.embed_dims = 4;
  o.num_heads = 2;
  o.num_levels = 1;
  o.num_points = 2;
  o.num_anchors = 2;
  SpatialCrossAttention sca(o, 0.0);
  sca->to(torch::kFloat64);
  const auto shapes = torch::tensor({3, 4}, torch::kInt64).view({1, 2});
  const auto starts = torch::zeros({1}, torch::kInt64);
  auto value = torch::randn({2, 12, 4}, torch::kFloat64).requires_grad_(true);
  auto query = torch::randn({5, 4}, torch::kFloat64).requires_grad_(true);
  const auto refs = torch::rand({2, 5, 2, 2}, torch::kFloat64) * 0.8 + 0.1;
  const auto mask = torch::rand({2, 5, 2}) > 0.3;
  auto f = [&] { return (sca->forward(query, value, refs, mask, shapes, starts) * 0.37).sum(); };
  f().backward();
  const auto gq = query.grad().clone(), gv = value.grad().clone();
  torch::NoGradGuard no_grad;
  const double eps = 1e-6;
  for (auto* pair : {&query, &value}) {
    auto& t = *pair;
    const auto& g = pair == &query ? gq : gv;
    auto flat = t.view(-1);
    for (int64_t i = 0; i < flat.numel(); i += 3) {
      const double x = flat[i].item<double>();
      flat[i] = x + eps;
      const double up = f().item<double>();
      flat[i] = x - eps;
      const double down = f().item<double>();
      flat[i] = x;
      EXPECT_NEAR(g.view(-1)[i].item<double>(), (up - down) / (2 * eps), 1e-6);
    }
  }
}

TEST(ResNet, FrozenStagesAndNormEval) {
  BackboneConfig cfg;
  cfg.depth = 18;
  cfg.frozen_stages = 1;
  cfg.dcn_stages = {0, 0, 0, 0};
  ResNet net(cfg);
  net->train();
  for (const auto& p : net->named_parameters()) {
    const bool frozen = p.key().rfind("conv1.", 0) == 0 || p.key().rfind("bn1.", 0) == 0 ||
                        p.key().rfind("layer1.", 0) == 0 || p.key().find(".bn") != std::string::npos ||
                        p.key().find("downsample.1") != std::string::npos;
    EXPECT_EQ(p.value().requires_grad(), !frozen) << p.key();
  }
  for (const auto& m : net->modules(false)) {
    if (m->as<torch::nn::BatchNorm2d>()) { EXPECT_FALSE(m->is_training()); }
  }
  EXPECT_TRUE(net->layers[2]->is_training());
  EXPECT_EQ(net->out_channels(), (std::vector<int64_t>{128, 256, 512}));
}

// Inference folds every BatchNorm into its convolution (the plain 3x3s, the DCNs, the 1x1s, the downsample and the
// stem): equal to conv then norm to rounding, with running statistics and affine parameters away from (0, 1);
// in train mode (the history pass of a training step runs without gradient) nothing folds: the same bits.
TEST(ResNet, FoldedBatchNormInInferenceMatchesConvThenNorm) {
  for (const int64_t depth : {18, 50}) {
    BackboneConfig cfg;
    cfg.depth = depth;
    cfg.style = depth == 50 ? ResNetStyle::Pytorch : ResNetStyle::Caffe;
    cfg.out_indices = {1, 2, 3};
    cfg.dcn_stages = {0, 0, 1, 1};
    torch::manual_seed(depth);
    ResNet net(cfg);
    net->to(torch::kFloat64);
    trained_looking_norms(*net, 0.5, true);
    {
      torch::NoGradGuard no_grad;
      for (const auto& m : net->modules(false))
        if (auto* dcn = m->as<ModulatedDeformConv2dPackImpl>()) dcn->conv_offset->weight.normal_(0, 0.01);
    }
    const auto images = torch::randn({2, 3, 64, 96}, torch::kFloat64);
    const auto run = [&](bool fold, bool train) {
      net->train(train);
      net->set_fold_norm(fold);
      torch::NoGradGuard no_grad;
      return net->forward(images);
    };
    const auto folded = run(true, false), apart = run(false, false);
    ASSERT_EQ(folded.size(), apart.size());
    for (size_t i = 0; i < folded.size(); ++i) {
      const double scale = std::max(1.0, apart[i].abs().max().item<double>());
      EXPECT_LT((folded[i] - apart[i]).abs().max().item<double>(), 1e-9 * scale) << depth << " level " << i;
      EXPECT_FALSE(torch::equal(folded[i], apart[i])) << "the folded path did not run";
    }
    const auto train_fold = run(true, true), train_apart = run(false, true);
    for (size_t i = 0; i < train_fold.size(); ++i) EXPECT_TRUE(torch::equal(train_fold[i], train_apart[i])) << i;
  }
}

TEST(ResNet, MacsOfResNet50MatchTheKnownFigure) {
  // ResNet-50 at 224 x 224: 4.09 GMACs with the classifier (2.05 M of them), the usual published figure.
  BackboneConfig cfg;
  cfg.depth = 50;
  cfg.style = ResNetStyle::Pytorch;
  cfg.out_indices = {0, 1, 2, 3};
  cfg.dcn_stages = {0, 0, 0, 0};
  ResNet net(cfg);
  const double gmacs = net->macs(224, 224) / 1e9;
  EXPECT_NEAR(gmacs, 4.09 - 0.002, 0.04);
}

TEST(ModulatedDeformConv2dPack, StartsAsHalfAPlainConvolution) {
  // conv_offset is zero-initialised: zero offsets and masks sigmoid(0) = 1/2.
  torch::manual_seed(4);
  ModulatedDeformConv2dPack dcn(3, 5, 2, 1, 1);
  const auto x = torch::randn({2, 3, 9, 8});
  const auto y = dcn(x);
  const auto expected = 0.5 * torch::conv2d(x, dcn->weight, {}, 2, 1);
  EXPECT_TRUE(torch::allclose(y, expected, 1e-5, 1e-5));
}

TEST(FPN, OutputLevelsAndExtraConv) {
  NeckConfig cfg;
  cfg.out_channels = 8;
  cfg.num_outs = 4;
  FPN fpn(std::vector<int64_t>{16, 32, 64}, cfg);
  const auto outs = fpn->forward({torch::randn({2, 16, 20, 30}), torch::randn({2, 32, 10, 15}), torch::randn({2, 64, 5, 8})});
  ASSERT_EQ(outs.size(), 4u);
  EXPECT_EQ(outs[2].sizes(), (std::vector<int64_t>{2, 8, 5, 8}));
  EXPECT_EQ(outs[3].sizes(), (std::vector<int64_t>{2, 8, 3, 4}));
  // The extra level is the stride-2 conv on ReLU of the last output.
  auto* extra = fpn->fpn_convs[3]->as<PlainConvModuleImpl>();
  EXPECT_TRUE(torch::allclose(outs[3], extra->forward(torch::relu(outs[2]))));
}

// Official state-dict keys and shapes at paper scale (spec §6).
TEST(OccupancyNetwork, PaperScaleParameterNamesAndShapes) {
  ModelConfig cfg;
  cfg.fusion.kind = FusionKind::CostVolume;
  OccupancyNetwork net(cfg, GridConfig{});
  std::map<std::string, std::vector<int64_t>> shapes;
  for (const auto& [k, v] : state_dict(*net)) shapes[k] = v.sizes().vec();
  const std::string L = "pts_bbox_head.transformer.encoder.layers.3.";
  const std::string D = "pts_bbox_head.transformer.decoder.";
  const std::vector<std::pair<std::string, std::vector<int64_t>>> expected{
      {"img_backbone.conv1.weight", {64, 3, 7, 7}},
      {"img_backbone.bn1.running_var", {64}},
      {"img_backbone.layer1.0.downsample.0.weight", {256, 64, 1, 1}},
      {"img_backbone.layer1.0.downsample.1.weight", {256}},
      {"img_backbone.layer3.22.conv2.weight", {256, 256, 3, 3}},
      {"img_backbone.layer3.22.conv2.conv_offset.weight", {27, 256, 3, 3}},
      {"img_backbone.layer4.2.conv2.conv_offset.bias", {27}},
      {"img_backbone.layer4.2.conv3.weight", {2048, 512, 1, 1}},
      {"img_neck.lateral_convs.2.conv.weight", {256, 2048, 1, 1}},
      {"img_neck.lateral_convs.0.conv.bias", {256}},
      {"img_neck.fpn_convs.3.conv.weight", {256, 256, 3, 3}},
      {"pts_bbox_head.bev_embedding.weight", {40000, 256}},
      {"pts_bbox_head.positional_encoding.row_embed.weight", {200, 85}},
      {"pts_bbox_head.positional_encoding.col_embed.weight", {200, 85}},
      {"pts_bbox_head.positional_encoding.height_embed.weight", {9999, 86}},
      {"pts_bbox_head.transformer.level_embeds", {4, 256}},
      {"pts_bbox_head.transformer.cams_embeds", {5, 256}},
      {"pts_bbox_head.transformer.can_bus_mlp.0.weight", {128, 18}},
      {"pts_bbox_head.transformer.can_bus_mlp.2.weight", {256, 128}},
      {"pts_bbox_head.transformer.can_bus_mlp.norm.bias", {256}},
      {L + "attentions.0.deformable_attention.sampling_offsets.weight", {256, 256}},
      {L + "attentions.0.deformable_attention.attention_weights.weight", {128, 256}},
      {L + "attentions.0.deformable_attention.attention_weights.bias", {128}},
      {L + "attentions.0.deformable_attention.value_proj.weight", {256, 256}},
      {L + "attentions.0.output_proj.weight", {256, 256}},
      {L + "ffns.0.layers.0.0.weight", {512, 256}},
      {L + "ffns.0.layers.1.weight", {256, 512}},
      {L + "norms.1.bias", {256}},
      {D + "conv_layers.2.conv.weight", {256, 256, 3, 3}},
      {D + "conv_layers.2.bn.num_batches_tracked", {}},
      {D + "aspp_head.aspp_modules.0.conv.weight", {256, 256, 1, 1}},
      {D + "aspp_head.aspp_modules.3.conv.weight", {256, 256, 3, 3}},
      {D + "aspp_head.bottleneck.conv.weight", {256, 1024, 3, 3}},
      {D + "deconv.conv.weight", {1024, 256, 3, 3}},
      {D + "deconv.bn.running_mean", {1024}},
      {"pts_bbox_head.transformer.predicter.0.weight", {128, 64}},
      {"pts_bbox_head.transformer.predicter.2.weight", {16, 128}},
      {"pts_bbox_head.transformer.costvolume.resnet.conv_head.conv.weight", {16, 1008, 3, 3, 3}},
  };
  for (const auto& [k, s] : expected) {
    ASSERT_TRUE(shapes.count(k)) << k;
    EXPECT_EQ(shapes[k], s) << k;
  }
  // Exactly the official encoder-layer and decoder key sets.
  int64_t layer_keys = 0, decoder_params = 0;
  for (const auto& [k, s] : shapes) {
    if (k.rfind(L, 0) == 0) ++layer_keys;
  }
  EXPECT_EQ(layer_keys, 16);  // 6 deformable attention + 2 output_proj + 4 FFN + 4 norms
  for (const auto& p : net->pts_bbox_head->transformer->occupancy_decoder->conv_decoder->parameters()) decoder_params += p.numel();
  // 3 x (256·256·9 + 512) + (256·256 + 3·256·256·9 + 4·512) + (1024·256·9 + 512) + (256·1024·9 + 2048)
  EXPECT_EQ(decoder_params, 3 * (589824 + 512) + (65536 + 3 * 589824 + 4 * 512) + (2359296 + 512) + (2359296 + 2048));
  EXPECT_FALSE(shapes.count("pts_bbox_head.transformer.occupancy_decoder.predicter.0.weight"));
  // No TSA keys without TSA, and norms.2 only with it.
  EXPECT_FALSE(shapes.count(L + "norms.2.weight"));
}

TEST(OccupancyNetwork, TemporalSelfAttentionKeys) {
  ModelConfig cfg = tiny_model(FusionKind::TemporalSelfAttention);
  cfg.encoder.embed_dims = cfg.neck.out_channels = 256;
  cfg.encoder.num_heads = 8;
  OccupancyNetwork net(cfg, tiny_grid());
  std::map<std::string, std::vector<int64_t>> shapes;
  for (const auto& [k, v] : state_dict(*net)) shapes[k] = v.sizes().vec();
  const std::string L = "pts_bbox_head.transformer.encoder.layers.0.";
  EXPECT_EQ(shapes.at(L + "attentions.0.sampling_offsets.weight"), (std::vector<int64_t>{128, 512}));
  EXPECT_EQ(shapes.at(L + "attentions.0.attention_weights.weight"), (std::vector<int64_t>{64, 512}));
  EXPECT_EQ(shapes.at(L + "attentions.0.value_proj.weight"), (std::vector<int64_t>{256, 256}));
  EXPECT_EQ(shapes.at(L + "attentions.1.deformable_attention.value_proj.weight"), (std::vector<int64_t>{256, 256}));
  EXPECT_TRUE(shapes.count(L + "norms.2.weight"));
}

TEST(OccupancyNetwork, InitialisationFollowsTheSpec) {
  OccupancyNetwork net(tiny_model(), tiny_grid());
  const auto& sca = net->pts_bbox_head->transformer->encoder->layers[0]->as<BEVEncoderLayerImpl>()
                        ->attentions[0]->as<SpatialCrossAttentionImpl>();
  const auto& msda = sca->deformable_attention;
  EXPECT_EQ(msda->sampling_offsets->weight.abs().max().item<float>(), 0.0f);
  EXPECT_EQ(msda->attention_weights->weight.abs().max().item<float>(), 0.0f);
  EXPECT_EQ(sca->output_proj->bias.abs().max().item<float>(), 0.0f);
  // Head 0 points along +x: offsets (1, 0), (2, 0), ... for points 0, 1, ...
  const auto bias = msda->sampling_offsets->bias.view({4, 4, 4, 2});
  EXPECT_FLOAT_EQ(bias[0][0][1][0].item<float>(), 2.0f);
  EXPECT_FLOAT_EQ(bias[0][0][1][1].item<float>(), 0.0f);
  // Head 1 of 4 (90°): (0, 1) scaled by point index + 1.
  EXPECT_NEAR(bias[1][2][2][0].item<float>(), 0.0f, 1e-6);
  EXPECT_NEAR(bias[1][2][2][1].item<float>(), 3.0f, 1e-6);
}

// The nuScenes decoder: a per-cell MLP whose output splits z-major (channel = z·F + c), then the predicter.
TEST(OccupancyDecoder, NuscenesMlpIsZMajor) {
  torch::manual_seed(6);
  DecoderConfig cfg;
  cfg.kind = DecoderKind::Mlp;
  cfg.mlp_hidden = 12;
  cfg.mlp_out = 8 * 3;  // Z = 8, F = 3
  OccupancyDecoder dec(16, 8, 18, cfg);
  EXPECT_EQ(dec->voxel_channels(), 3);
  const int64_t H = 4, W = 5;
  const auto bev = torch::randn({H * W, 16});
  const auto logits = dec->forward(bev, H, W);
  ASSERT_EQ(logits.sizes(), (std::vector<int64_t>{W, H, 8, 18}));
  const int64_t h = 2, w = 3, z = 5;
  const auto cell = dec->mlp_decoder->forward(bev[h * W + w]);  // (24)
  const auto expected = dec->predicter->forward(cell.slice(0, z * 3, z * 3 + 3));
  EXPECT_TRUE(torch::allclose(logits[w][h][z], expected, 1e-5, 1e-6));
  std::map<std::string, std::vector<int64_t>> names;
  for (const auto& [k, v] : state_dict(*dec)) names[k] = v.sizes().vec();
  EXPECT_EQ(names.at("decoder.0.weight"), (std::vector<int64_t>{12, 16}));
  EXPECT_EQ(names.at("predicter.2.weight"), (std::vector<int64_t>{18, 6}));
}

// The Waymo decoder's 1024 -> (64, 16) split: channel k -> (c = k div Z, z = k mod Z).
TEST(OccupancyDecoder, ConvChannelSplitIsCMajor) {
  torch::manual_seed(8);
  DecoderConfig cfg;
  cfg.conv_num = 1;
  cfg.aspp_dilations = {1, 2};
  cfg.pillar_h = 2;
  OccupancyDecoder dec(8, 4, 5, cfg);  // E = 8, Z = 4 -> F = 4
  dec->eval();
  const int64_t H = 3, W = 6;
  const auto bev = torch::randn({H * W, 8});
  const auto logits = dec->forward(bev, H, W);
  const auto maps = dec->conv_decoder->forward(bev.view({H, W, 8}).permute({2, 0, 1}).unsqueeze(0))[0];  // (16, H, W)
  const int64_t h = 1, w = 4, z = 2;
  const auto feature = torch::stack({maps[0 * 4 + z][h][w], maps[1 * 4 + z][h][w], maps[2 * 4 + z][h][w], maps[3 * 4 + z][h][w]});
  EXPECT_TRUE(torch::allclose(logits[w][h][z], dec->predicter->forward(feature), 1e-5, 1e-6));
}

TEST(StateDict, StrictLoadingRoundTripsAndListsEveryProblem) {
  torch::manual_seed(5);
  OccupancyNetwork a(tiny_model(), tiny_grid()), b(tiny_model(), tiny_grid());
  auto sd = state_dict(*a);
  load_state_dict_strict(*b, sd, "weights.safetensors");
  for (const auto& [k, v] : state_dict(*b)) {
    const auto it = std::find_if(sd.begin(), sd.end(), [&](const auto& e) { return e.first == k; });
    ASSERT_NE(it, sd.end());
    EXPECT_TRUE(torch::equal(it->second, v)) << k;
  }
  auto bad = sd;
  bad.erase(bad.begin());                                        // missing
  bad.emplace_back("img_backbone.extra.weight", torch::zeros(1));  // unknown
  for (auto& [k, v] : bad) {
    if (k == "pts_bbox_head.transformer.level_embeds") v = torch::zeros({3, 64});  // mis-shaped
    if (k == "pts_bbox_head.transformer.cams_embeds") v = v.to(torch::kFloat64);    // mis-typed
  }
  try {
    load_state_dict_strict(*b, bad, "weights.safetensors");
    FAIL() << "expected an error";
  } catch (const Error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("weights.safetensors"), std::string::npos) << m;
    EXPECT_NE(m.find("1 unknown: img_backbone.extra.weight"), std::string::npos) << m;
    EXPECT_NE(m.find("1 missing: " + sd.front().first), std::string::npos) << m;
    EXPECT_NE(m.find("pts_bbox_head.transformer.level_embeds (file [3, 64], model [4, 64])"), std::string::npos) << m;
    EXPECT_NE(m.find("1 mis-typed: pts_bbox_head.transformer.cams_embeds (file Double, model Float)"), std::string::npos)
        << m;
  }
  // Nothing was copied: the failed load left the model as it was.
  for (const auto& [k, v] : state_dict(*b)) {
    const auto it = std::find_if(sd.begin(), sd.end(), [&](const auto& e) { return e.first == k; });
    EXPECT_TRUE(torch::equal(it->second, v)) << k;
  }
}

TEST(OccupancyNetwork, ConfigMismatchIsAUsageError) {
  auto cfg = tiny_model(FusionKind::CostVolume);
  cfg.encoder.embed_dims = cfg.neck.out_channels = 60;  // not divisible by Z = 8
  cfg.encoder.num_heads = 4;
  EXPECT_THROW(validate_model_config(cfg, tiny_grid()), Error);
  cfg = tiny_model();
  cfg.neck.out_channels = 32;
  EXPECT_THROW(validate_model_config(cfg, tiny_grid()), Error);
}

}  // namespace
}  // namespace cvtocc
