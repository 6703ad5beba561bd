// Which frames make up a sample (spec §2). Frames of a split are numbered globally, scene by scene and frame
// by frame (the official dataset's list order). Training draws a queue of frames ending at the current one;
// testing walks each scene in order and uses the history offsets of the config.
#pragma once

#include <cstdint>
#include <vector>

#include "cvtocc/core/config.h"
#include "cvtocc/core/random.h"
#include "cvtocc/data/manifest.h"

namespace cvtocc {

/// Training queue policies (spec §2.1, §9.2).
enum class QueuePolicy {
  Normal,          ///< every frame of the drop-one window (single-frame configs, nuScenes)
  LargeInterval,   ///< positions max(q - 1 - interval·i, 0): BEVFormer, WarpConcat
  RandomInterval,  ///< interval r = choice([interval, U{0..interval-1}]) per sample: CVT-Occ
  Streaming,       ///< the current frame alone, whole scenes played in order (SOLOFusion; streaming_order)
};
const std::vector<std::pair<const char*, QueuePolicy>>& queue_policy_names();

struct TemporalConfig {
  int64_t queue_length = 1;
  QueuePolicy policy = QueuePolicy::Normal;
  int64_t interval = 5;
  int64_t sampled_frames = 7;
  std::vector<int64_t> test_offsets{0};
  bool zero_bev_when_empty = true;
  /// Streaming: independent streams of scenes, each with its own history, taken in turn (streaming_order); the
  /// authors train one per GPU, 8 at once. 1: one stream through every scene.
  int64_t streams = 1;

  void visit(ConfigVisitor& v);
  /// The number of frames a training sample holds.
  int64_t frames_per_sample() const {
    return policy == QueuePolicy::Streaming ? 1 : policy == QueuePolicy::Normal ? queue_length : sampled_frames;
  }
};

/// Global frame numbering over the scenes of one split.
class SplitIndex {
 public:
  SplitIndex(const Manifest& manifest, const std::string& split);
  int64_t size() const { return static_cast<int64_t>(entries_.size()); }
  const Scene& scene(int64_t idx) const { return *scenes_[entries_.at(idx).scene]; }
  int64_t scene_ordinal(int64_t idx) const { return entries_.at(idx).scene; }
  /// Position of the frame inside its scene (0 = first frame).
  int64_t position(int64_t idx) const { return entries_.at(idx).position; }
  const Frame& frame(int64_t idx) const { return scene(idx).frames[entries_.at(idx).position]; }
  int64_t num_scenes() const { return static_cast<int64_t>(scenes_.size()); }
  /// Global index of the first frame of scene ordinal s.
  int64_t scene_start(int64_t s) const { return starts_.at(s); }
  const std::vector<const Scene*>& scenes() const { return scenes_; }

 private:
  struct Entry {
    int64_t scene;
    int64_t position;
  };
  std::vector<const Scene*> scenes_;
  std::vector<int64_t> starts_;
  std::vector<Entry> entries_;
};

struct QueueElement {
  int64_t index = 0;             ///< global frame index
  bool prev_bev_exists = false;  ///< false where the scene differs from the previous element's (and for the first)
};

/// The official training queue for current frame `idx` (spec §2.1): shuffle range(idx − q, idx), drop the
/// first, sort, append idx, apply the policy, clamp at 0, then mark scene changes. Oldest first, current last.
std::vector<QueueElement> training_queue(const SplitIndex& index, int64_t idx, const TemporalConfig& cfg, Rng& rng);

/// The streaming sampler's epoch (SOLOFusion, spec §3.12): the scenes in an order shuffled by `rng` and dealt to
/// `streams` streams (stream j plays the scenes j, j + K, j + 2K, ... of the order, each scene's frames in order,
/// and when its scenes run out, the order's scenes again from j + mK mod S, so that no stream runs dry), taken in
/// turn: position p of the epoch is frame p / K of stream p mod K. The epoch is as long as the split; where the
/// scenes share one length and K divides their number, it holds every frame once. One stream: the scenes one
/// after another. Global frame indices.
std::vector<int64_t> streaming_order(const SplitIndex& index, Rng& rng, int64_t streams = 1);

/// Test time (spec §2.3): the global indices of the history frames t − s for the offsets s > 0 that stay inside
/// the current scene (s ≤ position), oldest first.
std::vector<int64_t> test_history(const SplitIndex& index, int64_t idx, const TemporalConfig& cfg);

}  // namespace cvtocc
