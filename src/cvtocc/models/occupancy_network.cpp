#include "cvtocc/models/occupancy_network.h"

#include <algorithm>
#include <chrono>
#include <set>

#include <torch/nn/functional/vision.h>
#include <torch/nn/init.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/linear.h>
#include <torch/nn/modules/normalization.h>

#include "cvtocc/core/device.h"
#include "cvtocc/core/error.h"
#include "cvtocc/geometry/line_of_sight.h"
#include "cvtocc/models/bev_history.h"
#include "cvtocc/models/stage_clock.h"

namespace cvtocc {

void validate_bevformer_config(const ModelConfig& cfg, const GridConfig& grid_cfg) {
  const VoxelGrid grid(grid_cfg);
  const int64_t E = cfg.encoder.embed_dims, Z = grid.size_z();
  if (cfg.neck.out_channels != E) {
    throw usage_error("model.neck.out_channels (", cfg.neck.out_channels, ") must equal model.encoder.embed_dims (", E, ")");
  }
  if (cfg.encoder.num_levels != cfg.neck.num_outs) {
    throw usage_error("model.encoder.num_levels (", cfg.encoder.num_levels, ") must equal model.neck.num_outs (",
                      cfg.neck.num_outs, ")");
  }
  if (cfg.neck.num_outs < static_cast<int64_t>(cfg.backbone.out_indices.size())) {
    throw usage_error("model.neck.num_outs (", cfg.neck.num_outs, ") is below the ", cfg.backbone.out_indices.size(),
                      " backbone outputs");
  }
  const bool volume_fusion = cfg.fusion.kind == FusionKind::CostVolume || cfg.fusion.kind == FusionKind::WarpConcat;
  if (volume_fusion && E % Z != 0) {
    throw usage_error("model.encoder.embed_dims (", E, ") must be divisible by the grid's ", Z, " height voxels for ",
                      enum_name(cfg.fusion.kind, fusion_kind_names()), " fusion");
  }
  if (cfg.decoder.kind == DecoderKind::Conv && (E * cfg.decoder.pillar_h) % Z != 0) {
    throw usage_error("model.decoder.pillar_h: embed_dims x pillar_h (", E * cfg.decoder.pillar_h,
                      ") must be divisible by the grid's ", Z, " height voxels");
  }
  if (cfg.decoder.kind == DecoderKind::Mlp && cfg.decoder.mlp_out % Z != 0) {
    throw usage_error("model.decoder.mlp_out (", cfg.decoder.mlp_out, ") must be divisible by the grid's ", Z,
                      " height voxels");
  }
}

OccupancyTransformerImpl::OccupancyTransformerImpl(const ModelConfig& cfg, const GridConfig& grid_cfg) {
  const VoxelGrid grid(grid_cfg);
  const int64_t E = cfg.encoder.embed_dims, Z = grid.size_z();
  level_embeds = register_parameter("level_embeds", torch::randn({cfg.encoder.num_levels, E}));
  cams_embeds = register_parameter("cams_embeds", torch::randn({cfg.num_cameras, E}));
  can_bus_mlp = register_module("can_bus_mlp", torch::nn::Sequential());
  can_bus_mlp->push_back("0", torch::nn::Linear(18, E / 2));
  can_bus_mlp->push_back("1", torch::nn::ReLU());
  can_bus_mlp->push_back("2", torch::nn::Linear(E / 2, E));
  can_bus_mlp->push_back("3", torch::nn::ReLU());
  can_bus_mlp->push_back("norm", torch::nn::LayerNorm(torch::nn::LayerNormOptions({E})));
  encoder = register_module("encoder", BEVEncoder(cfg.encoder, cfg.num_cameras,
                                                  cfg.fusion.kind == FusionKind::TemporalSelfAttention));
  if (cfg.fusion.kind == FusionKind::CostVolume) {
    CostVolumeOptions o;
    o.grid = grid_cfg;
    o.channels = E / Z;
    o.slots = cfg.fusion.slots;
    o.scales = cfg.fusion.scales;
    o.plan = cfg.fusion.temporal_net_plan;
    costvolume = register_module("costvolume", CostVolumeFusion(o));
  } else if (cfg.fusion.kind == FusionKind::WarpConcat) {
    WarpConcatOptions o;
    o.grid = grid_cfg;
    o.channels = E / Z;
    o.slots = cfg.fusion.slots;
    o.strict_range_mask = cfg.fusion.strict_range_mask;
    concatconv = register_module("concatconv", WarpConcatFusion(o));
  }
  occupancy_decoder = OccupancyDecoder(E, Z, cfg.num_classes, cfg.decoder);
  if (occupancy_decoder->conv_decoder) {
    register_module("decoder", occupancy_decoder->conv_decoder);
  } else {
    register_module("decoder", occupancy_decoder->mlp_decoder);
  }
  register_module("predicter", occupancy_decoder->predicter);
}

OccupancyHeadImpl::OccupancyHeadImpl(const ModelConfig& cfg, const GridConfig& grid_cfg) {
  const VoxelGrid grid(grid_cfg);
  const int64_t E = cfg.encoder.embed_dims;
  bev_embedding = register_module("bev_embedding", torch::nn::Embedding(grid.num_bev_cells(), E));
  positional_encoding = register_module(
      "positional_encoding",
      LearnedPositionalEncoding(E, grid.size_y(), grid.size_x(),
                                cfg.positional_encoding == PositionalEncodingKind::Learned3d ? cfg.positional_height_rows : 0));
  transformer = register_module("transformer", OccupancyTransformer(cfg, grid_cfg));
}

OccupancyNetworkImpl::OccupancyNetworkImpl(const ModelConfig& cfg, const GridConfig& grid_cfg)
    : cfg_(cfg),
      grid_((require_model_type(cfg, ModelType::BevFormer, "OccupancyNetwork"), validate_bevformer_config(cfg, grid_cfg),
             grid_cfg)) {
  img_backbone = register_module("img_backbone", ResNet(cfg.backbone));
  img_neck = register_module("img_neck", FPN(img_backbone->out_channels(), cfg.neck));
  pts_bbox_head = register_module("pts_bbox_head", OccupancyHead(cfg, grid_cfg));
  anchors_ = pillar_reference_points(grid_, cfg.encoder.num_points_in_pillar);
  ref_2d_ = bev_reference_points_2d(grid_.size_y(), grid_.size_x());
  const auto mesh = torch::meshgrid({grid_.axis_centres(1), grid_.axis_centres(0)}, "ij");  // (H, W): y, x
  bev_cells_ = torch::stack({mesh[1], mesh[0], torch::zeros_like(mesh[0]), torch::ones_like(mesh[0])}, -1).view({-1, 4});
  reset_parameters();
}

void OccupancyNetworkImpl::set_fast_paths(bool on) {
  if (pts_bbox_head->transformer->costvolume) {
    auto& cv = pts_bbox_head->transformer->costvolume;
    cv->set_split_history(on);
    cv->set_head_mode(on ? CostVolumeHead::Auto : CostVolumeHead::Materialised);
  }
  img_backbone->set_fold_norm(on);
  fast_paths_ = on;
  for (const auto& m : modules(false)) {
    if (auto* sca = m->as<SpatialCrossAttentionImpl>()) sca->set_fast_path(on);
    if (auto* conv = m->as<ConvModule3dImpl>()) {
      conv->set_fused_depth_sum(on);
      conv->set_channels_last_slices(on);
      conv->set_fold_norm(on);
    }
    if (auto* conv = m->as<ConvModule2dImpl>()) conv->set_fold_norm(on);
  }
}

void OccupancyNetworkImpl::reset_parameters() {
  torch::NoGradGuard no_grad;
  auto& t = pts_bbox_head->transformer;
  for (auto& p : t->parameters()) {
    if (p.dim() > 1) torch::nn::init::xavier_uniform_(p);
  }
  t->encoder->reset_attention_parameters();
  t->level_embeds.normal_();
  t->cams_embeds.normal_();
}

std::vector<torch::Tensor> OccupancyNetworkImpl::image_features(const torch::Tensor& images) {
  TORCH_CHECK(images.dim() == 4 && images.size(1) == 3, "OccupancyNetwork: expected images (N_cam, 3, H, W), got ",
              images.sizes());
  TORCH_CHECK(images.size(0) % cfg_.num_cameras == 0, "OccupancyNetwork: expected a multiple of ", cfg_.num_cameras,
              " cameras, got ", images.size(0));
  // Without a gradient (inference, and training's history pass, which runs in train mode): backbone and neck in
  // the channels-last layout, which oneDNN's convolutions run at 2-7x the speed of NCHW on this machine (and the
  // stem on the history's 30 images in NCHW was the step's largest op: docs/performance.md §2, §6), the outputs
  // back in NCHW for the encoder. The same values up to the convolutions' summation order. Where a gradient flows
  // the backbone stays NCHW: channels-last forward and backward measured no faster there (§6).
  if (fast_paths_ && !torch::GradMode::is_enabled()) {
    auto outs = img_neck->forward(img_backbone->forward(images.contiguous(at::MemoryFormat::ChannelsLast)));
    for (auto& o : outs) o = o.contiguous();
    return outs;
  }
  return img_neck->forward(img_backbone->forward(images));
}

EncoderInputs OccupancyNetworkImpl::encoder_inputs(const std::vector<torch::Tensor>& features,
                                                   const torch::Tensor& ego2img, int64_t image_h, int64_t image_w) {
  auto& t = pts_bbox_head->transformer;
  const auto device = features.at(0).device();
  const int64_t cameras = ego2img.size(0), frames = cameras / cfg_.num_cameras;
  EncoderInputs in;
  std::vector<torch::Tensor> flat;
  std::vector<int64_t> shapes, starts;
  int64_t start = 0;
  const auto cams_embeds = frames == 1 ? t->cams_embeds : t->cams_embeds.repeat({frames, 1});  // frame-major
  for (size_t l = 0; l < features.size(); ++l) {
    const auto& f = features[l];  // (F·N, E, h, w)
    shapes.push_back(f.size(2));
    shapes.push_back(f.size(3));
    starts.push_back(start);
    start += f.size(2) * f.size(3);
    flat.push_back(f.flatten(2).transpose(1, 2) + cams_embeds.unsqueeze(1) +
                   t->level_embeds[static_cast<int64_t>(l)].view({1, 1, -1}));
  }
  in.value = torch::cat(flat, 1);  // (F·N, S, E)
  const auto i64 = torch::TensorOptions().dtype(torch::kInt64).device(device);
  in.spatial_shapes = torch::tensor(shapes, i64).view({-1, 2});
  in.level_start_index = torch::tensor(starts, i64);
  in.sampling = project_pillars(anchors_.to(device), ego2img.to(device), image_h, image_w);
  return in;
}

torch::Tensor OccupancyNetworkImpl::encode(const std::vector<torch::Tensor>& features, const torch::Tensor& ego2img,
                                           int64_t image_h, int64_t image_w, const torch::Tensor& prev_bev) {
  auto& t = pts_bbox_head->transformer;
  TORCH_CHECK(ego2img.dim() == 3 && ego2img.size(0) == cfg_.num_cameras, "OccupancyNetwork::encode: expected ego2img (",
              cfg_.num_cameras, ", 4, 4), got ", ego2img.sizes());
  auto in = encoder_inputs(features, ego2img, image_h, image_w);
  const auto bev_query = pts_bbox_head->bev_embedding->weight;
  if (cfg_.fusion.kind == FusionKind::TemporalSelfAttention) {
    const auto device = features.at(0).device();
    in.bev_pos = pts_bbox_head->positional_encoding->forward();
    in.ref_2d = ref_2d_.to(device);
    in.bev_h = grid_.size_y();
    in.bev_w = grid_.size_x();
    if (prev_bev.defined()) in.tsa_value = torch::stack({prev_bev, bev_query});
  }
  return t->encoder->forward(bev_query, in);
}

torch::Tensor OccupancyNetworkImpl::encode_frames(const std::vector<torch::Tensor>& features,
                                                  const torch::Tensor& ego2img, int64_t image_h, int64_t image_w) {
  TORCH_CHECK(cfg_.fusion.kind != FusionKind::TemporalSelfAttention,
              "OccupancyNetwork::encode_frames: temporal self-attention chains the frames; encode them one by one");
  TORCH_CHECK(ego2img.dim() == 4 && ego2img.size(1) == cfg_.num_cameras,
              "OccupancyNetwork::encode_frames: expected ego2img (F, ", cfg_.num_cameras, ", 4, 4), got ", ego2img.sizes());
  const int64_t F = ego2img.size(0);
  TORCH_CHECK(F > 0, "OccupancyNetwork::encode_frames: expected at least one frame");
  TORCH_CHECK(features.at(0).size(0) == F * cfg_.num_cameras, "OccupancyNetwork::encode_frames: expected maps of ",
              F * cfg_.num_cameras, " images, got ", features.at(0).size(0));
  const auto in = encoder_inputs(features, ego2img.reshape({F * cfg_.num_cameras, 4, 4}), image_h, image_w);
  const auto bev_query = pts_bbox_head->bev_embedding->weight;
  return pts_bbox_head->transformer->encoder->forward(bev_query.unsqueeze(0).expand({F, -1, -1}), in);
}

torch::Tensor OccupancyNetworkImpl::line_of_sight_origins(const torch::Tensor& ego2img, int64_t image_h,
                                                          int64_t image_w) const {
  const auto centres = grid_.centres().permute({2, 1, 0, 3}).reshape({-1, 3});  // (Z·Y·X, 3) in the op's order
  return viewing_camera_centres(ego2img, static_cast<double>(image_w), static_cast<double>(image_h), centres)
      .view({grid_.size_z(), grid_.size_y(), grid_.size_x(), 3});
}

FusionOutput OccupancyNetworkImpl::fuse(const torch::Tensor& bevs, const torch::Tensor& ego2global,
                                        const torch::Tensor& origins) {
  auto& t = pts_bbox_head->transformer;
  if (t->costvolume) return t->costvolume->forward(bevs, ego2global, origins);
  if (t->concatconv) return t->concatconv->forward(bevs, ego2global);
  FusionOutput out;
  out.bev = bevs[bevs.size(0) - 1];
  return out;
}

FusionOutput OccupancyNetworkImpl::fuse(const torch::Tensor& history, const torch::Tensor& current,
                                        const torch::Tensor& ego2global, const torch::Tensor& origins) {
  auto& t = pts_bbox_head->transformer;
  if (t->costvolume) return t->costvolume->forward(history, current, ego2global, origins);
  return fuse(torch::cat({history, current.unsqueeze(0)}), ego2global, origins);
}

torch::Tensor OccupancyNetworkImpl::decode(const torch::Tensor& bev) {
  return pts_bbox_head->transformer->occupancy_decoder->forward(bev, grid_.size_y(), grid_.size_x());
}

torch::Tensor OccupancyNetworkImpl::previous_bev_for_tsa(const torch::Tensor& prev_bev,
                                                         const torch::Tensor& prev_ego2global,
                                                         const torch::Tensor& ego2global) {
  if (!cfg_.fusion.align_previous_bev) return prev_bev;
  // Each current cell centre (z = 0) mapped into the previous frame by inv(P_prev)·P_t, sampled bilinearly.
  const int64_t H = grid_.size_y(), W = grid_.size_x(), E = prev_bev.size(1);
  const auto rel = relative_transforms(torch::stack({prev_ego2global, ego2global}).to(torch::kFloat64))[0];
  const auto warped = torch::matmul(bev_cells_, rel.t()).slice(1, 0, 3);  // (Q, 3)
  const auto g = grid_.normalize(warped).to(prev_bev.scalar_type()).slice(1, 0, 2).view({1, H, W, 2});
  const auto img = prev_bev.view({H, W, E}).permute({2, 0, 1}).unsqueeze(0);
  namespace F = torch::nn::functional;
  const auto out = F::grid_sample(img, g.to(prev_bev.device()),
                                  F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false));
  return out[0].permute({1, 2, 0}).reshape({H * W, E});
}


