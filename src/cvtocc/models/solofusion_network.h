// SOLOFusion as the paper reproduces it for occupancy (model.type solofusion; one OccupancyModel, occupancy_model.h) (spec §3.12; the "image-space cost volume" family of
// Figure 1): a BEVDet/LSS network with short-term stereo and long-term BEV fusion, depth supervision removed.
//
//   img_backbone (ResNet, every stage) -> img_neck (SECONDFPN, 1/16) -> img_view_transformer (LSS: depth
//   distribution + context, the stereo term added to the depth logits, splat into the BEV) -> pre_process_net
//   (ResNetForBEVDet) -> embed (2 x 1x1 conv, BN, ReLU): the frame's BEV, which the history keeps;
//   stereo_neck (SECONDFPN on the detached backbone maps, 1/4, L2-normal) -> stereo (ShortTermStereo against
//   t − 5); the BEV and the warped BEVs at t − 5 ... t − 30 -> history fusion (LongTermBevFusion) ->
//   img_bev_encoder_backbone (ResNetForBEVDet) -> img_bev_encoder_neck (SECONDFPN) -> pts_bbox_head (the SOLO
//   occupancy head, z-major) -> logits (X, Y, Z, classes).
//
// The network streams: the history (30 BEVs and 5 stereo maps, newest first, detached) is state that the caller
// passes in and gets back updated (SoloFusionHistory), in training as in inference. An empty history (a new
// scene) is filled with copies of the current frame before fusion (the official test-time rule, which the
// streaming trainer also follows).
//
// Choices the spec leaves open are documented at their config keys: the BEV encoder's strides and its neck's
// split of the 256 channels, the camera parameters of the depth branch (view_transformer/lss_view_transformer.h).
#pragma once

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>

#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/models/backbone/bevdet_resnet.h"
#include "cvtocc/models/backbone/resnet.h"
#include "cvtocc/models/decoder/solo_occupancy_head.h"
#include "cvtocc/models/fusion/long_term_bev_fusion.h"
#include "cvtocc/models/model_config.h"
#include "cvtocc/models/network_output.h"
#include "cvtocc/models/neck/second_fpn.h"
#include "cvtocc/models/occupancy_model.h"
#include "cvtocc/models/stereo/short_term_stereo.h"
#include "cvtocc/models/view_transformer/lss_view_transformer.h"

namespace cvtocc {

/// The streaming state: newest first (entry 0 is the previous frame). Empty: a new scene.
struct SoloFusionHistory : StreamState {
  std::vector<torch::Tensor> bevs;              ///< (1, C, Y, X) each, detached
  /// Each BEV's age in frames counted from the newest entry's frame (0 for the newest; a scene's first frame is
  /// copied into every entry at age 0, and every entry ages by one frame per step): the authors' sweep time.
  std::vector<int64_t> ages;
  std::vector<torch::Tensor> bev_ego2global;    ///< (4, 4) float64 on the host
  std::vector<torch::Tensor> stereo_features;   ///< (N, C_s, H/4, W/4) each, detached
  std::vector<torch::Tensor> stereo_ego2img;    ///< (N, 4, 4) float64 on the host
  std::vector<torch::Tensor> stereo_ego2global;  ///< (4, 4) float64 on the host
  std::string scene;                            ///< the scene the entries belong to
  int64_t frame_index = -1;                     ///< the newest entry's frame in its scene (-1: not known)
  bool empty() const override { return bevs.empty(); }
  /// The bytes the state holds, each storage once (a new scene's copies share one).
  int64_t bytes() const override;
  /// Whether a frame continues this history: the same scene and, where both are known, a later frame (an epoch
  /// that starts in the scene the last one ended in starts afresh; a gap in a scene's frame numbers does not, as
  /// at test time, where only the scene is known).
  bool continued_by(const std::string& next_scene, int64_t next_frame = -1) const {
    return !empty() && scene == next_scene && (frame_index < 0 || next_frame < 0 || next_frame > frame_index);
  }
  void clear() override { *this = SoloFusionHistory(); }
  std::unique_ptr<StreamState> clone() const override { return std::make_unique<SoloFusionHistory>(*this); }
};

struct SoloFusionOutput {
  NetworkOutput network;          ///< logits (X, Y, Z, classes); bev (Q, C) the frame's BEV, fused_bev (Q, fused)
  torch::Tensor bev;              ///< (1, C, Y, X) the frame's BEV (what the history keeps)
  torch::Tensor stereo_features;  ///< (N, C_s, H/4, W/4)
  torch::Tensor depth;            ///< (N, D, h, w) the depth distribution (mono + stereo)
};

class SoloFusionNetworkImpl : public OccupancyModelImpl {
 public:
  /// The network of a model.type solofusion config (its backbone, decoder, classes and `solofusion` parts).
  SoloFusionNetworkImpl(const ModelConfig& cfg, const GridConfig& grid);

