#include "cvtocc/models/model_config.h"

#include "cvtocc/models/history_ablation.h"

namespace cvtocc {

const std::vector<std::pair<const char*, FusionKind>>& fusion_kind_names() {
  static const std::vector<std::pair<const char*, FusionKind>> names{
      {"none", FusionKind::None},
      {"cost_volume", FusionKind::CostVolume},
      {"warp_concat", FusionKind::WarpConcat},
      {"temporal_self_attention", FusionKind::TemporalSelfAttention}};
  return names;
}

const std::vector<std::pair<const char*, HistorySource>>& history_source_names() {
  static const std::vector<std::pair<const char*, HistorySource>> names{
      {"frames", HistorySource::Frames}, {"current_copies", HistorySource::CurrentCopies},
      {"oracle_labels", HistorySource::OracleLabels}};
  return names;
}

const std::vector<std::pair<const char*, LineOfSight>>& line_of_sight_names() {
  static const std::vector<std::pair<const char*, LineOfSight>> names{{"ego_origin", LineOfSight::EgoOrigin},
                                                                      {"camera_centre", LineOfSight::CameraCentre}};
  return names;
}

void FusionConfig::visit(ConfigVisitor& v) {
  enum_field(v, "kind", kind, fusion_kind_names(),
             "none (BEVFormer w/o TSA), cost_volume (CVT-Occ), warp_concat, temporal_self_attention (BEVFormer)");
  field(v, "slots", slots,
        "frames fused, current included (sampled_queue_length); missing history is zero-padded at the front");
  field(v, "scales", scales,
        "cost volume: line-of-sight scales about the ego origin (empty = the official nine: 0.8, 0.85, ..., 1.2)");
  field(v, "temporal_net_plan", temporal_net_plan, "cost volume: TemporalNet widths [head, layer1, layer2, layer3]");
  field(v, "strict_range_mask", strict_range_mask, "warp_concat: mask out-of-range warps (the official OR mask never masks)");
  field(v, "align_previous_bev", align_previous_bev, "temporal_self_attention: warp the previous BEV by ego motion (official: false)");
  enum_field(v, "line_of_sight", line_of_sight, line_of_sight_names(),
             "cost volume: the rays the scales move along, from the ego origin (official code) or from the optical "
             "centre of the camera that sees the voxel (the paper's wording; voxels no camera sees use the ego "
             "origin)");
  enum_field(v, "history_source", history_source, history_source_names(),
             "fuse the history frames (default), or copies of the current frame's BEV and pose in their place (a "
             "zero-parallax control with the same parameters and slots; temporal self-attention: the previous BEV is "
             "the frame's own BEV encoded without one), or (a diagnostic, oracle_labels) each history frame's "
             "ground-truth labels encoded as its BEV (channel 0 occupied, channel 1 + k the classes k, k + C - 1, "
             "... of C = embed_dims / Z channels per voxel)");
  v.check(slots >= 1, "slots", "must be at least 1");
  v.check(temporal_net_plan.size() == 4, "temporal_net_plan", "must have 4 widths");
  for (double s : scales) v.check(s > 0, "scales", "must be positive");
}

const std::vector<std::pair<const char*, ModelType>>& model_type_names() {
  static const std::vector<std::pair<const char*, ModelType>> names{{"bevformer", ModelType::BevFormer},
                                                                    {"solofusion", ModelType::SoloFusion}};
  return names;
}

void ModelConfig::visit(ConfigVisitor& v) {
  enum_field(v, "type", type, model_type_names(),
             "the network: bevformer (the BEVFormer family: w/o TSA, BEVFormer, WarpConcat, CVT-Occ by fusion.kind) "
             "or solofusion (SOLOFusion's own network, its parts under solofusion); each reads only its own keys");
  const bool bevformer = type == ModelType::BevFormer;
  field(v, "backbone", backbone, "image backbone (mmdet ResNet)");
  if (bevformer) {
    field(v, "neck", neck, "FPN");
    field(v, "encoder", encoder, "BEV encoder");
    field(v, "fusion", fusion, "temporal fusion between encoder and decoder");
  }
  field(v, "decoder", decoder, bevformer ? "occupancy decoder and predicter" : "the SOLO occupancy head's decoder and predicter");
  if (!bevformer) field(v, "solofusion", solofusion, "the SOLOFusion network's parts (spec §3.12)");
  field(v, "num_cameras", num_cameras, "cameras per frame, the rows of cams_embeds (Waymo 5, nuScenes 6)");
  field(v, "num_classes", num_classes, "classes incl. free, the last (Waymo 16, free = 15; nuScenes 18, free = 17)");
  if (bevformer) {
    enum_field(v, "positional_encoding", positional_encoding,
               {{"learned3d", PositionalEncodingKind::Learned3d}, {"learned2d", PositionalEncodingKind::Learned2d}},
               "BEV positional encoding: learned3d (Waymo) or learned2d (nuScenes)");
    field(v, "positional_height_rows", positional_height_rows, "learned3d: rows of the height embedding (official 9999)");
  }
  field(v, "input_size", input_size, "padded image size [H, W] the config is built for (Waymo 640 x 960, nuScenes 928 x 1600); inspect-model and bench use it");
  v.check(input_size.size() == 2 && input_size[0] > 0 && input_size[1] > 0, "input_size", "must be [H, W], positive");
  v.check(num_cameras >= 1, "num_cameras", "must be at least 1");
  v.check(num_classes >= 2, "num_classes", "must be at least 2");
  if (bevformer) {
    v.check(positional_height_rows >= 1, "positional_height_rows", "must be at least 1");
    v.check(fusion.history_source != HistorySource::OracleLabels || fusion.kind != FusionKind::None,
            "fusion.history_source", "oracle_labels needs a temporal fusion (cost_volume, warp_concat, "
            "temporal_self_attention)");
  }
}

std::string ModelConfig::method() const {
  if (type == ModelType::SoloFusion) return "solofusion";
  return std::string("fusion ") + enum_name(fusion.kind, fusion_kind_names());
}

const std::vector<std::pair<const char*, HistoryAblation>>& history_ablation_names() {
  static const std::vector<std::pair<const char*, HistoryAblation>> names = {
      {"frames", HistoryAblation::Frames}, {"copies", HistoryAblation::Copies},
      {"shuffled", HistoryAblation::Shuffled}, {"none", HistoryAblation::None}};
  return names;
}


}  // namespace cvtocc
