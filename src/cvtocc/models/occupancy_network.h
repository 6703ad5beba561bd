// The whole occupancy network (spec §3): image backbone -> FPN -> BEV encoder -> temporal fusion ->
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

#include "cvtocc/models/layer_macs.h"

#include <string>
#include <utility>
#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/embedding.h>

#include "cvtocc/core/config.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/models/backbone/resnet.h"
#include "cvtocc/models/decoder/occupancy_decoder.h"
#include "cvtocc/models/encoder/bev_encoder.h"
#include "cvtocc/models/encoder/positional_encoding.h"
#include "cvtocc/models/fusion/cost_volume.h"
#include "cvtocc/models/fusion/warp_concat.h"
#include "cvtocc/models/network_output.h"
#include "cvtocc/models/neck/fpn.h"
#include "cvtocc/models/solofusion_network.h"

namespace cvtocc {

/// The BEV positional encoding.
enum class PositionalEncodingKind {
  Learned3d,  ///< Waymo: row, column and height embeddings
  Learned2d,  ///< nuScenes: row and column embeddings
};

enum class FusionKind {
  None,                   ///< BEVFormer w/o TSA: the single-frame model
  CostVolume,             ///< CVT-Occ
  WarpConcat,             ///< warp + concatenate + residual block
  TemporalSelfAttention,  ///< BEVFormer
  SoloFusion,             ///< SOLOFusion: LSS + short-term stereo + long-term BEV fusion, streamed (its own network)
};
const std::vector<std::pair<const char*, FusionKind>>& fusion_kind_names();

enum class LineOfSight { EgoOrigin, CameraCentre };
const std::vector<std::pair<const char*, LineOfSight>>& line_of_sight_names();

/// What the temporal fusion sees in the history slots.
enum class HistorySource {
  Frames,         ///< the history frames' BEVs and poses (every method of the paper)
  CurrentCopies,  ///< copies of the current BEV and pose: a control with no parallax (docs/results.md); for
                  ///< temporal self-attention the previous BEV is the current frame's own BEV without one
  OracleLabels,   ///< a diagnostic: each history frame's ground-truth labels as its BEV (oracle_history_bev), at
                  ///< its own pose: what the fusion makes of a perfect history (docs/results.md §4)
};
const std::vector<std::pair<const char*, HistorySource>>& history_source_names();

struct FusionConfig {
  FusionKind kind = FusionKind::CostVolume;
  int64_t slots = 7;
  std::vector<double> scales;
  std::vector<int64_t> temporal_net_plan{16, 128, 64, 32};
  bool strict_range_mask = false;
  bool align_previous_bev = false;
  LineOfSight line_of_sight = LineOfSight::EgoOrigin;
  HistorySource history_source = HistorySource::Frames;
  void visit(ConfigVisitor& v);
};

struct ModelConfig {
  BackboneConfig backbone;
  NeckConfig neck;
  EncoderConfig encoder;
  FusionConfig fusion;
  DecoderConfig decoder;
  SoloFusionConfig solofusion;  ///< fusion kind solofusion: the network's own parts (the decoder configures its head)
  int64_t num_cameras = 5;
  int64_t num_classes = 16;
  PositionalEncodingKind positional_encoding = PositionalEncodingKind::Learned3d;
  int64_t positional_height_rows = 9999;
  std::vector<int64_t> input_size{640, 960};
  void visit(ConfigVisitor& v);
};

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


/// The network of a config. Fusion kind solofusion builds SoloFusionNetwork instead of the BEVFormer family's
/// encoder, fusion and decoder: its parts are registered here under their official names (img_backbone,
/// img_neck, img_view_transformer, ..., pts_bbox_head), `solofusion` runs them, and the BEVFormer-family
/// members and methods (img_neck as FPN, pts_bbox_head as OccupancyHead, encode, fuse, decode, forward) are
/// not available: SOLOFusion streams (streams()), its callers pass its history (SoloFusionHistory).
class OccupancyNetworkImpl : public torch::nn::Module {
 public:
  OccupancyNetworkImpl(const ModelConfig& cfg, const GridConfig& grid);