  // ---- OccupancyModel ----
  /// A SoloFusionHistory (the options are not used: the history's length and entries are model.solofusion's).
  std::unique_ptr<StreamState> new_stream(const StreamOptions& options) const override;
  /// random_history of the poses (all history_length of them, or none: an empty history), of scene "".
  std::unique_ptr<StreamState> random_stream(const StreamOptions& options, const torch::Tensor& poses_before,
                                             const torch::Tensor& ego2img, int64_t image_h,
                                             int64_t image_w) const override;
  int64_t stream_length(const StreamOptions&) const override { return cfg_.history_length; }
  /// forward against the history, then advance. The ablations: `copies` and `none` start every frame afresh (the
  /// first-frame rule is copies of the frame, so the two are one); `shuffled` fuses the BEVs and stereo maps of
  /// donor_state, which streams the donor frames beside this stream (restarting with it), at this stream's poses.
  NetworkOutput stream_step(const StreamFrame& frame, StreamState& state, HistoryAblation ablation = HistoryAblation::Frames,
                            const StreamFrame* donor = nullptr, StreamState* donor_state = nullptr) override;
  bool trains_by_streaming() const override { return true; }
  /// One frame (T = 1) against its stream's history `state` (cleared first where the frame does not continue it:
  /// continued_by), which it advances. No history pass: history_seconds gets 0.
  NetworkOutput train_forward(const TrainingQueue& queue, StreamState* state, double* history_seconds = nullptr) override;

  /// One frame: images (N, 3, H, W), ego2img (N, 4, 4) float64 (resize included), the padded image size, the
  /// frame's ego2global (4, 4) float64, and the history before it (empty: copies of this frame).
  SoloFusionOutput forward(const torch::Tensor& images, const torch::Tensor& ego2img, int64_t image_h, int64_t image_w,
                           const torch::Tensor& ego2global, const SoloFusionHistory& history);
  /// The history after `frame` (frame_index of `scene`): filled with its copies when `before` does not
  /// continue into it (continued_by), else the frame put in front and the oldest entries dropped. Detached.
  SoloFusionHistory advance(const SoloFusionHistory& before, const SoloFusionOutput& frame,
                            const torch::Tensor& ego2img, const torch::Tensor& ego2global, const std::string& scene,
                            int64_t frame_index = -1) const;

  // The forward's stages, each what forward runs (the stage runner calls them one by one):
  /// The image neck's map (N, 512, h, w) and the stereo features (N, C_s, H/4, W/4), L2-normal (undefined with the
  /// stereo off), from the backbone's maps (the stereo neck reads them detached).
  std::pair<torch::Tensor, torch::Tensor> necks(const std::vector<torch::Tensor>& backbone_maps);
  /// The stereo term of the depth logits (N, D, h, w) against an earlier frame's features.
  torch::Tensor stereo_logits(const torch::Tensor& mono_logits, const torch::Tensor& stereo_features,
                              const torch::Tensor& ego2img, const torch::Tensor& prev_features,
                              const torch::Tensor& prev_ego2img, const torch::Tensor& cur2prev, int64_t image_h,
                              int64_t image_w);
  /// The frame's BEV (1, C, Y, X): the depth distribution (N, D, h, w) splats the context, then pre_process_net
  /// and embed.
  torch::Tensor frame_bev(const torch::Tensor& depth, const torch::Tensor& context, const torch::Tensor& ego2img);
  /// The fused BEV (1, fused, Y, X): the history BEVs (K, C, Y, X) with their poses (K, 4, 4) and ages warped into
  /// the frame of ego2global and fused with its BEV.
  torch::Tensor fuse(const torch::Tensor& bev, const torch::Tensor& history_bevs, const torch::Tensor& history_poses,
                     const torch::Tensor& ego2global, const std::vector<int64_t>& ages);
  /// The BEV encoder: its backbone, then its neck over the maps of bev_encoder_output_ids -> the head's input.
  torch::Tensor encode_bev(const torch::Tensor& fused);

