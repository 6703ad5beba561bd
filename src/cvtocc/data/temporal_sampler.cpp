#include "cvtocc/data/temporal_sampler.h"

#include <algorithm>

#include "cvtocc/core/error.h"

namespace cvtocc {

const std::vector<std::pair<const char*, QueuePolicy>>& queue_policy_names() {
  static const std::vector<std::pair<const char*, QueuePolicy>> names = {
      {"normal", QueuePolicy::Normal},
      {"large_interval", QueuePolicy::LargeInterval},
      {"random_interval", QueuePolicy::RandomInterval},
      {"streaming", QueuePolicy::Streaming}};
  return names;
}

void TemporalConfig::visit(ConfigVisitor& v) {
  field(v, "queue_length", queue_length, "training window in frames, current included (31 temporal Waymo, 7 nuScenes, 1 single frame)");
  enum_field(v, "policy", policy, queue_policy_names(), "how a training queue is drawn from the window");
  field(v, "interval", interval, "fixed interval of the interval policies, in frames (5 = 0.5 s at 10 Hz)");
  field(v, "sampled_frames", sampled_frames, "frames kept by the interval policies (sampled_queue_length)");
  field(v, "test_offsets", test_offsets,
        "test-time history offsets in frames, incl. 0 = the current frame (sample_num: [30, 25, ..., 5, 0])");
  field(v, "zero_bev_when_empty", zero_bev_when_empty,
        "test time without usable history: fuse one zero BEV with the current pose (official: every config but "
        "BEVFormer-TSA on Waymo; false: run without a previous BEV, as that one does)");
  v.check(queue_length >= 1, "queue_length", "must be at least 1");
  v.check(interval >= 1, "interval", "must be at least 1");
  v.check(sampled_frames >= 1, "sampled_frames", "must be at least 1");
  v.check(policy == QueuePolicy::Normal || policy == QueuePolicy::Streaming || sampled_frames <= queue_length,
          "sampled_frames",
          "cannot exceed queue_length");
  bool has_zero = false;
  for (int64_t o : test_offsets) {
    v.check(o >= 0, "test_offsets", "must be non-negative");
    has_zero |= o == 0;
  }
  v.check(has_zero, "test_offsets", "must include 0 (the current frame)");
  field(v, "streams", streams,
        "policy streaming: independent streams of scenes, each its own history, taken in turn (one frame each per "
        "step with train.samples_per_step x ranks = streams; the authors: one per GPU, 8)");
  v.check(streams >= 1 && streams <= 4096, "streams", "must be in [1, 4096]");
  v.check(streams == 1 || policy == QueuePolicy::Streaming, "streams", "needs policy streaming");
}

SplitIndex::SplitIndex(const Manifest& manifest, const std::string& split) {
  scenes_ = manifest.scenes_of(split);
  for (size_t s = 0; s < scenes_.size(); ++s) {
    starts_.push_back(static_cast<int64_t>(entries_.size()));
    for (size_t f = 0; f < scenes_[s]->frames.size(); ++f) {
      entries_.push_back({static_cast<int64_t>(s), static_cast<int64_t>(f)});
    }
  }
}

std::vector<QueueElement> training_queue(const SplitIndex& index, int64_t idx, const TemporalConfig& cfg, Rng& rng) {
  CVTOCC_INTERNAL_CHECK(idx >= 0 && idx < index.size());
  if (cfg.policy == QueuePolicy::Streaming) return {{idx, false}};  // the history is the network's state
  const int64_t q = cfg.queue_length;
  std::vector<int64_t> window;
  for (int64_t i = idx - q; i < idx; ++i) window.push_back(i);
  rng.shuffle(window);
  if (!window.empty()) window.erase(window.begin());
  std::sort(window.begin(), window.end());
  window.push_back(idx);  // L: q entries, current last
  std::vector<int64_t> chosen;
  if (cfg.policy == QueuePolicy::Normal) {
    chosen = window;
  } else {
    int64_t r = cfg.interval;
    if (cfg.policy == QueuePolicy::RandomInterval) {
      // slow = randint(0, interval - 1); r = choice([interval, slow])
      const int64_t slow = rng.uniform_int(0, cfg.interval - 1);
      r = rng.below(2) == 0 ? cfg.interval : slow;
    }
    const int64_t last = static_cast<int64_t>(window.size()) - 1;
    std::vector<int64_t> positions;
    for (int64_t i = 0; i < cfg.sampled_frames; ++i) positions.push_back(std::max<int64_t>(last - r * i, 0));
    std::sort(positions.begin(), positions.end());
    for (int64_t p : positions) chosen.push_back(window[static_cast<size_t>(p)]);
  }
  std::vector<QueueElement> out;
  int64_t prev_scene = -1;
  for (int64_t i : chosen) {
    const int64_t g = std::max<int64_t>(i, 0);
    const int64_t scene = index.scene_ordinal(g);
    out.push_back({g, !out.empty() && scene == prev_scene});
    prev_scene = scene;
  }
  return out;
}

std::vector<int64_t> streaming_order(const SplitIndex& index, Rng& rng, int64_t streams) {
  CVTOCC_INTERNAL_CHECK(streams >= 1, "streaming_order: ", streams, " streams");
  std::vector<int64_t> scenes(static_cast<size_t>(index.num_scenes()));
  for (size_t s = 0; s < scenes.size(); ++s) scenes[s] = static_cast<int64_t>(s);
  rng.shuffle(scenes);
  const auto S = static_cast<int64_t>(scenes.size());
  const int64_t total = index.size(), K = streams;
  // Stream j's frames, as many as its turns need: ceil((total − j) / K).
  std::vector<std::vector<int64_t>> frames(static_cast<size_t>(K));
  for (int64_t j = 0; j < K && S > 0; ++j) {
    const int64_t turns = (total - j + K - 1) / K;
    auto& mine = frames[static_cast<size_t>(j)];
    for (int64_t m = 0; static_cast<int64_t>(mine.size()) < turns; ++m) {
      const int64_t s = scenes[static_cast<size_t>((j + m * K) % S)];
      const int64_t first = index.scene_start(s);
      const int64_t n = static_cast<int64_t>(index.scenes()[static_cast<size_t>(s)]->frames.size());
      for (int64_t f = 0; f < n && static_cast<int64_t>(mine.size()) < turns; ++f) mine.push_back(first + f);
    }
  }
  std::vector<int64_t> order;
  order.reserve(static_cast<size_t>(total));
  for (int64_t p = 0; p < total; ++p) order.push_back(frames[static_cast<size_t>(p % K)][static_cast<size_t>(p / K)]);
  return order;
}

std::vector<int64_t> test_history(const SplitIndex& index, int64_t idx, const TemporalConfig& cfg) {
  const int64_t pos = index.position(idx);
  std::vector<int64_t> offsets;
  for (int64_t s : cfg.test_offsets) {
    if (s > 0 && s <= pos && s <= cfg.queue_length - 1) offsets.push_back(s);
  }
  std::sort(offsets.rbegin(), offsets.rend());  // largest offset = oldest first
  offsets.erase(std::unique(offsets.begin(), offsets.end()), offsets.end());
  std::vector<int64_t> out;
  for (int64_t s : offsets) out.push_back(idx - s);
  return out;
}

}  // namespace cvtocc
