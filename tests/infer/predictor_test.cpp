#include "cvtocc/infer/occupancy_predictor.h"

#include <functional>
#include <utility>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "../models/tiny_network.h"
#include "cvtocc/core/error.h"
#include "cvtocc/infer/history_evidence.h"
#include "cvtocc/models/bev_history.h"
#include "cvtocc/models/solofusion_network.h"

namespace cvtocc {
namespace {
// The BEVFormer family's stream state: the predictor's BEV history.
const BevHistory& bev_history(const OccupancyPredictor& p) {
  return dynamic_cast<const BevHistoryStream&>(p.state()).history;
}
}  // namespace
namespace {

ExperimentConfig tiny_experiment(FusionKind kind) {
  ExperimentConfig cfg;
  cfg.grid = testing::tiny_grid();
  cfg.model = testing::tiny_model(kind);
  cfg.data.temporal.test_offsets = {4, 2, 0};
  return cfg;
}

PredictorFrame frame(int64_t t, const std::string& scene) {
  torch::manual_seed(100 + t);
  PredictorFrame f;
  f.images = torch::rand({5, 3, 96, 160}) * 255;
  f.ego2img = testing::waymo_rig_ego2img(160, 96);
  f.ego2global = torch::eye(4, torch::kFloat64);
  f.ego2global[0][3] = 1.2 * static_cast<double>(t);
  f.image_height = 96;
  f.image_width = 160;
  f.scene = scene;
  return f;
}

// The history the predictor should fuse at frame t of scene "a" (offsets 4 and 2 of the tiny experiment config,
// oldest first; one zero BEV posed like the current frame when none is there yet), built by hand: the BEVs
// from bev_of(frame index) and the poses stacked with the current frame's last.
std::pair<torch::Tensor, torch::Tensor> history_by_hand(int64_t t, const PredictorFrame& f,
                                                        const std::function<torch::Tensor(int64_t)>& bev_of) {
  std::vector<torch::Tensor> hist, poses;
  for (int64_t s : {4, 2}) {
    if (s <= t) {
      hist.push_back(bev_of(t - s));
      poses.push_back(frame(t - s, "a").ego2global);
    }
  }
  if (hist.empty()) {
    hist.push_back(torch::zeros({2500, 64}));
    poses.push_back(f.ego2global);
  }
  poses.push_back(f.ego2global);
  return {torch::stack(hist), torch::stack(poses)};
}


// The streaming predictor must give, at every frame, what one forward pass gives with the history BEVs of
// frames t − 4 and t − 2 computed afresh (spec §2.3), a zero BEV when there are none, and it must reset on a
// new scene.
TEST(OccupancyPredictor, StreamingEqualsAFreshForwardWithTheSelectedHistory) {
  for (auto kind : {FusionKind::CostVolume, FusionKind::TemporalSelfAttention}) {
    const auto cfg = tiny_experiment(kind);
    torch::manual_seed(0);
    OccupancyNetwork net(cfg.model, cfg.grid);
    net->eval();
    OccupancyPredictor predictor(cfg, net.ptr());
    torch::NoGradGuard no_grad;
    std::vector<torch::Tensor> bevs;  // fresh pre-fusion BEVs of every frame, recomputed from scratch
    for (int64_t t = 0; t < 6; ++t) {
      const auto f = frame(t, "a");
      const auto out = predictor.push(f);
      const auto [hist, poses] = history_by_hand(t, f, [&](int64_t k) { return bevs[k]; });
      const auto ref = net->forward(f.images, f.ego2img, 96, 160, hist, poses);
      // Each stored BEV is the one the streaming pass computed with its own history (TSA is recurrent).
      bevs.push_back(ref.bev);
      EXPECT_EQ(out.history_frames, hist.size(0)) << t;
      EXPECT_LT((out.logits - ref.logits).abs().max().item<float>(), 1e-4) << "frame " << t;
      EXPECT_TRUE(torch::equal(out.semantics, out.logits.argmax(-1).to(torch::kUInt8)));
    }
    EXPECT_EQ(bev_history(predictor).size(), 4);
    // A new scene starts afresh: the same output as the first frame of a fresh predictor.
    const auto again = predictor.push(frame(0, "b"));
    OccupancyPredictor fresh(cfg, net.ptr());
    const auto first = fresh.push(frame(0, "b"));
    EXPECT_EQ(bev_history(predictor).size(), 1);
    EXPECT_LT((again.logits - first.logits).abs().max().item<float>(), 1e-5);
  }
}

// A donor scene's frame: other images at the same position (the poses are never used by the ablation).
PredictorFrame donor_frame(int64_t t) {
  auto f = frame(t, "donor");
  torch::manual_seed(900 + t);
  f.images = torch::rand({5, 3, 96, 160}) * 255;
  f.ego2global[1][3] = 5.0;
  return f;
}

// The test-time history ablations (eval.history) against the history built by hand for one forward pass each:
// copies (every selected slot the current frame's BEV and pose; TSA's previous BEV the frame's own BEV encoded
// without one), none (the first-frame rule at every frame: nothing is kept), shuffled (the donor frames' BEVs,
// TSA's chain running through them, at this scene's poses). The network's own history source is left as it was.
TEST(OccupancyPredictor, HistoryAblationsEqualAForwardWithTheHistoryByHand) {
  for (auto kind : {FusionKind::CostVolume, FusionKind::TemporalSelfAttention, FusionKind::WarpConcat}) {
    for (auto ablation : {HistoryAblation::Copies, HistoryAblation::None, HistoryAblation::Shuffled}) {
      auto cfg = tiny_experiment(kind);
      cfg.eval.history = ablation;
      torch::manual_seed(0);
      OccupancyNetwork net(cfg.model, cfg.grid);
      net->eval();
      OccupancyPredictor predictor(cfg, net.ptr());
      EXPECT_EQ(predictor.needs_donor(), ablation == HistoryAblation::Shuffled);
      torch::NoGradGuard no_grad;
      std::vector<torch::Tensor> donor_bevs;
      const std::string what =
          std::string(enum_name(kind, fusion_kind_names())) + " " + enum_name(ablation, history_ablation_names());
      for (int64_t t = 0; t < 6; ++t) {
        const auto f = frame(t, "a"), d = donor_frame(t);
        const auto out = predictor.push(f, ablation == HistoryAblation::Shuffled ? &d : nullptr);
        std::vector<torch::Tensor> hist, poses;
        int64_t real = 0;  // history frames the protocol would select
        for (int64_t s : {4, 2}) {
          if (s > t) continue;
          ++real;
          if (ablation == HistoryAblation::Shuffled) {
            hist.push_back(donor_bevs[t - s]);
            poses.push_back(frame(t - s, "a").ego2global);
          }
        }
        if (ablation == HistoryAblation::Copies) {
          const auto own = net->history_bev(f.images, f.ego2img, 96, 160);  // the frame's BEV without a previous one
          for (int64_t i = 0; i < std::max<int64_t>(real, 1); ++i) {
            hist.push_back(own);
            poses.push_back(f.ego2global);
          }
        }
        if (hist.empty()) {  // the first-frame rule: one zero BEV at the current pose
          hist.push_back(torch::zeros({2500, 64}));
          poses.push_back(f.ego2global);
        }
        poses.push_back(f.ego2global);
        const auto h = torch::stack(hist), p = torch::stack(poses);
        const auto ref = net->forward(f.images, f.ego2img, 96, 160, h, p);
        if (ablation == HistoryAblation::Shuffled) donor_bevs.push_back(net->history_bev(d.images, d.ego2img, 96, 160, h, p));
        EXPECT_LT((out.logits - ref.logits).abs().max().item<float>(), 1e-4) << what << ", frame " << t;
      }
      EXPECT_EQ(bev_history(predictor).size(), ablation == HistoryAblation::None ? 0 : 4) << what;
      EXPECT_EQ(net->config().fusion.history_source, HistorySource::Frames) << what;
    }
  }
}

// An oracle-history model streams with each frame's labels as its history BEV (its own BEV is not kept), and
// refuses a frame without labels.
TEST(OccupancyPredictor, OracleHistoryStreamsTheLabelsOfThePreviousFrames) {
  auto cfg = tiny_experiment(FusionKind::CostVolume);
  cfg.model.fusion.history_source = HistorySource::OracleLabels;
  torch::manual_seed(0);
  OccupancyNetwork net(cfg.model, cfg.grid);
  net->eval();
  OccupancyPredictor predictor(cfg, net.ptr());
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> labels;
  for (int64_t t = 0; t < 5; ++t) {
    auto f = frame(t, "a");
    f.semantics = torch::randint(0, 16, {50, 50, 8}).to(torch::kUInt8);
    labels.push_back(f.semantics);
    const auto out = predictor.push(f);
    const auto [hist, poses] =
        history_by_hand(t, f, [&](int64_t k) { return oracle_history_bev(labels[k], 64, 15); });
    const auto ref = net->forward(f.images, f.ego2img, 96, 160, hist, poses);
    EXPECT_LT((out.logits - ref.logits).abs().max().item<float>(), 1e-4) << t;
  }
  EXPECT_THROW(predictor.push(frame(5, "a")), Error);
}

// Shuffled needs a donor frame for every frame; the single-frame model has no history to ablate.
TEST(OccupancyPredictor, HistoryAblationsRefuseAMissingDonorAndSkipTheSingleFrameModel) {
  auto cfg = tiny_experiment(FusionKind::CostVolume);
  cfg.eval.history = HistoryAblation::Shuffled;
  torch::manual_seed(0);
  OccupancyNetwork net(cfg.model, cfg.grid);
  OccupancyPredictor predictor(cfg, net.ptr());
  EXPECT_THROW(predictor.push(frame(0, "a")), Error);
  auto single = tiny_experiment(FusionKind::None);
  single.eval.history = HistoryAblation::Shuffled;
  OccupancyNetwork net1(single.model, single.grid);
  OccupancyPredictor p1(single, net1.ptr());
  EXPECT_FALSE(p1.needs_donor());
  EXPECT_EQ(p1.history_ablation(), HistoryAblation::Frames);
}

// SOLOFusion: its first-frame rule is copies of the frame, so none and copies both give every frame as a first
// frame; shuffled starts as the protocol does (copies at the first frame) and then fuses the donor's stream.
TEST(OccupancyPredictor, SoloFusionHistoryAblations) {
  ExperimentConfig cfg;
  cfg.grid = testing::tiny_grid();
  cfg.model = testing::tiny_solofusion_model();
  torch::manual_seed(0);
  SoloFusionNetwork net(cfg.model, cfg.grid);
  net->eval();
  torch::NoGradGuard no_grad;
  const auto run = [&](HistoryAblation a) {
    auto c = cfg;
    c.eval.history = a;
    OccupancyPredictor p(c, net.ptr());
    std::vector<torch::Tensor> logits;
    for (int64_t t = 0; t < 3; ++t) {
      const auto d = donor_frame(t);
      logits.push_back(p.push(frame(t, "a"), a == HistoryAblation::Shuffled ? &d : nullptr).logits);
    }
    return logits;
  };
  const auto frames = run(HistoryAblation::Frames), copies = run(HistoryAblation::Copies),
             none = run(HistoryAblation::None), shuffled = run(HistoryAblation::Shuffled);
  OccupancyPredictor first(cfg, net.ptr());
  for (int64_t t = 0; t < 3; ++t) {
    first.reset();
    const auto alone = first.push(frame(t, "a")).logits;
    EXPECT_TRUE(torch::equal(copies[t], alone)) << t;
    EXPECT_TRUE(torch::equal(none[t], alone)) << t;
  }
  EXPECT_TRUE(torch::equal(shuffled[0], frames[0]));
  EXPECT_FALSE(torch::equal(shuffled[2], frames[2]));
  EXPECT_FALSE(torch::equal(shuffled[2], copies[2]));
}

// The history memory that eval and infer report (history_peak_mib) is SOLOFusion's own state for it, each storage
// once: after a scene's first frame its copies share one BEV and one stereo map; three frames hold three of each.
TEST(OccupancyPredictor, ReportsSoloFusionsHistoryMemory) {
  ExperimentConfig cfg;
  cfg.grid = testing::tiny_grid();
  cfg.model = testing::tiny_solofusion_model();
  torch::manual_seed(0);
  OccupancyPredictor p(cfg, make_occupancy_model(cfg.model, cfg.grid));
  p.push(frame(0, "a"));
  const auto& stream = dynamic_cast<const SoloFusionHistory&>(p.state());  // its own state, not a BEV history
  const int64_t one = stream.bytes();
  EXPECT_EQ(p.history_peak_bytes(), one);
  const int64_t bev = stream.bevs[0].numel() * 4, stereo = stream.stereo_features[0].numel() * 4;
  EXPECT_GE(one, bev + stereo);
  p.push(frame(1, "a"));
  p.push(frame(2, "a"));
  EXPECT_GE(p.history_peak_bytes(), 3 * (bev + stereo));
  EXPECT_EQ(p.history_peak_bytes(), dynamic_cast<const SoloFusionHistory&>(p.state()).bytes());
}

// The evidence's AUC from histograms, worked by hand: a above b everywhere is 1, below is 0, the same
// distribution is 0.5, and a shared bin counts half.
TEST(HistoryEvidence, HistogramAucWorkedByHand) {
  EXPECT_DOUBLE_EQ(histogram_auc({0, 0, 3}, {2, 0, 0}), 1.0);
  EXPECT_DOUBLE_EQ(histogram_auc({2, 0, 0}, {0, 0, 3}), 0.0);
  EXPECT_DOUBLE_EQ(histogram_auc({1, 2, 1}, {2, 4, 2}), 0.5);
  // a = {bin 1: 1, bin 2: 1}, b = {bin 1: 2}: pairs (a1, b) tie twice = 1, (a2, b) win twice = 2; 3 / 4.
  EXPECT_DOUBLE_EQ(histogram_auc({0, 1, 1}, {0, 2, 0}), 0.75);
  EXPECT_DOUBLE_EQ(histogram_auc({0, 0, 0}, {1, 0, 0}), 0.5);  // nothing to compare
}

// The decision with per-class offsets (eval.logit_adjustment): the fused subtract-and-argmax equals the class
// by class reference on random logits and offsets, in float32 and float64; no offsets is the plain argmax.
TEST(DecideClasses, FastPathEqualsTheReferenceOnRandomLogits) {
  torch::manual_seed(7);
  for (auto dtype : {torch::kFloat32, torch::kFloat64}) {
    const auto logits = torch::randn({6, 5, 4, 16}, dtype) * 3;
    std::vector<double> offsets;
    for (int c = 0; c < 16; ++c) offsets.push_back(0.37 * c - 1.5);
    const auto fast = decide_classes(logits, offsets);
    EXPECT_EQ(fast.sizes(), (std::vector<int64_t>{6, 5, 4}));
    EXPECT_EQ(fast.scalar_type(), torch::kUInt8);
    EXPECT_TRUE(torch::equal(fast, decide_classes_reference(logits, offsets)));
    // The offsets matter: with these, some voxels change class.
    const auto plain = decide_classes(logits, {});
    EXPECT_TRUE(torch::equal(plain, logits.argmax(-1).to(torch::kUInt8)));
    EXPECT_TRUE(torch::equal(plain, decide_classes_reference(logits, {})));
    EXPECT_GT((plain != fast).sum().item<int64_t>(), 0);
  }
}

// Worked by hand: logits (2, 1, 0) pick class 0; an offset of 1.5 on class 0 hands it to class 1, and a further
// −2 on class 2 hands it to class 2.
TEST(DecideClasses, OffsetsShiftTheDecisionAsWorkedByHand) {
  const auto logits = torch::tensor({2.0, 1.0, 0.0}, torch::kFloat32).reshape({1, 3});
  EXPECT_EQ(decide_classes(logits, {}).item<int>(), 0);
  EXPECT_EQ(decide_classes(logits, {1.5, 0, 0}).item<int>(), 1);
  EXPECT_EQ(decide_classes(logits, {1.5, 0, -2}).item<int>(), 2);
  EXPECT_THROW(decide_classes(logits, {1.0, 2.0}), std::exception);
}

// The predictor applies the offsets to its decision and keeps the network's logits untouched.
TEST(OccupancyPredictor, DecisionOffsetsChangeSemanticsNotLogits) {
  const auto cfg = tiny_experiment(FusionKind::None);
  torch::manual_seed(0);
  OccupancyNetwork net(cfg.model, cfg.grid);
  OccupancyPredictor plain(cfg, net.ptr());
  const auto a = plain.push(frame(0, "s"));
  std::vector<double> offsets(static_cast<size_t>(cfg.model.num_classes), 0.0);
  offsets.back() = 1e6;  // the last class can never win
  OccupancyPredictor shifted(cfg, net.ptr());
  shifted.set_decision_offsets(offsets);
  const auto b = shifted.push(frame(0, "s"));
  EXPECT_TRUE(torch::equal(a.logits, b.logits));
  EXPECT_TRUE(torch::equal(b.semantics, decide_classes(a.logits, offsets)));
  EXPECT_EQ((b.semantics == cfg.model.num_classes - 1).sum().item<int64_t>(), 0);
  EXPECT_THROW(shifted.set_decision_offsets({1.0}), Error);
}

}  // namespace
}  // namespace cvtocc