torch::Tensor OccupancyNetworkImpl::previous_bev(const std::vector<torch::Tensor>& features,
                                                 const torch::Tensor& ego2img, int64_t image_h, int64_t image_w,
                                                 const torch::Tensor& history_bevs, const torch::Tensor& ego2global) {
  const bool has_history = history_bevs.defined() && history_bevs.size(0) > 0;
  if (!has_history || cfg_.fusion.kind != FusionKind::TemporalSelfAttention) return {};
  if (cfg_.fusion.history_source == HistorySource::CurrentCopies) {
    // The control: the previous BEV is this frame's own BEV encoded without one, at this frame's pose (no warp),
    // detached and in eval mode as the real previous BEV is (training_history).
    torch::NoGradGuard no_grad;
    const bool was_training = is_training();
    eval();
    auto own = encode(features, ego2img, image_h, image_w, {});
    train(was_training);
    return own;
  }
  const int64_t T = ego2global.size(0);
  return previous_bev_for_tsa(history_bevs[T - 2], ego2global[T - 2], ego2global[T - 1]);
}

torch::Tensor OccupancyNetworkImpl::history_bev(const torch::Tensor& images, const torch::Tensor& ego2img,
                                                int64_t image_h, int64_t image_w, const torch::Tensor& history_bevs,
                                                const torch::Tensor& ego2global) {
  const auto features = image_features(images);
  return encode(features, ego2img, image_h, image_w,
                previous_bev(features, ego2img, image_h, image_w, history_bevs, ego2global));
}

