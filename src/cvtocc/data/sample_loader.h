// Samples: what one training or test step consumes, assembled from the manifest on worker threads.
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <torch/types.h>

#include "cvtocc/core/config.h"
#include "cvtocc/core/prefetch.h"
#include "cvtocc/data/image_pipeline.h"
#include "cvtocc/data/manifest.h"
#include "cvtocc/data/occ_labels.h"
#include "cvtocc/data/temporal_sampler.h"

namespace cvtocc {

struct LoaderConfig {
  int64_t workers = 2;
  int64_t prefetch = 4;
  void visit(ConfigVisitor& v);
};

/// Everything the data layer contributes to an experiment config.
struct DataConfig {
  ImagePipelineConfig images;
  MaskPolicy masks;
  TemporalConfig temporal;
  LoaderConfig loader;
  void visit(ConfigVisitor& v);
};

enum class SampleMode {
  Train,  ///< a temporal queue drawn by the training policy; T = its length
  Test,   ///< the current frame only (T = 1); history comes from the streaming BEV cache
};

struct Sample {
  torch::Tensor images;           ///< (T, N_cam, 3, H, W) float32, BGR, oldest first, current last
  torch::Tensor ego2img;          ///< (T, N_cam, 4, 4) float64 (resize included)
  torch::Tensor ego2global;       ///< (T, 4, 4) float64
  torch::Tensor prev_bev_exists;  ///< (T) bool (spec §2.1); always false for the first element
  std::vector<int64_t> indices;   ///< (T) global frame indices of the split
  std::vector<std::string> scenes;     ///< (T) scene names
  std::vector<int64_t> frame_indices;  ///< (T) frame indices within their scenes
  int64_t image_height = 0;  ///< padded H (projections are normalised by it)
  int64_t image_width = 0;   ///< padded W
  torch::Tensor semantics;   ///< uint8 [X, Y, Z] of the current frame (undefined if it has no label)
  torch::Tensor valid;       ///< bool [X, Y, Z]
  torch::Tensor infov;       ///< bool [X, Y, Z]: inside some camera's field of view (all true for nuScenes)
  /// uint8 (T, X, Y, Z): every queue frame's labels, oldest first (only with set_queue_labels: the oracle history
  /// of model.fusion.history_source=oracle_labels); a frame without a label file is all free
  torch::Tensor queue_semantics;
  std::vector<int64_t> test_history;  ///< Test mode: global indices of the history frames to use (spec §2.3)
  bool scene_start = false;  ///< Test mode: the first frame of its scene (reset the BEV history)
  /// Train mode, streaming: the stream this frame belongs to (its epoch position mod data.temporal.streams;
  /// set by the trainer's sample fetch, rank_epoch_samples).
  int64_t stream = 0;
  int64_t T() const { return images.size(0); }
};

class SampleLoader {
 public:
  SampleLoader(std::shared_ptr<const Manifest> manifest, const std::string& split, DataConfig cfg, SampleMode mode,
               uint64_t seed);

  int64_t size() const { return index_.size(); }
  const SplitIndex& index() const { return index_; }
  const Manifest& manifest() const { return *manifest_; }
  const DataConfig& config() const { return cfg_; }

  /// Also load the labels of every queue frame (Sample::queue_semantics); off by default (they cost a label read
  /// per history frame).
  void set_queue_labels(bool on) { queue_labels_ = on; }

  /// Deterministic: the same (idx, draw) gives the same sample; `draw` seeds the training queue.
  Sample load(int64_t idx, uint64_t draw = 0) const;

  /// The visiting order of an epoch: a seeded permutation (seed + epoch) in training (policy streaming: of the
  /// scenes, their frames in order; streaming_order), 0..n-1 at test.
  std::vector<int64_t> epoch_order(int64_t epoch) const;

  /// Iterates one epoch from `start` (a position in epoch_order, for resuming) with prefetch.
  class Epoch {
   public:
    std::optional<Sample> next() { return prefetch_->next(); }
    int64_t size() const { return size_; }

   private:
    friend class SampleLoader;
    std::unique_ptr<OrderedPrefetcher<Sample>> prefetch_;
    int64_t size_ = 0;
  };
  Epoch epoch(int64_t epoch, int64_t start = 0) const;

 private:
  std::shared_ptr<const Manifest> manifest_;
  SplitIndex index_;
  DataConfig cfg_;
  SampleMode mode_;
  uint64_t seed_;
  bool queue_labels_ = false;
};

}  // namespace cvtocc
