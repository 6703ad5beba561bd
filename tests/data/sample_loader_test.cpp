#include "cvtocc/data/sample_loader.h"

#include <gtest/gtest.h>

#include "cvtocc/core/error.h"
#include "cvtocc/data/dataset_stats.h"
#include "fixture_dataset.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

DataConfig temporal_config() {
  DataConfig cfg;
  cfg.temporal.queue_length = 5;
  cfg.temporal.policy = QueuePolicy::LargeInterval;
  cfg.temporal.interval = 2;
  cfg.temporal.sampled_frames = 3;
  cfg.temporal.test_offsets = {4, 2, 0};
  cfg.loader.workers = 2;
  cfg.loader.prefetch = 3;
  return cfg;
}

TEST(SampleLoader, WaymoStyleTrainingSamples) {
  const auto dir = test::temp_dir();
  auto m = std::make_shared<const Manifest>(test::write_fixture_dataset(dir, LabelFormat::Occ3dWaymo));
  const SampleLoader loader(m, "train", temporal_config(), SampleMode::Train, 7);
  EXPECT_EQ(loader.size(), 12);
  const Sample s = loader.load(9);  // frame 3 of scene 1
  EXPECT_EQ(s.T(), 3);
  // Two cameras, the 48-row one padded to 64 rows, then x0.5 and /32: 32 x 64.
  EXPECT_EQ(s.images.sizes(), (std::vector<int64_t>{3, 2, 3, 32, 64}));
  EXPECT_EQ(s.ego2img.sizes(), (std::vector<int64_t>{3, 2, 4, 4}));
  EXPECT_EQ(s.ego2global.sizes(), (std::vector<int64_t>{3, 4, 4}));
  EXPECT_EQ(s.image_height, 32);
  EXPECT_EQ(s.image_width, 64);
  EXPECT_EQ(s.indices.back(), 9);
  EXPECT_EQ(s.scenes.back(), "scene1");
  EXPECT_EQ(s.frame_indices.back(), 3);
  EXPECT_EQ(s.semantics.sizes(), (std::vector<int64_t>{20, 20, 4}));
  EXPECT_EQ(s.semantics.scalar_type(), torch::kUInt8);
  // infov (x >= 5) & camera (x >= 10): 10 x 20 x 4 voxels.
  EXPECT_EQ(s.valid.sum().item<int64_t>(), 800);
  EXPECT_EQ(s.semantics[13][8][1].item<int>(), 1);   // the vehicle block
  EXPECT_EQ(s.semantics[0][0][0].item<int>(), 13);   // road
  EXPECT_EQ(s.semantics[0][0][3].item<int>(), 15);   // free
  EXPECT_FALSE(s.prev_bev_exists[0].item<bool>());
  // The sample is deterministic for (index, draw).
  const Sample again = loader.load(9);
  EXPECT_EQ(again.indices, s.indices);
  EXPECT_TRUE(torch::equal(again.images, s.images));
}

TEST(SampleLoader, PrefetchedEpochEqualsSynchronousLoads) {
  const auto dir = test::temp_dir();
  auto m = std::make_shared<const Manifest>(test::write_fixture_dataset(dir, LabelFormat::Occ3dWaymo, 4));
  const SampleLoader loader(m, "train", temporal_config(), SampleMode::Train, 3);
  const auto order = loader.epoch_order(1);
  ASSERT_EQ(order.size(), 8u);
  EXPECT_NE(order, loader.epoch_order(2));  // reshuffled per epoch
  auto epoch = loader.epoch(1, 2);  // resume at position 2
  EXPECT_EQ(epoch.size(), 6);
  for (size_t pos = 2; pos < order.size(); ++pos) {
    auto s = epoch.next();
    ASSERT_TRUE(s.has_value());
    const Sample ref = loader.load(order[pos], 1);
    EXPECT_EQ(s->indices, ref.indices) << pos;
    EXPECT_TRUE(torch::equal(s->images, ref.images));
  }
  EXPECT_FALSE(epoch.next().has_value());
}