NetworkOutput OccupancyNetworkImpl::forward(const torch::Tensor& images, const torch::Tensor& ego2img, int64_t image_h,
                                            int64_t image_w, const torch::Tensor& history_bevs,
                                            const torch::Tensor& ego2global) {
  StageClock clock(stage_timing_, device());
  const auto features = image_features(images);
  const double backbone_seconds = clock.lap();
  NetworkOutput out = forward_features(features, ego2img, image_h, image_w, history_bevs, ego2global);
  if (stage_timing_) out.stage_seconds.insert(out.stage_seconds.begin(), {"backbone+neck", backbone_seconds});
  return out;
}

NetworkOutput OccupancyNetworkImpl::forward_features(const std::vector<torch::Tensor>& features,
                                                     const torch::Tensor& ego2img, int64_t image_h, int64_t image_w,
                                                     const torch::Tensor& history_bevs,
                                                     const torch::Tensor& ego2global) {
  const bool has_history = history_bevs.defined() && history_bevs.size(0) > 0;
  if (has_history) {
    TORCH_CHECK(ego2global.defined() && ego2global.size(0) == history_bevs.size(0) + 1,
                "OccupancyNetwork: expected ego2global for ", history_bevs.size(0) + 1, " frames, got ",
                ego2global.defined() ? ego2global.size(0) : 0);
  }
  NetworkOutput out;
  StageClock clock(stage_timing_, device());
  const auto prev = previous_bev(features, ego2img, image_h, image_w, history_bevs, ego2global);
  out.bev = encode(features, ego2img, image_h, image_w, prev);
  clock.lap(out, "encoder");
  if (has_history && (cfg_.fusion.kind == FusionKind::CostVolume || cfg_.fusion.kind == FusionKind::WarpConcat)) {
    torch::Tensor origins;
    if (cfg_.fusion.kind == FusionKind::CostVolume && cfg_.fusion.line_of_sight == LineOfSight::CameraCentre) {
      origins = line_of_sight_origins(ego2img, image_h, image_w);
    }
    const int64_t T = history_bevs.size(0) + 1;
    auto history = history_bevs;  // (T − 1, Q, E) oldest first; the current BEV follows
    auto poses = ego2global;
    if (cfg_.fusion.history_source == HistorySource::CurrentCopies) {
      // The control: every slot that holds a history frame holds the current BEV and pose instead, detached as
      // the real history is (it comes from a no-grad pass), so only the content of the slots differs.
      history = out.bev.detach().unsqueeze(0).repeat({T - 1, 1, 1});
      poses = ego2global[T - 1].unsqueeze(0).expand({T, 4, 4}).contiguous();
    }
    auto fused = fuse(history, out.bev, poses, origins);
    out.fused_bev = fused.bev;
    out.refine_logits = fused.refine_logits;
  } else {
    out.fused_bev = out.bev;
  }
  clock.lap(out, "temporal_fusion");
  out.logits = decode(out.fused_bev);
  clock.lap(out, "decoder");
  return out;
}