  /// A full history as after a drive, its contents random (BEVs randn · 0.1, L2-normal stereo maps), for measuring
  /// a full history's cost: poses_before (history_length, 4, 4) float64 are the earlier frames' poses, oldest first
  /// (entry i, the newest first, is at poses_before[L − 1 − i], i frames old); the stereo maps are seen by ego2img.
  SoloFusionHistory random_history(const torch::Tensor& poses_before, const torch::Tensor& ego2img, int64_t image_h,
                                   int64_t image_w) const;
  /// The network's initialisation is its modules' own (the backbone's is mmdet's): nothing to reset.
  void reset_parameters() override {}
  /// The ages in frames of the maps fused with a frame that follows `history` (history_indices' entries; all 0
  /// for an empty history: a new scene's copies of its first frame).
  std::vector<int64_t> fused_ages(const SoloFusionHistory& history) const;
  /// The depths (D) float64 the stereo places its hypotheses at: the bins' centres (the mono frustum uses their
  /// starts, as the authors' LSS does).
  torch::Tensor stereo_depths() const;

  std::vector<std::pair<std::string, int64_t>> macs_per_stage(int64_t image_h, int64_t image_w) const override;
  /// None named yet (its forward opens no layer ranges).
  LayerMacsList layer_macs(int64_t, int64_t) const override { return {}; }
  void set_stage_timing(bool on) override { stage_timing_ = on; }
  /// The inference fast paths on (default) or off, as the BEVFormer family's (OccupancyNetwork::set_fast_paths): the
  /// backbone in the channels-last layout in eval mode without gradient, the BatchNorm folded into the backbone's
  /// and every ConvModule's convolutions (and the 3-D ones' shifted depth sum); off: NCHW, the norms unfolded.
  void set_fast_paths(bool on) override;
  const ModelConfig& config() const override { return model_cfg_; }
  const VoxelGrid& grid() const override { return grid_; }
  c10::Device device() const override { return img_view_transformer->featnet->weight.device(); }
  /// The frustum's BEV cells for ego2img (cached for the last one seen).
  torch::Tensor frustum_cells(const torch::Tensor& ego2img, int64_t h, int64_t w);

  ResNet img_backbone{nullptr};
  SecondFPN img_neck{nullptr};
  SecondFPN stereo_neck{nullptr};
  LSSViewTransformer img_view_transformer{nullptr};
  ShortTermStereo stereo{nullptr};
  BEVDetResNet pre_process_net{nullptr};
  torch::nn::Sequential embed{nullptr};
  LongTermBevFusion history_fusion{nullptr};
  BEVDetResNet img_bev_encoder_backbone{nullptr};
  SecondFPN img_bev_encoder_neck{nullptr};
  SoloOccupancyHead pts_bbox_head{nullptr};

 private:
  ModelConfig model_cfg_;
  SoloFusionConfig cfg_;  ///< model_cfg_.solofusion
  VoxelGrid grid_;
  bool stage_timing_ = false;
  bool fast_paths_ = true;
  mutable torch::Tensor cells_, cells_ego2img_;  ///< the frustum's cells for the last ego2img seen
};
TORCH_MODULE(SoloFusionNetwork);

/// validate_model_config's checks of a SOLOFusion config.
void validate_solofusion_config(const ModelConfig& cfg, const GridConfig& grid);

}  // namespace cvtocc