TEST(SampleLoader, NuscenesStyleTestSamples) {
  const auto dir = test::temp_dir();
  auto m = std::make_shared<const Manifest>(test::write_fixture_dataset(dir, LabelFormat::Occ3dNuscenes));
  DataConfig cfg = temporal_config();
  cfg.images.scale = 1.0;
  cfg.images.normalize = true;
  const SampleLoader loader(m, "val", cfg, SampleMode::Test, 0);
  EXPECT_EQ(loader.size(), 6);
  EXPECT_EQ(loader.epoch_order(0), (std::vector<int64_t>{0, 1, 2, 3, 4, 5}));
  const Sample first = loader.load(0);
  EXPECT_TRUE(first.scene_start);
  EXPECT_TRUE(first.test_history.empty());
  EXPECT_EQ(first.images.sizes(), (std::vector<int64_t>{1, 2, 3, 64, 96}));
  const Sample s = loader.load(4);
  EXPECT_FALSE(s.scene_start);
  EXPECT_EQ(s.test_history, (std::vector<int64_t>{0, 2}));
  EXPECT_EQ(s.valid.sum().item<int64_t>(), 10 * 20 * 4);  // mask_camera only
  EXPECT_EQ(s.semantics[0][0][0].item<int>(), 11);  // driveable_surface
}

TEST(SampleLoader, BadDatasetsFailWithTheFileName) {
  const auto dir = test::temp_dir();
  auto m = std::make_shared<const Manifest>(test::write_fixture_dataset(dir, LabelFormat::Occ3dWaymo, 2));
  std::filesystem::remove(dir / "images/scene0/1_1.png");
  const SampleLoader loader(m, "train", DataConfig{}, SampleMode::Train, 0);
  const std::string msg = test::error_message([&] { loader.load(1); });
  EXPECT_NE(msg.find("scene scene0 frame 1: "), std::string::npos) << msg;
  EXPECT_NE(msg.find("1_1.png: image file not found"), std::string::npos) << msg;
  EXPECT_THROW(SampleLoader(m, "test", DataConfig{}, SampleMode::Test, 0), Error);
  // --check lists the problem.
  const auto problems = check_dataset_files(*m, "", MaskPolicy{});
  ASSERT_EQ(problems.size(), 1u);
  EXPECT_NE(problems[0].find("1_1.png: image file not found"), std::string::npos);
}

TEST(DatasetStats, CountsScenesClassesAndSpeed) {
  const auto dir = test::temp_dir();
  const Manifest m = test::write_fixture_dataset(dir, LabelFormat::Occ3dWaymo, 5);
  const auto s = compute_dataset_stats(m, "", MaskPolicy{}, true);
  EXPECT_EQ(s.splits.at("train"), (std::pair<int64_t, int64_t>{2, 10}));
  EXPECT_EQ(s.splits.at("val"), (std::pair<int64_t, int64_t>{1, 5}));
  EXPECT_EQ(s.labelled_frames, 15);
  EXPECT_EQ(s.valid, 15 * 800);
  EXPECT_EQ(s.class_counts[13], 15 * 10 * 20);    // road layer inside the valid half
  EXPECT_EQ(s.class_counts[1], 15 * 3 * 2 * 2);   // the vehicle block
  EXPECT_EQ(s.image_sizes.at("SIDE_LEFT").at("96x48"), 15);
  // Ego moves (1.5, 0.2) per frame: net displacement 4 * |(1.5, 0.2)| over 5 frames.
  EXPECT_NEAR(scene_speed(m.scenes[0]), 4 * std::hypot(1.5, 0.2) / 5, 1e-12);
  EXPECT_NEAR(s.step_mean, std::hypot(1.5, 0.2), 1e-12);
  EXPECT_EQ(s.fast_scenes, 3);
  const std::string text = format_dataset_stats(m, s, MaskPolicy{});
  EXPECT_NE(text.find("split train: 2 scenes, 10 frames"), std::string::npos) << text;
  EXPECT_NE(text.find("ROAD"), std::string::npos);
  EXPECT_TRUE(check_dataset_files(m, "", MaskPolicy{}).empty());
}

}  // namespace
}  // namespace cvtocc