std::vector<std::pair<std::string, int64_t>> OccupancyNetworkImpl::macs_per_stage(int64_t image_h,
                                                                                  int64_t image_w) const {
  std::vector<std::pair<std::string, int64_t>> out;
  const int64_t N = cfg_.num_cameras;
  out.emplace_back("backbone", N * img_backbone->macs(image_h, image_w));
  // Feature-map sizes: the backbone's, then /2 per extra FPN level.
  const auto sizes = img_backbone->out_sizes(image_h, image_w);
  int64_t h = sizes.back().first, w = sizes.back().second;
  out.emplace_back("neck", N * img_neck->macs(sizes));
  int64_t S = 0;
  for (const auto& [a, b] : sizes) S += a * b;
  for (int64_t l = static_cast<int64_t>(sizes.size()); l < cfg_.neck.num_outs; ++l) {
    h = (h - 1) / 2 + 1;
    w = (w - 1) / 2 + 1;
    S += h * w;
  }
  const int64_t Q = grid_.num_bev_cells();
  const auto& t = pts_bbox_head->transformer;
  out.emplace_back("encoder", t->encoder->macs(Q, N, S));
  int64_t fusion = 0;
  const int64_t V = grid_.num_voxels();
  for (const auto& m : t->modules(false)) {
    if (const auto* c = m->as<torch::nn::Conv3dImpl>()) fusion += c->weight.numel() * V;
  }
  if (t->costvolume) {
    fusion += cfg_.fusion.slots * static_cast<int64_t>(t->costvolume->scales().size()) *
              (cfg_.encoder.embed_dims / grid_.size_z()) * V * 8;  // trilinear taps
  }
  out.emplace_back("temporal_fusion", fusion);
  out.emplace_back("decoder", t->occupancy_decoder->macs(grid_.size_y(), grid_.size_x()));
  return out;
}

