// The BEVFormer family's occupancy network (spec §3; model.type bevformer): image backbone -> FPN -> BEV encoder -> temporal fusion ->
// decoder -> per-voxel logits, registered under the official attribute names so that parameter names equal
// the official state-dict keys (spec §6):
//   img_backbone.*                      ResNet
//   img_neck.*                          FPN
//   pts_bbox_head.bev_embedding.weight  BEV queries
//   pts_bbox_head.positional_encoding.* learned positional encoding
//   pts_bbox_head.transformer.{level_embeds, cams_embeds, can_bus_mlp.*, encoder.*, costvolume.* |
//                              concatconv.*, decoder.*, predicter.*}
// One sample at a time (the official bs = 1). The network works on tensors only: no files, no datasets.
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/embedding.h>

#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/models/backbone/resnet.h"
#include "cvtocc/models/decoder/occupancy_decoder.h"
#include "cvtocc/models/encoder/bev_encoder.h"
#include "cvtocc/models/encoder/positional_encoding.h"
#include "cvtocc/models/fusion/cost_volume.h"
#include "cvtocc/models/fusion/warp_concat.h"
#include "cvtocc/models/model_config.h"
#include "cvtocc/models/neck/fpn.h"
#include "cvtocc/models/occupancy_model.h"

namespace cvtocc {

/// The head's transformer (official key prefix pts_bbox_head.transformer.).
class OccupancyTransformerImpl : public torch::nn::Module {
 public:
  OccupancyTransformerImpl(const ModelConfig& cfg, const GridConfig& grid);
  torch::Tensor level_embeds, cams_embeds;
  torch::nn::Sequential can_bus_mlp{nullptr};  ///< unused (use_can_bus = False); kept for checkpoint parity
  BEVEncoder encoder{nullptr};
  CostVolumeFusion costvolume{nullptr};
  WarpConcatFusion concatconv{nullptr};
  OccupancyDecoder occupancy_decoder{nullptr};  ///< registers `decoder` and `predicter` here
};
TORCH_MODULE(OccupancyTransformer);

/// The head (official key prefix pts_bbox_head.).
class OccupancyHeadImpl : public torch::nn::Module {
 public:
  OccupancyHeadImpl(const ModelConfig& cfg, const GridConfig& grid);
  torch::nn::Embedding bev_embedding{nullptr};
  LearnedPositionalEncoding positional_encoding{nullptr};
  OccupancyTransformer transformer{nullptr};
};
TORCH_MODULE(OccupancyHead);


/// The BEVFormer family's network (model.type bevformer; the fusion by model.fusion.kind), one OccupancyModel
/// (occupancy_model.h). Beside the interface it offers its stages (image_features, encode, fuse, decode), which
/// the stage runner and the tests call one by one.
class OccupancyNetworkImpl : public OccupancyModelImpl {
 public:
  OccupancyNetworkImpl(const ModelConfig& cfg, const GridConfig& grid);

  // ---- OccupancyModel ----
  /// The BEV history (BevHistoryStream, bev_history.h) of the options' offsets (none for the single-frame model).
  std::unique_ptr<StreamState> new_stream(const StreamOptions& options) const override;
  /// A full BEV history of random BEVs (randn · 0.1) at poses_before: the entries the fusion reads hold their own
  /// BEVs, the others share one storage (a bench's memory counts what a frame reads, as it did before the history
  /// was a stream state).
  std::unique_ptr<StreamState> random_stream(const StreamOptions& options, const torch::Tensor& poses_before,
                                             const torch::Tensor& ego2img, int64_t image_h,
                                             int64_t image_w) const override;
  int64_t stream_length(const StreamOptions& options) const override;
  /// The history of `state` selected for the frame (the ablations: `copies` the current BEV and pose in every
  /// slot, `none` no history, `shuffled` the donor frame's BEV stored at this frame's pose), the forward, the
  /// frame's BEV pushed. An oracle-history model stores the frames' labels instead (oracle_history_bev).
  NetworkOutput stream_step(const StreamFrame& frame, StreamState& state, HistoryAblation ablation = HistoryAblation::Frames,
                            const StreamFrame* donor = nullptr, StreamState* donor_state = nullptr) override;
  bool trains_by_streaming() const override { return false; }
  /// training_history of the queue (bev_history.h), then forward on the current frame; `state` is not used.
  NetworkOutput train_forward(const TrainingQueue& queue, StreamState* state, double* history_seconds = nullptr) override;

