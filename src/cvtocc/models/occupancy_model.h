// The one interface every caller runs a network through (the trainer, the predictor, the benches, inspect-model):
// a stream's state, one frame against that state in inference and in training, the state's bytes, the MACs per
// stage, the fast paths, stage timing and the parameter reset. Two networks implement it, chosen by model.type:
//
//   bevformer   OccupancyNetwork (occupancy_network.h): BEVFormer w/o TSA, BEVFormer, WarpConcat and CVT-Occ by
//               model.fusion.kind. Its stream state is the BEV history (bev_history.h); in training each sample
//               carries its history as a queue of frames, encoded without gradient (training_history).
//   solofusion  SoloFusionNetwork (solofusion_network.h): trained by streaming, its state (SoloFusionHistory)
//               kept per stream of scenes in training as in inference.
//
//   auto net = cvtocc::make_occupancy_model(cfg.model, cfg.grid);
//   auto state = net->new_stream(options);
//   for (const auto& frame : stream) auto out = net->stream_step(frame, *state);   // out.logits (X, Y, Z, C)
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <torch/nn/module.h>
#include <torch/types.h>

#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/models/history_ablation.h"
#include "cvtocc/models/layer_macs.h"
#include "cvtocc/models/model_config.h"
#include "cvtocc/models/network_output.h"

namespace cvtocc {

/// One frame of a stream. The images live on the network's device; poses and camera matrices stay on the host
/// (core/device.h).
struct StreamFrame {
  torch::Tensor images;      ///< (N_cam, 3, H, W) float32
  torch::Tensor ego2img;     ///< (N_cam, 4, 4) float64, the image resize included
  torch::Tensor ego2global;  ///< (4, 4) float64
  int64_t image_h = 0;       ///< padded H
  int64_t image_w = 0;       ///< padded W
  std::string scene;         ///< a frame of another scene starts the stream afresh
  int64_t frame_index = -1;  ///< the frame's index in its scene (-1: not known, as at test time)
  torch::Tensor semantics;   ///< uint8 [X, Y, Z], the frame's labels: the history of an oracle-history model only
};

/// One training sample: its queue of T frames, the last the current one (T = 1 for a network that trains by
/// streaming). Images on the device, poses on the host.
struct TrainingQueue {
  torch::Tensor images;           ///< (T, N_cam, 3, H, W)
  torch::Tensor ego2img;          ///< (T, N_cam, 4, 4) float64
  torch::Tensor ego2global;       ///< (T, 4, 4) float64
  torch::Tensor prev_bev_exists;  ///< (T) bool: whether frame t continues the scene of frame t − 1
  torch::Tensor queue_semantics;  ///< (T, X, Y, Z) uint8: an oracle-history model's history only (else undefined)
  int64_t image_h = 0;
  int64_t image_w = 0;
  std::string scene;              ///< the current frame's scene and index in it (the streams' continuity)
  int64_t frame_index = -1;
};

/// What the history of a stream is made of, where the data config decides it (the BEVFormer family's test
/// offsets); a network whose history is its own config (SOLOFusion) ignores it.
struct StreamOptions {
  std::vector<int64_t> offsets;     ///< data.temporal.test_offsets (0, the current frame, is ignored)
  bool zero_bev_when_empty = true;  ///< data.temporal.zero_bev_when_empty (bev_history.h)
};

/// A stream's state: what its frames so far leave for the next one.
class StreamState {
 public:
  virtual ~StreamState() = default;
  /// Whether no frame is held (a new stream or scene).
  virtual bool empty() const = 0;
  virtual void clear() = 0;
  /// The bytes held now, each storage once.
  virtual int64_t bytes() const = 0;
  /// A copy that shares the tensors (a step on it leaves this state as it is).
  virtual std::unique_ptr<StreamState> clone() const = 0;
};

class OccupancyModelImpl : public torch::nn::Module {
 public:
  /// An empty stream state of this network.
  virtual std::unique_ptr<StreamState> new_stream(const StreamOptions& options) const = 0;
  /// A full state as after a long drive, its contents random, for measuring a frame's cost with a full history
  /// (`bench model`): poses_before (L, 4, 4) float64 are the L earlier frames' poses, oldest first, and ego2img
  /// the cameras of the stereo maps where the network keeps them. L = 0: an empty state.
  virtual std::unique_ptr<StreamState> random_stream(const StreamOptions& options, const torch::Tensor& poses_before,
                                                     const torch::Tensor& ego2img, int64_t image_h,
                                                     int64_t image_w) const = 0;
  /// The frames of history a full stream state holds (what random_stream needs poses for).
  virtual int64_t stream_length(const StreamOptions& options) const = 0;

