#include "cvtocc/data/temporal_sampler.h"

#include <set>

#include <gtest/gtest.h>

#include "cvtocc/core/config_yaml.h"

namespace cvtocc {
namespace {

/// A manifest of `scenes` scenes with `frames` frames each (no files: the sampler needs only the structure).
Manifest structure(int scenes, int frames) {
  Manifest m;
  for (int s = 0; s < scenes; ++s) {
    Scene sc;
    sc.name = "s" + std::to_string(s);
    sc.split = "train";
    for (int f = 0; f < frames; ++f) {
      Frame fr;
      fr.index = f;
      sc.frames.push_back(fr);
    }
    m.scenes.push_back(sc);
  }
  return m;
}

TemporalConfig waymo(QueuePolicy p) {
  TemporalConfig c;
  c.queue_length = 31;
  c.policy = p;
  c.interval = 5;
  c.sampled_frames = 7;
  return c;
}

TEST(TemporalSampler, LargeIntervalJitterMatchesTheSpec) {
  const Manifest m = structure(1, 300);
  const SplitIndex index(m, "train");
  const auto cfg = waymo(QueuePolicy::LargeInterval);
  Rng rng(5);
  const int n = 20000;
  const int64_t idx = 150;
  std::vector<int> shifted(7, 0);
  for (int draw = 0; draw < n; ++draw) {
    const auto q = training_queue(index, idx, cfg, rng);
    ASSERT_EQ(q.size(), 7u);
    EXPECT_EQ(q.back().index, idx);
    bool newer_shifted = false;
    for (int k = 1; k <= 6; ++k) {  // slot 6 - k holds the target idx - 5k
      const int64_t off = idx - q[6 - k].index;
      ASSERT_TRUE(off == 5 * k || off == 5 * k + 1) << off;
      const bool s = off == 5 * k + 1;
      // Shifts are correlated: every slot older than a shifted one is shifted too (spec §9.2).
      if (newer_shifted) { EXPECT_TRUE(s); }
      newer_shifted = s;
      shifted[k] += s;
    }
  }
  for (int k = 1; k <= 6; ++k) {
    // P(shift at offset s = 5k) = s / 31.
    EXPECT_NEAR(shifted[k] / static_cast<double>(n), 5.0 * k / 31.0, 0.015) << k;
  }
}

TEST(TemporalSampler, RandomIntervalDistribution) {
  const Manifest m = structure(1, 300);
  const SplitIndex index(m, "train");
  const auto cfg = waymo(QueuePolicy::RandomInterval);
  Rng rng(9);
  const int n = 20000;
  const int64_t idx = 200;
  int all_current = 0, interval5 = 0;
  for (int draw = 0; draw < n; ++draw) {
    const auto q = training_queue(index, idx, cfg, rng);
    ASSERT_EQ(q.size(), 7u);
    bool all = true;
    for (const auto& e : q) all &= e.index == idx;
    all_current += all;
    interval5 += idx - q.front().index >= 30;  // only r = 5 reaches back 30 frames
    for (size_t i = 1; i < q.size(); ++i) EXPECT_LE(q[i - 1].index, q[i].index);
  }
  EXPECT_NEAR(all_current / static_cast<double>(n), 0.1, 0.01);  // r = 0: seven copies of the current frame
  EXPECT_NEAR(interval5 / static_cast<double>(n), 0.5, 0.015);
}

TEST(TemporalSampler, NormalWindowDropsOneFrame) {
  const Manifest m = structure(1, 50);
  const SplitIndex index(m, "train");
  TemporalConfig cfg;
  cfg.queue_length = 7;
  Rng rng(1);
  int oldest_dropped = 0;
  const int n = 14000;
  for (int draw = 0; draw < n; ++draw) {
    const auto q = training_queue(index, 20, cfg, rng);
    ASSERT_EQ(q.size(), 7u);
    EXPECT_EQ(q.back().index, 20);
    oldest_dropped += q.front().index == 14;  // idx − 7 dropped: frames 14..20 with no gap
  }
  EXPECT_NEAR(oldest_dropped / static_cast<double>(n), 1.0 / 7.0, 0.012);
}

TEST(TemporalSampler, SceneBoundariesAndClamping) {
  const Manifest m = structure(3, 6);
  const SplitIndex index(m, "train");
  EXPECT_EQ(index.size(), 18);
  EXPECT_EQ(index.position(7), 1);
  EXPECT_EQ(index.scene(7).name, "s1");
  TemporalConfig cfg;
  cfg.queue_length = 7;
  Rng rng(3);
  for (int draw = 0; draw < 200; ++draw) {
    // Frame 1 of scene 1 (global 7): the queue reaches into scene 0.
    const auto q = training_queue(index, 7, cfg, rng);
    EXPECT_FALSE(q.front().prev_bev_exists);
    for (size_t i = 1; i < q.size(); ++i) {
      EXPECT_EQ(q[i].prev_bev_exists, index.scene_ordinal(q[i].index) == index.scene_ordinal(q[i - 1].index));
    }
    // Frame 2 of the first scene: negative indices clamp to 0.
    const auto c = training_queue(index, 2, cfg, rng);
    for (const auto& e : c) EXPECT_GE(e.index, 0);
    EXPECT_EQ(c.front().index, 0);
    EXPECT_TRUE(c.back().prev_bev_exists);  // all in scene 0
  }
}

TEST(TemporalSampler, StreamingPlaysWholeScenesInAShuffledSceneOrder) {
  // Scenes of different lengths, so that a frame's scene is told by its index.
  Manifest m = structure(5, 4);
  m.scenes[2].frames.resize(7);
  for (size_t f = 0; f < 7; ++f) m.scenes[2].frames[f].index = static_cast<int64_t>(f);
  const SplitIndex index(m, "train");
  TemporalConfig cfg;
  cfg.policy = QueuePolicy::Streaming;
  EXPECT_EQ(cfg.frames_per_sample(), 1);
  std::set<std::vector<int64_t>> scene_orders;
  for (uint64_t seed = 0; seed < 12; ++seed) {
    Rng rng(seed);
    const auto order = streaming_order(index, rng);
    ASSERT_EQ(static_cast<int64_t>(order.size()), index.size());
    EXPECT_EQ(std::set<int64_t>(order.begin(), order.end()).size(), order.size());  // every frame once
    std::vector<int64_t> scenes;
    for (size_t i = 0; i < order.size(); ++i) {
      const int64_t s = index.scene_ordinal(order[i]);
      if (i == 0 || s != index.scene_ordinal(order[i - 1])) {
        scenes.push_back(s);
        EXPECT_EQ(index.position(order[i]), 0) << "a scene starts at its first frame";
      } else {
        EXPECT_EQ(order[i], order[i - 1] + 1) << "frames in order";
      }
    }
    EXPECT_EQ(scenes.size(), 5u) << "each scene played once, whole";
    scene_orders.insert(scenes);
  }
  EXPECT_GT(scene_orders.size(), 6u) << "the scene order is shuffled";
  // A streaming sample is the current frame alone: the history is the network's state.
  Rng rng(1);
  const auto q = training_queue(index, 9, cfg, rng);
  ASSERT_EQ(q.size(), 1u);
  EXPECT_EQ(q[0].index, 9);
}

// K streams (data.temporal.streams) taken in turn: position p is stream p mod K's next frame; each stream plays
// whole scenes in order from their first frame, the streams start at different scenes, and where the scenes
// share one length and divide among the streams every frame of the split comes once. One stream is the plain
// scene-by-scene order.
TEST(TemporalSampler, StreamingDealsTheScenesToStreamsTakenInTurn) {
  const Manifest even = structure(6, 5);
  const SplitIndex index(even, "train");
  for (uint64_t seed = 0; seed < 6; ++seed) {
    for (int64_t K : {2, 3, 4}) {
      Rng rng(seed);
      const auto order = streaming_order(index, rng, K);
      ASSERT_EQ(static_cast<int64_t>(order.size()), index.size());
      if (6 % K == 0) {
        EXPECT_EQ(std::set<int64_t>(order.begin(), order.end()).size(), order.size()) << "every frame once, K " << K;
      }
      std::set<int64_t> first_scenes;
      for (int64_t p = 0; p < static_cast<int64_t>(order.size()); ++p) {
        const int64_t cur = order[static_cast<size_t>(p)];
        if (p < K) {
          EXPECT_EQ(index.position(cur), 0) << "a stream starts at a scene's first frame";
          first_scenes.insert(index.scene_ordinal(cur));
          continue;
        }
        const int64_t prev = order[static_cast<size_t>(p - K)];  // the same stream's previous frame
        if (index.scene_ordinal(cur) == index.scene_ordinal(prev)) {
          EXPECT_EQ(cur, prev + 1) << "frames in order within a stream";
        } else {
          EXPECT_EQ(index.position(cur), 0) << "the next scene from its first frame";
          EXPECT_EQ(index.position(prev), 4) << "after the whole of the last";
        }
      }
      EXPECT_EQ(static_cast<int64_t>(first_scenes.size()), K) << "the streams start at different scenes";
    }
    // One stream: the plain order, as before the streams.
    Rng a(seed), b(seed);
    EXPECT_EQ(streaming_order(index, a, 1), streaming_order(index, b));
  }
  // Scenes of other lengths: a stream whose scenes run out goes on with the order's scenes again, so that every
  // stream has a frame at each of its turns.
  Manifest uneven = structure(3, 4);
  uneven.scenes[0].frames.resize(9);
  for (size_t f = 0; f < 9; ++f) uneven.scenes[0].frames[f].index = static_cast<int64_t>(f);
  const SplitIndex u(uneven, "train");
  Rng rng(3);
  const auto order = streaming_order(u, rng, 2);
  EXPECT_EQ(static_cast<int64_t>(order.size()), u.size());
  EXPECT_THROW(load_config<TemporalConfig>("", {"streams=2"}), std::exception);  // streams need streaming
  EXPECT_EQ(load_config<TemporalConfig>("", {"streams=2", "policy=streaming"}).streams, 2);
  EXPECT_THROW(load_config<TemporalConfig>("", {"streams=0", "policy=streaming"}), std::exception);
}

TEST(TemporalSampler, TestHistoryOffsets) {
  const Manifest m = structure(2, 60);
  const SplitIndex index(m, "train");
  TemporalConfig cfg = waymo(QueuePolicy::RandomInterval);
  cfg.test_offsets = {30, 25, 20, 15, 10, 5, 0};
  EXPECT_TRUE(test_history(index, 3, cfg).empty());
  EXPECT_EQ(test_history(index, 12, cfg), (std::vector<int64_t>{2, 7}));
  EXPECT_EQ(test_history(index, 45, cfg), (std::vector<int64_t>{15, 20, 25, 30, 35, 40}));
  // Scene 1 starts at 60: frame 64 has no history from scene 0.
  EXPECT_TRUE(test_history(index, 64, cfg).empty());
  EXPECT_EQ(test_history(index, 65, cfg), (std::vector<int64_t>{60}));
  TemporalConfig single;  // queue_length 1: never any history
  single.test_offsets = {0};
  EXPECT_TRUE(test_history(index, 45, single).empty());
}

}  // namespace
}  // namespace cvtocc