LayerMacsList OccupancyNetworkImpl::layer_macs(int64_t image_h, int64_t image_w) const {
  LayerMacsList out;
  const int64_t N = cfg_.num_cameras;
  for (auto l : img_backbone->layer_macs(image_h, image_w)) {
    l.macs *= N;
    out.push_back(l);
  }
  out.push_back({FPNImpl::scope(), N * img_neck->macs(img_backbone->out_sizes(image_h, image_w))});
  int64_t encoder = 0, decoder = 0;
  for (const auto& [name, macs] : macs_per_stage(image_h, image_w)) {
    if (name == "encoder") encoder = macs;
    if (name == "decoder") decoder = macs;
  }
  const int64_t layers = cfg_.encoder.num_layers;
  for (int64_t i = 0; i < layers; ++i) out.push_back({BEVEncoderImpl::layer_range(i), encoder / layers});
  if (const auto& cv = pts_bbox_head->transformer->costvolume) {
    for (const auto& l : cv->resnet->layer_macs(grid_.num_voxels())) out.push_back(l);
  }
  out.push_back({OccupancyDecoderImpl::scope(), decoder});
  return out;
}

// ---- OccupancyModel ---------------------------------------------------------------------------------------------

namespace {
// The single-frame model keeps no history whatever the offsets say.
BevHistoryOptions history_options(const ModelConfig& cfg, const StreamOptions& options) {
  BevHistoryOptions o = options;
  if (cfg.fusion.kind == FusionKind::None) o.offsets.clear();
  return o;
}

BevHistory& bev_history_of(StreamState& state) {
  auto* s = dynamic_cast<BevHistoryStream*>(&state);
  CVTOCC_INTERNAL_CHECK(s != nullptr, "OccupancyNetwork: the stream state is not a BEV history (another network's)");
  return s->history;
}
}  // namespace

