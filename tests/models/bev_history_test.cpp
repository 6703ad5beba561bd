#include "cvtocc/models/bev_history.h"

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "tiny_network.h"

namespace cvtocc {
namespace {

torch::Tensor pose_at(double x) {
  auto p = torch::eye(4, torch::kFloat64);
  p[0][3] = x;
  return p;
}

// Frame k's BEV is filled with k, its pose is a translation by k metres.
void push_frame(BevHistory& h, int64_t k) { h.push(torch::full({6, 4}, static_cast<float>(k)), pose_at(k)); }

std::vector<int64_t> selected_frames(const HistorySelection& sel) {
  std::vector<int64_t> out;
  for (int64_t i = 0; i < sel.size(); ++i) out.push_back(static_cast<int64_t>(sel.bevs[i][0][0].item<float>()));
  return out;
}

TEST(BevHistory, SelectsTheConfiguredOffsetsOldestFirst) {
  BevHistory h({{6, 4, 2, 0}, true});
  EXPECT_EQ(h.capacity(), 6);
  ASSERT_TRUE(h.begin_frame("a"));
  for (int64_t t = 0; t < 10; ++t) {
    ASSERT_FALSE(t > 0 && h.begin_frame("a"));
    const auto sel = h.select(pose_at(t), {6, 4}, torch::kFloat32);
    std::vector<int64_t> expected;
    for (int64_t s : {6, 4, 2}) {
      if (s <= t) expected.push_back(t - s);
    }
    if (expected.empty()) {
      // The zero BEV posed like the current frame.
      ASSERT_EQ(sel.size(), 1) << t;
      EXPECT_EQ(sel.bevs.abs().sum().item<float>(), 0.f);
      EXPECT_TRUE(torch::equal(sel.ego2global[0], pose_at(t)));
    } else {
      EXPECT_EQ(selected_frames(sel), expected) << "frame " << t;
      for (size_t i = 0; i < expected.size(); ++i) {
        EXPECT_TRUE(torch::equal(sel.ego2global[i], pose_at(expected[i])));
      }
    }
    ASSERT_EQ(sel.ego2global.size(0), sel.size() + 1);
    EXPECT_TRUE(torch::equal(sel.ego2global[-1], pose_at(t)));
    push_frame(h, t);
    EXPECT_LE(h.size(), 6);
  }
}

TEST(BevHistory, NoZeroBevWhenDisabledAndNothingForSingleFrameConfigs) {
  BevHistory tsa({{30, 25, 20, 15, 10, 5, 0}, false});
  tsa.begin_frame("a");
  for (int64_t t = 0; t < 5; ++t) {
    const auto sel = tsa.select(pose_at(t), {6, 4}, torch::kFloat32);
    EXPECT_EQ(sel.size(), 0);
    EXPECT_FALSE(sel.bevs.defined());
    EXPECT_EQ(sel.ego2global.size(0), 1);
    push_frame(tsa, t);
  }
  EXPECT_EQ(selected_frames(tsa.select(pose_at(5), {6, 4}, torch::kFloat32)), std::vector<int64_t>{0});

  BevHistory single({{0}, true});
  EXPECT_EQ(single.capacity(), 0);
  single.begin_frame("a");
  push_frame(single, 0);
  EXPECT_EQ(single.size(), 0);
  EXPECT_EQ(single.select(pose_at(1), {6, 4}, torch::kFloat32).size(), 0);
}

TEST(BevHistory, ANewSceneClearsTheCacheAndMemoryIsBounded) {
  BevHistory h({{3, 2, 1, 0}, true});
  h.begin_frame("a");
  for (int64_t t = 0; t < 8; ++t) push_frame(h, t);
  const int64_t per_entry = 6 * 4 * 4 + 16 * 8;
  EXPECT_EQ(h.size(), 3);
  EXPECT_EQ(h.bytes(), 3 * per_entry);
  EXPECT_EQ(h.peak_bytes(), 3 * per_entry);
  EXPECT_EQ(selected_frames(h.select(pose_at(8), {6, 4}, torch::kFloat32)), (std::vector<int64_t>{5, 6, 7}));
  EXPECT_TRUE(h.begin_frame("b"));
  EXPECT_EQ(h.size(), 0);
  EXPECT_EQ(h.bytes(), 0);
  h.reset();
  EXPECT_TRUE(h.begin_frame("b"));  // after reset even the same scene starts afresh
}

class TrainingHistory : public ::testing::Test {
 protected:
  void SetUp() override {
    torch::manual_seed(3);
    images = torch::rand({3, 5, 3, 96, 160}) * 255;
    ego2img = testing::waymo_rig_ego2img(160, 96).unsqueeze(0).repeat({3, 1, 1, 1});
    ego2global = torch::stack({pose_at(0), pose_at(1.5), pose_at(3)});
  }
  torch::Tensor images, ego2img, ego2global;
};

TEST_F(TrainingHistory, HistoryBevsAreEvalModeEncoderOutputsWithoutGradient) {
  for (auto kind : {FusionKind::CostVolume, FusionKind::TemporalSelfAttention}) {
    OccupancyNetwork net(testing::tiny_model(kind), testing::tiny_grid());
    net->train();
    const auto sel = training_history(*net, images, ego2img, ego2global, torch::tensor({false, true, true}), 96, 160);
    EXPECT_TRUE(net->is_training());
    ASSERT_EQ(sel.size(), 2);
    EXPECT_FALSE(sel.bevs.requires_grad());
    EXPECT_TRUE(torch::equal(sel.ego2global, ego2global));
    // The same BEVs by hand: features in train mode (batch of both frames), encoder in eval mode, oldest first,
    // the TSA chain feeding frame 0's BEV to frame 1.
    torch::NoGradGuard no_grad;
    const auto feats = net->image_features(images.slice(0, 0, 2).reshape({10, 3, 96, 160}));
    net->eval();
    auto frame_feats = [&](int64_t i) {
      std::vector<torch::Tensor> f;
      for (const auto& l : feats) f.push_back(l.narrow(0, 5 * i, 5));
      return f;
    };
    const auto bev0 = net->encode(frame_feats(0), ego2img[0], 96, 160);
    const auto prev = kind == FusionKind::TemporalSelfAttention ? bev0 : torch::Tensor();
    const auto bev1 = net->encode(frame_feats(1), ego2img[1], 96, 160, prev);
    EXPECT_LT((sel.bevs[0] - bev0).abs().max().item<float>(), 1e-4);
    EXPECT_LT((sel.bevs[1] - bev1).abs().max().item<float>(), 1e-4);
  }
}

TEST_F(TrainingHistory, SceneChangesResetTheListAndAFirstFrameHasNoHistory) {
  OccupancyNetwork net(testing::tiny_model(FusionKind::CostVolume), testing::tiny_grid());
  net->train();
  // Frame 1 starts the current scene: frame 0 (previous scene) is dropped.
  const auto sel = training_history(*net, images, ego2img, ego2global, torch::tensor({false, false, true}), 96, 160);
  ASSERT_EQ(sel.size(), 1);
  EXPECT_TRUE(torch::equal(sel.ego2global, ego2global.slice(0, 1, 3)));
  // The current frame starts its scene: no history at all.
  const auto none = training_history(*net, images, ego2img, ego2global, torch::tensor({false, true, false}), 96, 160);
  EXPECT_EQ(none.size(), 0);
  EXPECT_TRUE(torch::equal(none.ego2global, ego2global.slice(0, 2, 3)));
  // A single-frame queue.
  const auto single = training_history(*net, images.slice(0, 2, 3), ego2img.slice(0, 2, 3), ego2global.slice(0, 2, 3),
                                        torch::tensor({false}), 96, 160);
  EXPECT_EQ(single.size(), 0);
}

// ego2img of the rig with the ego frame shifted by (dx, dy) metres: what a frame whose cameras sit elsewhere on the
// car sees (each history frame of the batched-frame tests gets a rig of its own).
torch::Tensor shifted_rig(const torch::Tensor& ego2img, double dx, double dy) {
  auto shift = torch::eye(4, torch::kFloat64);
  shift[0][3] = dx;
  shift[1][3] = dy;
  return torch::matmul(ego2img, shift);
}

// The fast history pass (the frames from the last scene change on encoded in batches of frames, encode_frames)
// against the plain loop (one encode per frame, the dropped frames included), in double: the same BEVs and
// poses, in one batch, in batches of two frames and of one, with and without a scene change in the queue.
TEST_F(TrainingHistory, BatchedFramesEqualThePlainLoopInDouble) {
  OccupancyNetwork net(testing::tiny_model(FusionKind::CostVolume), testing::tiny_grid());
  net->to(torch::kFloat64);
  net->train();
  const auto imgs = torch::cat({images, images.slice(0, 0, 1).flip(-1)}).to(torch::kFloat64);  // 4 frames
  const auto e2i = torch::stack({ego2img[0], shifted_rig(ego2img[1], 0.8, -0.3), shifted_rig(ego2img[2], -0.5, 0.6),
                                 ego2img[0]});
  const auto e2g = torch::cat({ego2global, pose_at(4.5).unsqueeze(0)});
  const int64_t Q = net->num_queries();
  for (const auto& exists : {torch::tensor({false, true, true, true}), torch::tensor({false, false, true, true})}) {
    net->set_fast_paths(false);
    const auto plain = training_history(*net, imgs, e2i, e2g, exists, 96, 160);
    net->set_fast_paths(true);
    for (int64_t per_batch : {3, 2, 1}) {
      SCOPED_TRACE("frames per batch " + std::to_string(per_batch));
      const auto fast = training_history(*net, imgs, e2i, e2g, exists, 96, 160, {}, per_batch * Q);
      ASSERT_EQ(fast.size(), plain.size());
      EXPECT_TRUE(torch::equal(fast.ego2global, plain.ego2global));
      EXPECT_TRUE(torch::allclose(fast.bevs, plain.bevs, 1e-10, 1e-10));
      EXPECT_TRUE(net->is_training());
    }
  }
  // The frames' BEVs differ (each rig and image its own), so a batch that mixed up its frames would be seen.
  const auto sel = training_history(*net, imgs, e2i, e2g, torch::tensor({false, true, true, true}), 96, 160);
  EXPECT_GT((sel.bevs[0] - sel.bevs[1]).abs().max().item<double>(), 1e-3);
  EXPECT_GT((sel.bevs[1] - sel.bevs[2]).abs().max().item<double>(), 1e-3);
}

// encode_frames on three frames with rigs of their own equals encode() on each, in double.
TEST_F(TrainingHistory, EncodeFramesEqualsEncodingEachFrame) {
  OccupancyNetwork net(testing::tiny_model(FusionKind::CostVolume), testing::tiny_grid());
  net->to(torch::kFloat64);
  net->eval();
  torch::NoGradGuard no_grad;
  const auto feats = net->image_features(images.reshape({15, 3, 96, 160}).to(torch::kFloat64));
  const auto e2i = torch::stack({ego2img[0], shifted_rig(ego2img[1], 1.2, 0.4), shifted_rig(ego2img[2], -0.7, -0.9)});
  const auto all = net->encode_frames(feats, e2i, 96, 160);
  ASSERT_EQ(all.sizes(), (std::vector<int64_t>{3, net->num_queries(), 64}));
  for (int64_t i = 0; i < 3; ++i) {
    std::vector<torch::Tensor> f;
    for (const auto& l : feats) f.push_back(l.narrow(0, 5 * i, 5));
    EXPECT_TRUE(torch::allclose(all[i], net->encode(f, e2i[i], 96, 160), 1e-10, 1e-10)) << "frame " << i;
  }
}

// encode_frames refuses temporal self-attention, whose frames form a chain.
TEST(OccupancyNetwork, EncodeFramesRefusesTemporalSelfAttention) {
  OccupancyNetwork net(testing::tiny_model(FusionKind::TemporalSelfAttention), testing::tiny_grid());
  torch::NoGradGuard no_grad;
  const auto feats = net->image_features(torch::rand({10, 3, 96, 160}));
  const auto e2i = testing::waymo_rig_ego2img(160, 96).unsqueeze(0).repeat({2, 1, 1, 1});
  try {
    net->encode_frames(feats, e2i, 96, 160);
    ADD_FAILURE() << "encode_frames accepted a temporal self-attention network";
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("temporal self-attention chains the frames"), std::string::npos) << e.what();
  }
}

// The oracle history's layout, worked by hand: a voxel (x 3, y 2, z 1) of class 10 with C = 64 / 8 = 8 channels per
// voxel sets channel 0 (occupied) and channel 1 + 10 mod 7 = 4 at e = c · Z + z of cell q = y · X + x; a free
// voxel sets nothing.
TEST(OracleHistory, LabelsAsABevInTheCostVolumeLayout) {
  auto labels = torch::full({50, 50, 8}, 15, torch::kUInt8);
  labels[3][2][1] = 10;
  labels[7][0][5] = 1;
  const auto bev = oracle_history_bev(labels, 64, 15);
  ASSERT_EQ(bev.sizes(), (std::vector<int64_t>{2500, 64}));
  EXPECT_EQ(bev.sum().item<float>(), 4.0f);
  const int64_t q = 2 * 50 + 3;
  EXPECT_EQ(bev[q][0 * 8 + 1].item<float>(), 1.0f);
  EXPECT_EQ(bev[q][4 * 8 + 1].item<float>(), 1.0f);
  EXPECT_EQ(bev[0 * 50 + 7][0 * 8 + 5].item<float>(), 1.0f);
  EXPECT_EQ(bev[0 * 50 + 7][2 * 8 + 5].item<float>(), 1.0f);  // class 1: channel 1 + 1
  // The cost volume reads it back as the labels' occupancy: bev_to_volume's channel 0 is the occupied mask.
  const auto volume = bev_to_volume(bev.unsqueeze(0), 8, 8, 50, 50)[0];
  EXPECT_TRUE(torch::equal(volume[0].permute({2, 1, 0}) > 0.5, labels != 15));
}

// Training with the oracle history: the history BEVs are the queue's labels as BEVs (no backbone pass), the scene
// rule as for the real history.
TEST_F(TrainingHistory, OracleLabelsReplaceTheHistoryBevs) {
  auto model = testing::tiny_model(FusionKind::CostVolume);
  model.fusion.history_source = HistorySource::OracleLabels;
  OccupancyNetwork net(model, testing::tiny_grid());
  net->train();
  const auto labels = torch::randint(0, 16, {3, 50, 50, 8}).to(torch::kUInt8);
  const auto sel = training_history(*net, images, ego2img, ego2global, torch::tensor({false, false, true}), 96, 160,
                                    labels);
  ASSERT_EQ(sel.size(), 1);
  EXPECT_TRUE(torch::equal(sel.bevs[0], oracle_history_bev(labels[1], 64, 15)));
  EXPECT_THROW(training_history(*net, images, ego2img, ego2global, torch::tensor({false, true, true}), 96, 160), c10::Error);
}

}  // namespace
}  // namespace cvtocc
