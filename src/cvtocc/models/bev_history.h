// The BEV history: which previous BEVs the temporal fusion sees, in training and in streaming (spec §2.2, §2.3).
//
// Training (`training_history`): the history frames of a queue go through backbone and FPN without gradient
// while the model is in train mode, then through the encoder in eval mode, oldest to newest; a frame that starts
// a new scene discards the BEVs before it, and a current frame whose queue holds no frame of its own scene gets
// no history (the fusion is bypassed). Only the current frame is trained through the temporal path.
//
// Streaming (`BevHistory`): a cache of pre-fusion BEVs of the previous frames of one stream, at most
// max(test_offsets) of them (= queue_length − 1 in every official config: 30 on Waymo, 6 on nuScenes). The
// fusion sees the frames t − s for the offsets s > 0 that exist, oldest first; with none it sees one zero BEV
// posed like the current frame (`zero_bev_when_empty`, official for every config but Waymo TSA) or nothing.
// A new scene clears the cache. Memory: max(offsets) · Q · E · 4 bytes (paper Waymo: 30 · 40000 · 256 · 4 B
// = 1.2 GB, as in the official code); `bytes()` reports it.
//
// Not reproduced: on nuScenes the official code also writes the zero BEV into its store (spec §9.3); for the
// fusion operators here that gives the same outputs (a zero slot samples to zeros like the front padding).
#pragma once

#include <deque>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <torch/types.h>

#include "cvtocc/models/occupancy_model.h"
#include "cvtocc/models/occupancy_network.h"

namespace cvtocc {

/// The oracle history (model.fusion.history_source=oracle_labels): a frame's labels semantics uint8 [X, Y, Z]
/// as a BEV (X·Y, E) in the cost volume's layout (e = c·Z + z, q = y·X + x; cost_volume.h), C = E / Z channels
/// per voxel: channel 0 is 1 where the voxel is occupied (any class but free_label), channel 1 + j is 1 where its
/// class k has k mod (C − 1) = j; 0 elsewhere.
torch::Tensor oracle_history_bev(const torch::Tensor& semantics, int64_t embed_dims, int64_t free_label);

/// What the network's forward takes as history: bevs (L, Q, E) (undefined when L = 0) and the poses of the
/// L history frames followed by the current frame, (L + 1, 4, 4) float64.
struct HistorySelection {
  torch::Tensor bevs;
  torch::Tensor ego2global;
  int64_t size() const { return bevs.defined() ? bevs.size(0) : 0; }
};

/// Training history of one queue (spec §2.2). images (T, N, 3, H, W), ego2img (T, N, 4, 4), ego2global (T, 4, 4),
/// prev_bev_exists (T) bool; the last frame is the current one. Restores the network's train/eval mode.
/// With history_source oracle_labels the history frames' BEVs are oracle_history_bev of queue_labels (T, X, Y, Z)
/// (no backbone pass), free being the last class (num_classes − 1, as in Occ3D-Waymo and -nuScenes).
/// On the network's fast paths, without temporal self-attention, the kept frames are encoded in batches
/// (OccupancyNetwork::encode_frames) of at most max_batched_queries queries in all, at least one frame each: the
/// attention's per-row tensors grow with the batch (the tiny and experiment grids' 50 x 50 BEVs take up to 26
/// frames a batch; a paper-scale 200 x 200 BEV is a batch of its own).
HistorySelection training_history(OccupancyNetworkImpl& net, const torch::Tensor& images, const torch::Tensor& ego2img,
                                  const torch::Tensor& ego2global, const torch::Tensor& prev_bev_exists,
                                  int64_t image_h, int64_t image_w, const torch::Tensor& queue_labels = {},
                                  int64_t max_batched_queries = int64_t{1} << 16);

/// test_offsets (0, the current frame, is ignored) and zero_bev_when_empty (see the file comment).
using BevHistoryOptions = StreamOptions;

class BevHistory {
 public:
  explicit BevHistory(BevHistoryOptions opts);

  /// Clears the cache (a new stream).
  void reset();
  /// Call before each frame: clears the cache when `scene` differs from the previous frame's. Returns true if
  /// the frame starts a new scene.
  bool begin_frame(const std::string& scene);
  /// The history for a frame posed at ego2global (4, 4) float64; bev_shape (Q, E) sizes the zero BEV.
  HistorySelection select(const torch::Tensor& ego2global, const std::vector<int64_t>& bev_shape,
                          const torch::TensorOptions& bev_options) const;
  /// Stores the current frame's pre-fusion BEV (Q, E) and pose; drops the oldest beyond capacity().
  void push(const torch::Tensor& bev, const torch::Tensor& ego2global);

  int64_t size() const { return static_cast<int64_t>(entries_.size()); }
  int64_t capacity() const { return capacity_; }
  /// Bytes held by the cached BEVs and poses now, and the most ever held.
  int64_t bytes() const;
  int64_t peak_bytes() const { return peak_bytes_; }

 private:
  struct Entry {
    torch::Tensor bev, ego2global;
  };
  BevHistoryOptions opts_;
  std::vector<int64_t> offsets_;  ///< the offsets > 0, largest (oldest) first
  int64_t capacity_ = 0;
  std::deque<Entry> entries_;     ///< oldest first; entries_[size − k] is frame t − k
  std::string scene_;
  bool started_ = false;
  int64_t peak_bytes_ = 0;
};

/// The BEVFormer family's stream state (OccupancyNetwork::new_stream): its BEV history.
class BevHistoryStream : public StreamState {
 public:
  explicit BevHistoryStream(BevHistoryOptions opts) : history(std::move(opts)) {}
  bool empty() const override { return history.size() == 0; }
  void clear() override { history.reset(); }
  int64_t bytes() const override { return history.bytes(); }
  std::unique_ptr<StreamState> clone() const override { return std::make_unique<BevHistoryStream>(*this); }
  BevHistory history;
};

}  // namespace cvtocc