std::unique_ptr<StreamState> OccupancyNetworkImpl::new_stream(const StreamOptions& options) const {
  return std::make_unique<BevHistoryStream>(history_options(cfg_, options));
}

int64_t OccupancyNetworkImpl::stream_length(const StreamOptions& options) const {
  return BevHistory(history_options(cfg_, options)).capacity();
}

std::unique_ptr<StreamState> OccupancyNetworkImpl::random_stream(const StreamOptions& options,
                                                                 const torch::Tensor& poses_before,
                                                                 const torch::Tensor& /*ego2img*/, int64_t /*image_h*/,
                                                                 int64_t /*image_w*/) const {
  auto state = std::make_unique<BevHistoryStream>(history_options(cfg_, options));
  BevHistory& h = state->history;
  const int64_t L = poses_before.defined() ? poses_before.size(0) : 0;
  TORCH_CHECK(L <= h.capacity(), "OccupancyNetwork::random_stream: ", L, " frames for a history of ", h.capacity());
  h.begin_frame("");  // an unnamed stream: frames of scene "" continue it
  const auto opts = torch::TensorOptions().dtype(torch::kFloat32).device(device());
  const std::vector<int64_t> shape{num_queries(), cfg_.encoder.embed_dims};
  const auto unread = torch::zeros(shape, opts);
  const std::set<int64_t> read(options.offsets.begin(), options.offsets.end());
  for (int64_t i = 0; i < L; ++i) {  // oldest first: entry i is L − i frames before the next frame
    h.push(read.count(L - i) ? torch::randn(shape, opts) * 0.1 : unread, poses_before[i]);
  }
  return state;
}

