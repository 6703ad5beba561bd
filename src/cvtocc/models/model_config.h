// The configs of the networks (spec §3): the BEVFormer family's parts and its temporal fusion, SOLOFusion's own
// parts (spec §3.12), and the model type that picks the network. Plain structs; the networks are built from them
// by make_occupancy_model (occupancy_model.h).
#pragma once

#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include "cvtocc/core/config.h"
#include "cvtocc/models/backbone/resnet.h"
#include "cvtocc/models/decoder/occupancy_decoder.h"
#include "cvtocc/models/encoder/bev_encoder.h"
#include "cvtocc/models/neck/fpn.h"
#include "cvtocc/models/stereo/short_term_stereo.h"
#include "cvtocc/models/view_transformer/lss_view_transformer.h"

namespace cvtocc {

struct SoloFusionConfig {
  ViewTransformerConfig view_transformer;
  StereoConfig stereo;
  std::vector<int64_t> neck_channels{128, 128, 128, 128};  ///< per backbone stage, at 1/16 (4 x 128 = 512)
  std::vector<double> neck_strides{0.25, 0.5, 1.0, 2.0};
  std::vector<double> stereo_neck_strides{1.0, 2.0, 4.0, 8.0};  ///< each stage to 1/4
  /// Per stage, then final_conv to stereo.channels (the authors': 4 x 64); empty (the default, cvtocc's first
  /// build, kept so that older configs mean what they meant): stereo.channels split evenly, no final_conv.
  std::vector<int64_t> stereo_neck_channels;
  int64_t pre_process_blocks = 2;
  int64_t history_length = 30;                               ///< BEVs kept
  std::vector<int64_t> history_indices{4, 9, 14, 19, 24, 29};  ///< the ones fused (0 = the previous frame)
  double time_step = 0.5;  ///< the time channel per frame of a map's age (history_cam_sweep_freq)
  int64_t fused_channels = 160;
  std::vector<int64_t> bev_encoder_blocks{2, 2, 2};
  std::vector<int64_t> bev_encoder_channels{160, 320, 640};
  std::vector<int64_t> bev_encoder_strides{2, 2, 2};
  /// The maps the BEV neck takes (backbone_output_ids): −1 the encoder's input (the fused BEV), i its stage i
  /// (the authors': [−1, 0, 1, 2]); empty (the default, as older configs meant): every stage.
  std::vector<int64_t> bev_encoder_output_ids;
  std::vector<int64_t> bev_neck_channels{128, 64, 64};  ///< per map, back to the BEV's resolution; summed: the head's width
  /// bev_encoder_output_ids, or every stage where it is empty.
  std::vector<int64_t> bev_neck_inputs() const;
  void visit(ConfigVisitor& v);
};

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

/// The network a config builds (make_occupancy_model, occupancy_model.h).
enum class ModelType {
  BevFormer,   ///< the BEVFormer family (OccupancyNetwork): w/o TSA, BEVFormer, WarpConcat, CVT-Occ by fusion.kind
  SoloFusion,  ///< SOLOFusion's own network (SoloFusionNetwork): LSS + short-term stereo + long-term BEV fusion
};
const std::vector<std::pair<const char*, ModelType>>& model_type_names();

/// A network's config. The keys of one network type are read and written only for that type: a SOLOFusion config
/// has no neck, encoder, fusion or positional encoding, a BEVFormer-family config no `solofusion` section.
struct ModelConfig {
  ModelType type = ModelType::BevFormer;
  BackboneConfig backbone;
  NeckConfig neck;
  EncoderConfig encoder;
  FusionConfig fusion;
  DecoderConfig decoder;
  SoloFusionConfig solofusion;  ///< type solofusion: the network's own parts (the decoder configures its head)
  int64_t num_cameras = 5;
  int64_t num_classes = 16;
  PositionalEncodingKind positional_encoding = PositionalEncodingKind::Learned3d;
  int64_t positional_height_rows = 9999;
  std::vector<int64_t> input_size{640, 960};
  void visit(ConfigVisitor& v);
  /// Whether the network fuses a history (every network but the single-frame model).
  bool temporal() const { return type == ModelType::SoloFusion || fusion.kind != FusionKind::None; }
  /// The network in a few words for logs and reports: "solofusion", or the BEVFormer family's fusion kind.
  std::string method() const;
};

}  // namespace cvtocc