  /// Backbone + neck: images (F·N_cam, 3, H, W) -> num_levels maps (F·N_cam, E, h_l, w_l) for F frames.
  std::vector<torch::Tensor> image_features(const torch::Tensor& images);
  /// The BEV encoder on the neck's maps: ego2img (N_cam, 4, 4) float64 with the image resize included;
  /// image_h, image_w the padded image size; prev_bev (Q, E) for temporal self-attention (undefined: none).
  torch::Tensor encode(const std::vector<torch::Tensor>& features, const torch::Tensor& ego2img, int64_t image_h,
                       int64_t image_w, const torch::Tensor& prev_bev = {});
  /// encode() on F frames at once, for fusion kinds without temporal self-attention (whose frames are
  /// independent): maps (F·N_cam, E, h_l, w_l) frame-major, ego2img (F, N_cam, 4, 4) -> (F, Q, E), each frame's BEV
  /// equal to its encode() up to rounding. Training's history pass takes it on the fast paths.
  torch::Tensor encode_frames(const std::vector<torch::Tensor>& features, const torch::Tensor& ego2img,
                              int64_t image_h, int64_t image_w);
  /// The BEV a frame adds to the history (Q, E): the encoder's output on the frame's images, with temporal
  /// self-attention's previous BEV taken from history_bevs / ego2global as forward takes it. The test-time
  /// ablation `shuffled` encodes another scene's frames with it.
  torch::Tensor history_bev(const torch::Tensor& images, const torch::Tensor& ego2img, int64_t image_h, int64_t image_w,
                            const torch::Tensor& history_bevs = {}, const torch::Tensor& ego2global = {});
  /// Temporal fusion: bevs (T, Q, E) oldest -> current, ego2global (T, 4, 4) float64. Identity for kinds
  /// None and TemporalSelfAttention (whose fusion happens inside the encoder).
  /// origins: the cost volume's per-voxel line-of-sight origins (Z, H, W, 3), undefined = the ego origin.
  FusionOutput fuse(const torch::Tensor& bevs, const torch::Tensor& ego2global, const torch::Tensor& origins = {});
  /// The same with the history (T − 1, Q, E) and the current BEV (Q, E) apart, as forward passes them: the
  /// cost volume then skips the history's gradient when only the current BEV needs one (training).
  FusionOutput fuse(const torch::Tensor& history, const torch::Tensor& current, const torch::Tensor& ego2global,
                    const torch::Tensor& origins);
  /// The per-voxel origins of line_of_sight = camera_centre for the current cameras (Z, H, W, 3) float64.
  torch::Tensor line_of_sight_origins(const torch::Tensor& ego2img, int64_t image_h, int64_t image_w) const;
  /// Decoder + predicter: (Q, E) -> (X, Y, Z, classes).
  torch::Tensor decode(const torch::Tensor& bev);
  /// The previous BEV as temporal self-attention reads it: as is (official) or warped into the current frame.
  torch::Tensor previous_bev_for_tsa(const torch::Tensor& prev_bev, const torch::Tensor& prev_ego2global,
                                     const torch::Tensor& ego2global);

  /// One frame: the current images and the history BEVs (T − 1, Q, E) with the poses of all T frames
  /// (history_bevs undefined or empty: no history).
  NetworkOutput forward(const torch::Tensor& images, const torch::Tensor& ego2img, int64_t image_h, int64_t image_w,
                        const torch::Tensor& history_bevs, const torch::Tensor& ego2global);
  /// forward() from the neck's maps on: encoder, fusion, decoder (the head).
  NetworkOutput forward_features(const std::vector<torch::Tensor>& features, const torch::Tensor& ego2img,
                                 int64_t image_h, int64_t image_w, const torch::Tensor& history_bevs,
                                 const torch::Tensor& ego2global);