NetworkOutput OccupancyNetworkImpl::stream_step(const StreamFrame& frame, StreamState& state, HistoryAblation ablation,
                                                const StreamFrame* donor, StreamState* /*donor_state*/) {
  BevHistory& history = bev_history_of(state);
  if (cfg_.fusion.kind == FusionKind::None) ablation = HistoryAblation::Frames;  // nothing to ablate
  const bool shuffled = ablation == HistoryAblation::Shuffled;
  TORCH_CHECK(!shuffled || donor != nullptr, "OccupancyNetwork::stream_step: the ablation `shuffled` needs a donor frame");
  const auto dev = device();
  history.begin_frame(frame.scene);
  // Poses and camera matrices stay on the host (core/device.h); the images and the BEVs live on the device.
  const auto ego2global = frame.ego2global.to(torch::kCPU, torch::kFloat64);
  const auto ego2img = frame.ego2img.to(torch::kCPU);
  const auto sel = history.select(ego2global, {num_queries(), cfg_.encoder.embed_dims},
                                  torch::TensorOptions().dtype(torch::kFloat32).device(dev));
  // An oracle-history model keeps each frame's labels as its BEV (the donor's under `shuffled`, the current
  // frame's in every slot under `copies`).
  const bool oracle = cfg_.fusion.history_source == HistorySource::OracleLabels;
  const auto oracle_bev = [&](const StreamFrame& f) {
    if (!f.semantics.defined()) {
      throw usage_error("model.fusion.history_source=oracle_labels: scene ", f.scene,
                        " has a frame without labels (the oracle history is the labels of every frame)");
    }
    return oracle_history_bev(f.semantics, cfg_.encoder.embed_dims, cfg_.num_classes - 1).to(dev);
  };
  const bool copies = ablation == HistoryAblation::Copies;
  NetworkOutput out;
  if (copies && oracle) {
    const int64_t n = std::max<int64_t>(sel.size(), 1);
    out = forward(frame.images.to(dev), ego2img, frame.image_h, frame.image_w,
                  oracle_bev(frame).unsqueeze(0).repeat({n, 1, 1}), ego2global.unsqueeze(0).repeat({n + 1, 1, 1}));
  } else {
    // `copies`: the slots hold the current frame for this pass (the network's own setting restored after).
    const HistorySource source = cfg_.fusion.history_source;
    if (copies) cfg_.fusion.history_source = HistorySource::CurrentCopies;
    try {
      out = forward(frame.images.to(dev), ego2img, frame.image_h, frame.image_w, sel.bevs, sel.ego2global);
    } catch (...) {
      cfg_.fusion.history_source = source;
      throw;
    }
    cfg_.fusion.history_source = source;
  }
  if (shuffled) {
    // The history keeps the donor's BEVs at this scene's poses; temporal self-attention's chain runs through
    // them (the donor frame's previous BEV is the one this frame was given).
    history.push(oracle ? oracle_bev(*donor)
                        : history_bev(donor->images.to(dev), donor->ego2img.to(torch::kCPU), donor->image_h,
                                      donor->image_w, sel.bevs, sel.ego2global),
                 ego2global);
  } else if (ablation != HistoryAblation::None) {
    history.push(oracle ? oracle_bev(frame) : out.bev, ego2global);
  }
  out.history_frames = sel.size();
  return out;
}

NetworkOutput OccupancyNetworkImpl::train_forward(const TrainingQueue& queue, StreamState* /*state*/,
                                                  double* history_seconds) {
  const auto start = std::chrono::steady_clock::now();
  const int64_t T = queue.images.size(0);
  const auto history = training_history(*this, queue.images, queue.ego2img, queue.ego2global, queue.prev_bev_exists,
                                         queue.image_h, queue.image_w, queue.queue_semantics);
  if (history_seconds) {
    synchronize(device());
    *history_seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  }
  auto out = forward(queue.images[T - 1], queue.ego2img[T - 1], queue.image_h, queue.image_w, history.bevs,
                     history.ego2global);
  out.history_frames = history.size();
  return out;
}

}  // namespace cvtocc