  /// SOLOFusion: one frame through SoloFusionNetwork with the history before it (see solofusion_network.h).
  bool streams() const { return static_cast<bool>(solofusion); }
  SoloFusionNetwork solofusion{nullptr};  ///< not registered itself: its parts are, under their own names

  /// Backbone + neck: images (F·N_cam, 3, H, W) -> num_levels maps (F·N_cam, E, h_l, w_l) for F frames.
  std::vector<torch::Tensor> image_features(const torch::Tensor& images);
  /// The BEV encoder on the neck's maps: ego2img (N_cam, 4, 4) float64 with the image resize included;
  /// image_h, image_w the padded image size; prev_bev (Q, E) for temporal self-attention (undefined: none).
  torch::Tensor encode(const std::vector<torch::Tensor>& features, const torch::Tensor& ego2img, int64_t image_h,
                       int64_t image_w, const torch::Tensor& prev_bev = {});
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
  void reset_parameters();

  /// Multiply-accumulates per stage for images of H x W (backbone and neck summed over cameras).
  std::vector<std::pair<std::string, int64_t>> macs_per_stage(int64_t image_h, int64_t image_w) const;
  /// The named layer ranges of the BEVFormer family's forward (the backbone's stem and stages, the neck, each
  /// encoder layer, TemporalNet's layers, the decoder) with their multiply-accumulates for all cameras at
  /// image_h x image_w, in forward order; the encoder's layers, being alike, each an equal share of its count.
  /// Empty for SOLOFusion (its forward has no layer ranges yet).
  LayerMacsList layer_macs(int64_t image_h, int64_t image_w) const;

  /// Records each stage's wall time in NetworkOutput::stage_seconds (off by default: no clock reads).
  void set_stage_timing(bool on) {
    stage_timing_ = on;
    if (solofusion) solofusion->set_stage_timing(on);
  }
  /// Fast paths on (default) or off, for measuring them against the plain paths they replace: the cost volume's
  /// history split in training (CostVolumeFusion::set_split_history), the cost volume fused with conv_head
  /// (set_head_mode: Auto on, Materialised off), the 3-D convolutions' shifted depth
  /// sum (ConvModule3d::set_fused_depth_sum) and the BatchNorm folded in inference (the ConvModules' and the
  /// backbone's set_fold_norm), and the backbone and neck in the channels-last layout in inference.
  void set_fast_paths(bool on);

  const ModelConfig& config() const { return cfg_; }
  /// What fills the history slots from now on (model.fusion.history_source): the test-time ablation `copies` sets
  /// CurrentCopies on weights trained with Frames. No parameter depends on it.
  void set_history_source(HistorySource source) { cfg_.fusion.history_source = source; }
  /// The device of the parameters (after to(device)); tensors the forward makes go there.
  c10::Device device() const {
    return solofusion ? solofusion->device() : pts_bbox_head->bev_embedding->weight.device();
  }
  const VoxelGrid& grid() const { return grid_; }
  int64_t num_queries() const { return grid_.num_bev_cells(); }

  ResNet img_backbone{nullptr};
  FPN img_neck{nullptr};
  OccupancyHead pts_bbox_head{nullptr};

 private:
  /// Temporal self-attention's previous BEV for a frame (undefined: none), from its selected history.
  torch::Tensor previous_bev(const std::vector<torch::Tensor>& features, const torch::Tensor& ego2img, int64_t image_h,
                             int64_t image_w, const torch::Tensor& history_bevs, const torch::Tensor& ego2global);
  ModelConfig cfg_;
  VoxelGrid grid_;
  torch::Tensor anchors_;  ///< (A, Q, 3) float32 pillar reference points
  torch::Tensor ref_2d_;   ///< (Q, 2) float32
  torch::Tensor bev_cells_;  ///< (Q, 4) float64 homogeneous BEV cell centres at z = 0 (aligned TSA)
  bool stage_timing_ = false;
  bool fast_paths_ = true;  ///< set_fast_paths; here: the channels-last image features in inference
};
TORCH_MODULE(OccupancyNetwork);

/// Checks a ModelConfig against the grid (widths divisible by Z, levels = neck outputs, ...); throws a usage
/// Error naming the key.
void validate_model_config(const ModelConfig& cfg, const GridConfig& grid);

}  // namespace cvtocc