  /// The official initialisation when training from scratch (spec §3.14).
  void reset_parameters() override;

  /// Multiply-accumulates per stage for images of H x W (backbone and neck summed over cameras).
  std::vector<std::pair<std::string, int64_t>> macs_per_stage(int64_t image_h, int64_t image_w) const override;
  /// The named layer ranges of the BEVFormer family's forward (the backbone's stem and stages, the neck, each
  /// encoder layer, TemporalNet's layers, the decoder) with their multiply-accumulates for all cameras at
  /// image_h x image_w, in forward order; the encoder's layers, being alike, each an equal share of its count.
  LayerMacsList layer_macs(int64_t image_h, int64_t image_w) const override;

  /// Records each stage's wall time in NetworkOutput::stage_seconds (off by default: no clock reads).
  void set_stage_timing(bool on) override { stage_timing_ = on; }
  /// Fast paths on (default) or off, for measuring them against the plain paths they replace: the cost volume's
  /// history split in training (CostVolumeFusion::set_split_history), the cost volume fused with conv_head
  /// (set_head_mode: Auto on, Materialised off), the 3-D convolutions' shifted depth
  /// sum (ConvModule3d::set_fused_depth_sum) and their depth slices channels-last (set_channels_last_slices), the
  /// BatchNorm folded in inference (the ConvModules' and the backbone's set_fold_norm), and the backbone and neck
  /// in the channels-last layout wherever no gradient is recorded (inference and training's history pass), the
  /// spatial cross-attention's one-index rebatch (SpatialCrossAttention::set_fast_path), and training's history
  /// encoded in one batch of frames where no temporal self-attention chains them (encode_frames; off: one
  /// encode() per frame, the frames a scene change drops included, as the official loop runs them).
  void set_fast_paths(bool on) override;
  bool fast_paths() const { return fast_paths_; }

  const ModelConfig& config() const override { return cfg_; }
  /// What fills the history slots from now on (model.fusion.history_source): the test-time ablation `copies` sets
  /// CurrentCopies on weights trained with Frames. No parameter depends on it.
  void set_history_source(HistorySource source) { cfg_.fusion.history_source = source; }
  /// The device of the parameters (after to(device)); tensors the forward makes go there.
  c10::Device device() const override { return pts_bbox_head->bev_embedding->weight.device(); }
  const VoxelGrid& grid() const override { return grid_; }
  int64_t num_queries() const { return grid_.num_bev_cells(); }

  ResNet img_backbone{nullptr};
  FPN img_neck{nullptr};
  OccupancyHead pts_bbox_head{nullptr};

 private:
  /// The encoder's inputs for the maps of F·N_cam images with ego2img (F·N_cam, 4, 4), frame-major; the temporal
  /// self-attention's fields are left to encode().
  EncoderInputs encoder_inputs(const std::vector<torch::Tensor>& features, const torch::Tensor& ego2img,
                               int64_t image_h, int64_t image_w);
  /// Temporal self-attention's previous BEV for a frame (undefined: none), from its selected history.
  torch::Tensor previous_bev(const std::vector<torch::Tensor>& features, const torch::Tensor& ego2img, int64_t image_h,
                             int64_t image_w, const torch::Tensor& history_bevs, const torch::Tensor& ego2global);
  ModelConfig cfg_;
  VoxelGrid grid_;
  torch::Tensor anchors_;  ///< (A, Q, 3) float32 pillar reference points
  torch::Tensor ref_2d_;   ///< (Q, 2) float32
  torch::Tensor bev_cells_;  ///< (Q, 4) float64 homogeneous BEV cell centres at z = 0 (aligned TSA)
  bool stage_timing_ = false;
  bool fast_paths_ = true;  ///< set_fast_paths; here: the channels-last image features without a gradient and
                            ///< training_history's batched frames (fast_paths())
};
TORCH_MODULE(OccupancyNetwork);

/// validate_model_config's checks of a BEVFormer-family config.
void validate_bevformer_config(const ModelConfig& cfg, const GridConfig& grid);

}  // namespace cvtocc