  /// One frame of a stream in inference (eval mode, no gradient: the caller's): the frame against `state`, which
  /// it then advances (a frame of another scene clears it first). `ablation` replaces the history the frame sees
  /// (history_ablation.h); `shuffled` takes `donor`, a frame of another scene at the same position, whose own
  /// state `donor_state` the network may keep (SOLOFusion streams the donor scene beside this one).
  /// NetworkOutput::history_frames counts the BEVs the fusion saw.
  virtual NetworkOutput stream_step(const StreamFrame& frame, StreamState& state,
                                    HistoryAblation ablation = HistoryAblation::Frames,
                                    const StreamFrame* donor = nullptr, StreamState* donor_state = nullptr) = 0;

  /// Whether training keeps a state per stream of scenes (SOLOFusion) rather than a queue per sample.
  virtual bool trains_by_streaming() const = 0;
  /// One training sample's forward pass in the current mode (train mode, with gradient): the history (the queue's
  /// frames without gradient, or `state`, which it advances: required where trains_by_streaming()), then the
  /// current frame. history_seconds, when given, gets the wall time of the history pass (what `bench train` and
  /// the trainer report apart).
  virtual NetworkOutput train_forward(const TrainingQueue& queue, StreamState* state,
                                      double* history_seconds = nullptr) = 0;

  /// Multiply-accumulates per stage for images of H x W (backbone and neck summed over cameras), in forward order.
  virtual std::vector<std::pair<std::string, int64_t>> macs_per_stage(int64_t image_h, int64_t image_w) const = 0;
  /// The named layer ranges of the forward with their multiply-accumulates (layer_macs.h); empty where the network
  /// names none.
  virtual LayerMacsList layer_macs(int64_t image_h, int64_t image_w) const = 0;
  /// Records each stage's wall time in NetworkOutput::stage_seconds (off by default: no clock reads).
  virtual void set_stage_timing(bool on) = 0;
  /// Fast paths on (default) or off, for measuring them against the plain paths they replace.
  virtual void set_fast_paths(bool on) = 0;
  /// The network's initialisation when training from scratch.
  virtual void reset_parameters() = 0;

  virtual const ModelConfig& config() const = 0;
  virtual const VoxelGrid& grid() const = 0;
  /// The device of the parameters (after to(device)); tensors the forward makes go there.
  virtual c10::Device device() const = 0;
};

/// Networks are shared as the modules they are (torch::nn::Module's own ownership).
using OccupancyModel = std::shared_ptr<OccupancyModelImpl>;

/// The network of model.type, validated against the grid (validate_model_config).
OccupancyModel make_occupancy_model(const ModelConfig& cfg, const GridConfig& grid);

/// Throws a usage Error unless cfg.type is `type`: a network class builds its own type only (`network` names it).
void require_model_type(const ModelConfig& cfg, ModelType type, const char* network);

/// Checks a ModelConfig against the grid (widths divisible by Z, levels = neck outputs, ...) for its network;
/// throws a usage Error naming the key.
void validate_model_config(const ModelConfig& cfg, const GridConfig& grid);

}  // namespace cvtocc
