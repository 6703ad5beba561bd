#include "cvtocc/models/solofusion_network.h"

#include "cvtocc/core/precision.h"

#include <set>

#include <torch/nn/functional/normalization.h>
#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/batchnorm.h>
#include <torch/nn/modules/conv.h>

#include "cvtocc/core/error.h"
#include "cvtocc/models/conv_module.h"
#include "cvtocc/models/stage_clock.h"

namespace cvtocc {

void SoloFusionConfig::visit(ConfigVisitor& v) {
  field(v, "view_transformer", view_transformer, "the LSS view transformer (depth bins, BEV width, depth branch)");
  field(v, "stereo", stereo, "the short-term stereo against t - prev_step");
  field(v, "neck_channels", neck_channels, "img_neck (SECONDFPN): output width per backbone stage");
  field(v, "neck_strides", neck_strides, "img_neck: upsample stride per backbone stage (0.25 = a stride-4 conv)");
  field(v, "stereo_neck_strides", stereo_neck_strides,
        "stereo_neck (SECONDFPN): upsample stride per backbone stage, to the stereo map's resolution");
  field(v, "stereo_neck_channels", stereo_neck_channels,
        "stereo_neck: width per backbone stage, then its final_conv (3x3 to half their sum, BN, ReLU, 1x1) to "
        "stereo.channels (the authors': [64, 64, 64, 64]); [] = stereo.channels split evenly over the stages, "
        "no final_conv (cvtocc's first build)");
  field(v, "pre_process_blocks", pre_process_blocks, "BasicBlocks of pre_process_net on the splatted BEV");
  field(v, "history_length", history_length, "BEVs the streaming history keeps (newest first)");
  field(v, "history_indices", history_indices, "the history entries fused (0 = the previous frame)");
  field(v, "time_step", time_step,
        "the time channel per frame of a fused map's age (history_cam_sweep_freq; the age counts from a scene's "
        "first frame, whose copies fill the history at age 0)");
  field(v, "fused_channels", fused_channels, "width of the fused BEV (history_keyframe_cat_conv)");
  field(v, "bev_encoder_blocks", bev_encoder_blocks, "img_bev_encoder_backbone: BasicBlocks per stage");
  field(v, "bev_encoder_channels", bev_encoder_channels, "img_bev_encoder_backbone: width per stage");
  field(v, "bev_encoder_strides", bev_encoder_strides,
        "img_bev_encoder_backbone: stride per stage (the spec gives only the widths; BEVDet's default)");
  field(v, "bev_encoder_output_ids", bev_encoder_output_ids,
        "the maps the BEV neck takes (backbone_output_ids): -1 the encoder's input (the fused BEV), i its stage i "
        "(the authors': [-1, 0, 1, 2]); [] = every stage");
  field(v, "bev_neck_channels", bev_neck_channels,
        "img_bev_encoder_neck (SECONDFPN back to the BEV's resolution): width per map it takes; their sum is the "
        "head's input (256 at paper scale)");
  v.check(!neck_channels.empty() && neck_channels.size() == neck_strides.size(), "neck_strides",
          "needs one stride per entry of neck_channels");
  v.check(stereo_neck_strides.size() == neck_channels.size(), "stereo_neck_strides",
          "needs one stride per backbone stage");
  if (stereo_neck_channels.empty()) {
    v.check(stereo.channels % static_cast<int64_t>(stereo_neck_strides.size()) == 0, "stereo.channels",
            "must split evenly over the stereo neck's stages (or give stereo_neck_channels)");
  } else {
    v.check(stereo_neck_channels.size() == stereo_neck_strides.size(), "stereo_neck_channels",
            "needs one width per stage of stereo_neck_strides");
    int64_t stereo_cat = 0;
    for (int64_t c : stereo_neck_channels) stereo_cat += c;
    v.check(stereo_cat >= 2, "stereo_neck_channels", "must sum to at least 2 (final_conv halves the sum)");
  }
  v.check(pre_process_blocks >= 1, "pre_process_blocks", "must be at least 1");
  v.check(history_length >= 1, "history_length", "must be at least 1");
  for (int64_t i : history_indices) {
    v.check(i >= 0 && i < history_length, "history_indices", "entries must lie in [0, history_length)");
  }
  v.check(stereo.prev_step <= history_length, "stereo.prev_step", "must not exceed history_length");
  v.check(fused_channels >= 1, "fused_channels", "must be positive");
  v.check(!bev_encoder_blocks.empty() && bev_encoder_blocks.size() == bev_encoder_channels.size() &&
              bev_encoder_blocks.size() == bev_encoder_strides.size(),
          "bev_encoder_blocks", "bev_encoder_blocks, _channels and _strides need one entry per stage");
  v.check(bev_neck_inputs().size() == bev_neck_channels.size(), "bev_neck_channels",
          "needs one width per map the BEV neck takes (bev_encoder_output_ids, or every stage)");
  for (int64_t id : bev_encoder_output_ids) {
    v.check(id >= -1 && id < static_cast<int64_t>(bev_encoder_blocks.size()), "bev_encoder_output_ids",
            "entries must be -1 (the input) or a stage of the BEV encoder");
  }
}

std::vector<int64_t> SoloFusionConfig::bev_neck_inputs() const {
  if (!bev_encoder_output_ids.empty()) return bev_encoder_output_ids;
  std::vector<int64_t> all;
  for (size_t i = 0; i < bev_encoder_blocks.size(); ++i) all.push_back(static_cast<int64_t>(i));
  return all;
}

namespace {
torch::nn::Sequential embed_net(int64_t c) {
  auto conv = [c] { return torch::nn::Conv2d(torch::nn::Conv2dOptions(c, c, 1).bias(false)); };
  auto bn = [c] { return torch::nn::BatchNorm2d(torch::nn::BatchNormOptions(c)); };
  return torch::nn::Sequential(conv(), bn(), torch::nn::ReLU(), conv(), bn(), torch::nn::ReLU());
}
}  // namespace

int64_t SoloFusionHistory::bytes() const {
  std::set<const void*> seen;
  int64_t total = 0;
  for (const auto* list : {&bevs, &bev_ego2global, &stereo_features, &stereo_ego2img, &stereo_ego2global}) {
    for (const auto& t : *list) {
      if (t.defined() && seen.insert(t.storage().data()).second) total += static_cast<int64_t>(t.storage().nbytes());
    }
  }
  return total;
}

SoloFusionNetworkImpl::SoloFusionNetworkImpl(const ModelConfig& model, const GridConfig& grid_cfg)
    : model_cfg_(model),
      cfg_(model.solofusion),
      grid_((require_model_type(model, ModelType::SoloFusion, "SoloFusionNetwork"),
             validate_solofusion_config(model, grid_cfg), grid_cfg)) {
  const SoloFusionConfig& cfg = cfg_;
  const VoxelGrid& grid = grid_;
  img_backbone = register_module("img_backbone", ResNet(model.backbone));
  const auto stage_channels = img_backbone->out_channels();
  TORCH_CHECK(stage_channels.size() == cfg.neck_channels.size(), "SoloFusion: model.backbone.out_indices gives ",
              stage_channels.size(), " maps, model.solofusion.neck_channels has ", cfg.neck_channels.size(), " entries");
  img_neck = register_module("img_neck", SecondFPN(stage_channels, cfg.neck_channels, cfg.neck_strides));
  if (cfg.stereo.enabled) {
    const bool final_conv = !cfg.stereo_neck_channels.empty();
    const auto widths = final_conv ? cfg.stereo_neck_channels
                                   : std::vector<int64_t>(stage_channels.size(),
                                                          cfg.stereo.channels / static_cast<int64_t>(stage_channels.size()));
    stereo_neck = register_module(
        "stereo_neck", SecondFPN(stage_channels, widths, cfg.stereo_neck_strides, final_conv ? cfg.stereo.channels : 0));
    stereo = register_module("stereo", ShortTermStereo(cfg.stereo));
  }
  img_view_transformer =
      register_module("img_view_transformer", LSSViewTransformer(img_neck->out_channels(), cfg.view_transformer, grid));
  const int64_t C = cfg.view_transformer.channels;
  pre_process_net = register_module("pre_process_net", BEVDetResNet(C, std::vector<int64_t>{cfg.pre_process_blocks},
                                                                    std::vector<int64_t>{C}, std::vector<int64_t>{1}));
  embed = register_module("embed", embed_net(C));
  history_fusion = register_module(
      "history_fusion", LongTermBevFusion(C, 1 + static_cast<int64_t>(cfg.history_indices.size()), cfg.fused_channels, cfg.time_step));
  img_bev_encoder_backbone = register_module(
      "img_bev_encoder_backbone",
      BEVDetResNet(cfg.fused_channels, cfg.bev_encoder_blocks, cfg.bev_encoder_channels, cfg.bev_encoder_strides));
  // Each map the neck takes goes back to the BEV's resolution: the input (−1) at stride 1, stage i at the product
  // of the strides up to it.
  std::vector<int64_t> cumulative;
  int64_t stride = 1;
  for (int64_t s : cfg.bev_encoder_strides) cumulative.push_back(stride *= s);
  std::vector<int64_t> neck_in;
  std::vector<double> up;
  for (int64_t id : cfg.bev_neck_inputs()) {
    neck_in.push_back(id < 0 ? cfg.fused_channels : cfg.bev_encoder_channels[static_cast<size_t>(id)]);
    up.push_back(id < 0 ? 1.0 : static_cast<double>(cumulative[static_cast<size_t>(id)]));
  }
  img_bev_encoder_neck = register_module("img_bev_encoder_neck", SecondFPN(neck_in, cfg.bev_neck_channels, up));
  TORCH_CHECK(grid.size_x() % stride == 0 && grid.size_y() % stride == 0, "SoloFusion: the BEV ", grid.size_x(), " x ",
              grid.size_y(), " is not divisible by the BEV encoder's total stride ", stride);
  pts_bbox_head = register_module(
      "pts_bbox_head",
      SoloOccupancyHead(img_bev_encoder_neck->out_channels(), grid.size_z(), model.num_classes, model.decoder));
}

torch::Tensor SoloFusionNetworkImpl::frustum_cells(const torch::Tensor& ego2img, int64_t h, int64_t w) {
  const auto e = ego2img.to(torch::kCPU, torch::kFloat64);
  if (!cells_.defined() || cells_.device() != device() || cells_.size(2) != h || cells_.size(3) != w ||
      cells_ego2img_.sizes() != e.sizes() || !torch::equal(cells_ego2img_, e)) {
    cells_ = img_view_transformer->frustum_cells(e, h, w).to(device());
    cells_ego2img_ = e.clone();
  }
  return cells_;
}

SoloFusionOutput SoloFusionNetworkImpl::forward(const torch::Tensor& images, const torch::Tensor& ego2img,
                                                int64_t image_h, int64_t image_w, const torch::Tensor& ego2global,
                                                const SoloFusionHistory& history) {
  namespace F = torch::nn::functional;
  TORCH_CHECK(images.dim() == 4 && images.size(1) == 3, "SoloFusion: expected images (N_cam, 3, H, W), got ",
              images.sizes());
  TORCH_CHECK(ego2global.sizes() == torch::IntArrayRef({4, 4}), "SoloFusion: expected ego2global (4, 4), got ",
              ego2global.sizes());
  const int64_t L = cfg_.history_length, P = cfg_.stereo.prev_step;
  if (!history.empty()) {
    TORCH_CHECK(static_cast<int64_t>(history.bevs.size()) == L && history.bev_ego2global.size() == history.bevs.size() &&
                    history.ages.size() == history.bevs.size(),
                "SoloFusion: expected a history of ", L, " BEVs with their poses and ages, got ", history.bevs.size(),
                " BEVs, ", history.bev_ego2global.size(), " poses, ", history.ages.size(), " ages");
    TORCH_CHECK(!cfg_.stereo.enabled || static_cast<int64_t>(history.stereo_features.size()) == P,
                "SoloFusion: expected a stereo history of ", P, " maps, got ", history.stereo_features.size());
  }
  SoloFusionOutput out;
  StageClock clock(stage_timing_, device());
  const auto host_pose = ego2global.to(torch::kCPU, torch::kFloat64);
  // Inference: the backbone in channels-last (oneDNN's fast layout here, docs/performance.md §2), its maps back
  // in NCHW for the necks; the same values up to the convolutions' summation order.
  const bool channels_last = fast_paths_ && !img_backbone->is_training() && !torch::GradMode::is_enabled();
  auto maps = img_backbone->forward(channels_last ? images.contiguous(at::MemoryFormat::ChannelsLast) : images);
  if (channels_last) {
    for (auto& m : maps) m = m.contiguous();
  }
  const auto [img, stereo_features] = necks(maps);  // (N, 512, h, w) at 1/16; 1/4
  out.stereo_features = stereo_features;
  clock.lap(out.network, "backbone+neck");

  const int64_t h = img.size(2), w = img.size(3);
  // The frustum and the stereo geometry place pixel centres by the configured strides: they must be the necks'.
  const int64_t ds = cfg_.view_transformer.downsample;
  TORCH_CHECK(h * ds == image_h && w * ds == image_w, "SoloFusion: the image neck's ", h, " x ", w, " map is not 1/",
              ds, " (model.solofusion.view_transformer.downsample) of the ", image_h, " x ", image_w, " image");
  if (cfg_.stereo.enabled) {
    const int64_t sd = cfg_.stereo.downsample;
    TORCH_CHECK(out.stereo_features.size(2) * sd == image_h && out.stereo_features.size(3) * sd == image_w,
                "SoloFusion: the stereo neck's ", out.stereo_features.size(2), " x ", out.stereo_features.size(3),
                " map is not 1/", sd, " (model.solofusion.stereo.downsample) of the ", image_h, " x ", image_w,
                " image");
  }
  const auto vt = img_view_transformer->forward(img, ego2img, image_h, image_w);
  auto logits = vt.depth_logits;
  if (cfg_.stereo.enabled) {
    const bool fresh = history.empty();
    const auto& prev_features = fresh ? out.stereo_features.detach() : history.stereo_features[static_cast<size_t>(P - 1)];
    const auto prev_ego2img = fresh ? ego2img : history.stereo_ego2img[static_cast<size_t>(P - 1)];
    const auto prev_pose = fresh ? host_pose : history.stereo_ego2global[static_cast<size_t>(P - 1)];
    const auto cur2prev = torch::matmul(torch::inverse(prev_pose), host_pose);
    logits = logits + stereo_logits(vt.depth_logits, out.stereo_features, ego2img, prev_features, prev_ego2img,
                                    cur2prev, image_h, image_w);
  }
  clock.lap(out.network, "depth+stereo");
  out.depth = torch::softmax(float32_input(logits), 1);  // a float32 island under autocast (core/precision.h)
  const auto bev = frame_bev(out.depth, vt.context, ego2img);  // (1, C, Y, X)
  out.bev = bev;
  clock.lap(out.network, "view_transformer");

  const auto K = cfg_.history_indices.size();
  torch::Tensor hist, poses;
  const std::vector<int64_t> ages = fused_ages(history);
  if (history.empty()) {
    hist = bev.detach().expand({static_cast<int64_t>(K), bev.size(1), bev.size(2), bev.size(3)});
    poses = host_pose.unsqueeze(0).expand({static_cast<int64_t>(K), 4, 4});
  } else {
    std::vector<torch::Tensor> b, p;
    for (int64_t i : cfg_.history_indices) {
      b.push_back(history.bevs[static_cast<size_t>(i)]);
      p.push_back(history.bev_ego2global[static_cast<size_t>(i)]);
    }
    hist = torch::cat(b, 0);
    poses = torch::stack(p);
  }
  const auto fused = fuse(bev, hist.contiguous(), poses, host_pose, ages);
  clock.lap(out.network, "temporal_fusion");
  const auto encoded = encode_bev(fused);
  clock.lap(out.network, "bev_encoder");
  out.network.logits = pts_bbox_head->forward(encoded);
  clock.lap(out.network, "decoder");
  out.network.bev = bev[0].flatten(1).t();
  out.network.fused_bev = fused[0].flatten(1).t();
  return out;
}

std::pair<torch::Tensor, torch::Tensor> SoloFusionNetworkImpl::necks(const std::vector<torch::Tensor>& maps) {
  namespace F = torch::nn::functional;
  const auto img = img_neck->forward(maps);
  if (!cfg_.stereo.enabled) return {img, torch::Tensor()};
  std::vector<torch::Tensor> detached;
  for (const auto& m : maps) detached.push_back(m.detach());
  return {img, F::normalize(stereo_neck->forward(detached), F::NormalizeFuncOptions().dim(1).eps(1e-5))};
}

torch::Tensor SoloFusionNetworkImpl::stereo_logits(const torch::Tensor& mono_logits, const torch::Tensor& stereo_features,
                                                   const torch::Tensor& ego2img, const torch::Tensor& prev_features,
                                                   const torch::Tensor& prev_ego2img, const torch::Tensor& cur2prev,
                                                   int64_t image_h, int64_t image_w) {
  TORCH_CHECK(stereo, "SoloFusion: the stereo is off (model.solofusion.stereo.enabled)");
  return stereo->forward(mono_logits, stereo_depths(), stereo_features, ego2img, prev_features, prev_ego2img, cur2prev,
                         image_h, image_w);
}

torch::Tensor SoloFusionNetworkImpl::frame_bev(const torch::Tensor& depth, const torch::Tensor& context,
                                               const torch::Tensor& ego2img) {
  const auto bev = img_view_transformer->splat(depth, context, frustum_cells(ego2img, depth.size(2), depth.size(3)));
  return embed->forward(pre_process_net->forward(bev.unsqueeze(0)).back());
}

torch::Tensor SoloFusionNetworkImpl::fuse(const torch::Tensor& bev, const torch::Tensor& history_bevs,
                                          const torch::Tensor& history_poses, const torch::Tensor& ego2global,
                                          const std::vector<int64_t>& ages) {
  return history_fusion->forward(bev, warp_bev_history(history_bevs, history_poses, ego2global, grid_), ages);
}

torch::Tensor SoloFusionNetworkImpl::encode_bev(const torch::Tensor& fused) {
  const auto stages = img_bev_encoder_backbone->forward(fused);
  std::vector<torch::Tensor> neck_inputs;
  for (int64_t id : cfg_.bev_neck_inputs()) neck_inputs.push_back(id < 0 ? fused : stages[static_cast<size_t>(id)]);
  return img_bev_encoder_neck->forward(neck_inputs);
}

SoloFusionHistory SoloFusionNetworkImpl::random_history(const torch::Tensor& poses_before, const torch::Tensor& ego2img,
                                                        int64_t image_h, int64_t image_w) const {
  const int64_t L = cfg_.history_length, N = ego2img.size(0), C = cfg_.view_transformer.channels;
  TORCH_CHECK(poses_before.dim() == 3 && poses_before.size(0) == L, "SoloFusion: random_history needs the ", L,
              " earlier poses, got ", poses_before.sizes());
  const auto dev = device();
  const int64_t s = cfg_.stereo.downsample;
  SoloFusionHistory h;  // of scene "": an unnamed stream
  for (int64_t i = 0; i < L; ++i) {
    const auto pose = poses_before[L - 1 - i].to(torch::kCPU, torch::kFloat64).clone();
    h.bevs.push_back((torch::randn({1, C, grid_.size_y(), grid_.size_x()}) * 0.1).to(dev));
    h.bev_ego2global.push_back(pose);
    h.ages.push_back(i);
    if (cfg_.stereo.enabled && i < cfg_.stereo.prev_step) {
      namespace F = torch::nn::functional;
      h.stereo_features.push_back(F::normalize(torch::randn({N, cfg_.stereo.channels, image_h / s, image_w / s}),
                                               F::NormalizeFuncOptions().dim(1))
                                      .to(dev));
      h.stereo_ego2img.push_back(ego2img.to(torch::kCPU, torch::kFloat64).clone());
      h.stereo_ego2global.push_back(pose);
    }
  }
  return h;
}

std::vector<int64_t> SoloFusionNetworkImpl::fused_ages(const SoloFusionHistory& history) const {
  std::vector<int64_t> ages;
  for (int64_t i : cfg_.history_indices) {
    // A new scene fuses copies of its first frame at age 0; otherwise an entry is one frame older than it was
    // when stored (ages count from the newest entry, the previous frame).
    ages.push_back(history.empty() ? 0 : history.ages.at(static_cast<size_t>(i)) + 1);
  }
  return ages;
}

torch::Tensor SoloFusionNetworkImpl::stereo_depths() const {
  const auto& b = cfg_.view_transformer.depth_bins;
  return img_view_transformer->bin_depths() + b[2] / 2.0;  // the bins' centres (the authors' "center them")
}

SoloFusionHistory SoloFusionNetworkImpl::advance(const SoloFusionHistory& before, const SoloFusionOutput& frame,
                                                 const torch::Tensor& ego2img, const torch::Tensor& ego2global,
                                                 const std::string& scene, int64_t frame_index) const {
  // A stream's state is kept in the parameters' type: a frame computed under bfloat16 autocast (the training
  // option, core/precision.h) leaves float32 state, as a float32 step does, for the checkpoints, the ranks'
  // exchange of stream heads (float32 buffers) and the next frame.
  const auto type = img_view_transformer->featnet->weight.scalar_type();  // as device() finds the device
  const auto bev = frame.bev.detach().to(type);
  const auto pose = ego2global.to(torch::kCPU, torch::kFloat64).clone();
  const auto e = ego2img.to(torch::kCPU, torch::kFloat64).clone();
  const auto L = static_cast<size_t>(cfg_.history_length), P = static_cast<size_t>(cfg_.stereo.prev_step);
  SoloFusionHistory h;
  h.scene = scene;
  h.frame_index = frame_index;
  const bool fresh = !before.continued_by(scene, frame_index);
  auto push = [fresh](std::vector<torch::Tensor>& dst, const std::vector<torch::Tensor>& src, const torch::Tensor& x,
                      size_t n) {
    dst.push_back(x);
    for (size_t i = 1; i < n; ++i) dst.push_back(fresh ? x : src[i - 1]);
  };
  push(h.bevs, before.bevs, bev, L);
  push(h.bev_ego2global, before.bev_ego2global, pose, L);
  // The new entry is age 0; the others age by a frame (a new scene's copies of this frame are all age 0).
  h.ages.push_back(0);
  for (size_t i = 1; i < L; ++i) h.ages.push_back(fresh ? 0 : before.ages.at(i - 1) + 1);
  if (cfg_.stereo.enabled) {
    push(h.stereo_features, before.stereo_features, frame.stereo_features.detach().to(type), P);
    push(h.stereo_ego2img, before.stereo_ego2img, e, P);
    push(h.stereo_ego2global, before.stereo_ego2global, pose, P);
  }
  return h;
}

std::vector<std::pair<std::string, int64_t>> SoloFusionNetworkImpl::macs_per_stage(int64_t image_h,
                                                                                   int64_t image_w) const {
  const int64_t N = model_cfg_.num_cameras;
  std::vector<std::pair<std::string, int64_t>> out;
  const auto sizes = img_backbone->out_sizes(image_h, image_w);
  out.emplace_back("backbone", N * img_backbone->macs(image_h, image_w));
  out.emplace_back("neck", N * (img_neck->macs(sizes) + (stereo_neck ? stereo_neck->macs(sizes) : 0)));
  const int64_t ds = cfg_.view_transformer.downsample;
  const int64_t h = image_h / ds, w = image_w / ds, X = grid_.size_x(), Y = grid_.size_y();
  int64_t vt = N * img_view_transformer->macs(h, w) + pre_process_net->macs(Y, X);
  for (const auto& p : embed->parameters()) if (p.dim() == 4) vt += X * Y * p.numel();
  out.emplace_back("view_transformer", vt);
  if (stereo) {
    const int64_t s = cfg_.stereo.downsample;
    // The similarity net, and the correlation's multiply-adds: one per channel, hypothesis, pixel and camera pair.
    out.emplace_back("stereo", stereo->macs(image_h / s, image_w / s, N) +
                                   N * N * cfg_.stereo.hypotheses * (image_h / s) * (image_w / s) * cfg_.stereo.channels);
  }
  out.emplace_back("temporal_fusion", history_fusion->macs(Y, X));
  std::vector<std::pair<int64_t, int64_t>> stage_sizes, bev_sizes;
  int64_t by = Y, bx = X;
  for (int64_t s : cfg_.bev_encoder_strides) {
    by /= s;
    bx /= s;
    stage_sizes.emplace_back(by, bx);
  }
  for (int64_t id : cfg_.bev_neck_inputs()) {
    bev_sizes.push_back(id < 0 ? std::make_pair(Y, X) : stage_sizes[static_cast<size_t>(id)]);
  }
  out.emplace_back("bev_encoder", img_bev_encoder_backbone->macs(Y, X) + img_bev_encoder_neck->macs(bev_sizes));
  out.emplace_back("decoder", pts_bbox_head->macs(Y, X));
  return out;
}

void validate_solofusion_config(const ModelConfig& cfg, const GridConfig& grid_cfg) {
  const VoxelGrid grid(grid_cfg);
  const int64_t Z = grid.size_z();
  if (cfg.backbone.out_indices.size() != cfg.solofusion.neck_channels.size()) {
    throw usage_error("model.backbone.out_indices (", cfg.backbone.out_indices.size(),
                      " maps) must give one map per entry of model.solofusion.neck_channels (",
                      cfg.solofusion.neck_channels.size(), ")");
  }
  if (cfg.decoder.kind != DecoderKind::Conv) throw usage_error("model.decoder.kind must be conv for solofusion");
  int64_t head = 0;
  for (int64_t c : cfg.solofusion.bev_neck_channels) head += c;
  if ((head * cfg.decoder.pillar_h) % Z != 0) {
    throw usage_error("model.decoder.pillar_h: the head's width ", head, " x pillar_h must be divisible by the grid's ",
                      Z, " height voxels");
  }
  int64_t stride = 1;
  for (int64_t s : cfg.solofusion.bev_encoder_strides) stride *= s;
  if (grid.size_x() % stride != 0 || grid.size_y() % stride != 0) {
    throw usage_error("model.solofusion.bev_encoder_strides: the BEV ", grid.size_x(), " x ", grid.size_y(),
                      " is not divisible by their product ", stride);
  }
}

// ---- OccupancyModel ---------------------------------------------------------------------------------------------

namespace {
SoloFusionHistory& solofusion_history_of(StreamState& state) {
  auto* h = dynamic_cast<SoloFusionHistory*>(&state);
  CVTOCC_INTERNAL_CHECK(h != nullptr, "SoloFusionNetwork: the stream state is not a SOLOFusion history (another network's)");
  return *h;
}

// The `shuffled` history: the donor stream's BEVs and stereo features with this stream's poses and ages.
SoloFusionHistory posed_like(const SoloFusionHistory& content, const SoloFusionHistory& poses) {
  CVTOCC_INTERNAL_CHECK(content.bevs.size() == poses.bevs.size() &&
                            content.stereo_features.size() == poses.stereo_features.size(),
                        "SoloFusionNetwork: the donor stream holds ", content.bevs.size(), " BEVs and ",
                        content.stereo_features.size(), " stereo maps against ", poses.bevs.size(), " and ",
                        poses.stereo_features.size());
  SoloFusionHistory out = content;
  out.bev_ego2global = poses.bev_ego2global;
  out.ages = poses.ages;
  out.stereo_ego2global = poses.stereo_ego2global;
  out.stereo_ego2img = poses.stereo_ego2img;
  out.scene = poses.scene;
  out.frame_index = poses.frame_index;
  return out;
}
}  // namespace

void SoloFusionNetworkImpl::set_fast_paths(bool on) {
  fast_paths_ = on;
  img_backbone->set_fold_norm(on);
  for (const auto& m : modules(false)) {
    if (auto* conv = m->as<ConvModule3dImpl>()) {
      conv->set_fused_depth_sum(on);
      conv->set_channels_last_slices(on);
      conv->set_fold_norm(on);
    }
    if (auto* conv = m->as<ConvModule2dImpl>()) conv->set_fold_norm(on);
  }
}

std::unique_ptr<StreamState> SoloFusionNetworkImpl::new_stream(const StreamOptions& /*options*/) const {
  return std::make_unique<SoloFusionHistory>();
}

std::unique_ptr<StreamState> SoloFusionNetworkImpl::random_stream(const StreamOptions& /*options*/,
                                                                  const torch::Tensor& poses_before,
                                                                  const torch::Tensor& ego2img, int64_t image_h,
                                                                  int64_t image_w) const {
  if (!poses_before.defined() || poses_before.size(0) == 0) return std::make_unique<SoloFusionHistory>();
  return std::make_unique<SoloFusionHistory>(random_history(poses_before, ego2img, image_h, image_w));
}

NetworkOutput SoloFusionNetworkImpl::stream_step(const StreamFrame& frame, StreamState& state,
                                                 HistoryAblation ablation, const StreamFrame* donor,
                                                 StreamState* donor_state) {
  SoloFusionHistory& stream = solofusion_history_of(state);
  const bool shuffled = ablation == HistoryAblation::Shuffled;
  TORCH_CHECK(!shuffled || (donor != nullptr && donor_state != nullptr),
              "SoloFusionNetwork::stream_step: the ablation `shuffled` needs a donor frame and the donor's stream");
  SoloFusionHistory* donor_stream = donor_state ? &solofusion_history_of(*donor_state) : nullptr;
  // A new scene refills the history with the frame's copies; `copies` and `none` make every frame a first frame.
  if (!stream.continued_by(frame.scene, frame.frame_index) || ablation == HistoryAblation::Copies ||
      ablation == HistoryAblation::None) {
    stream.clear();
    if (donor_stream) donor_stream->clear();
  }
  const int64_t fused = stream.empty() ? 0 : static_cast<int64_t>(cfg_.history_indices.size());
  const auto dev = device();
  auto out = forward(frame.images.to(dev), frame.ego2img.to(torch::kCPU), frame.image_h, frame.image_w,
                     frame.ego2global, shuffled ? posed_like(*donor_stream, stream) : stream);
  stream = advance(stream, out, frame.ego2img, frame.ego2global, frame.scene, frame.frame_index);
  if (shuffled) {
    // The donor scene streams on its own frames and poses (its BEVs are right for its own scene), under this
    // stream's scene and frame so that both restart together.
    auto own = forward(donor->images.to(dev), donor->ego2img.to(torch::kCPU), donor->image_h, donor->image_w,
                       donor->ego2global, *donor_stream);
    *donor_stream = advance(*donor_stream, own, donor->ego2img, donor->ego2global, frame.scene, frame.frame_index);
  }
  out.network.history_frames = fused;
  return std::move(out.network);
}

NetworkOutput SoloFusionNetworkImpl::train_forward(const TrainingQueue& queue, StreamState* state,
                                                   double* history_seconds) {
  TORCH_CHECK(state != nullptr && queue.images.size(0) == 1,
              "SoloFusionNetwork::train_forward: one frame (T = 1) of a stream, with that stream's history");
  SoloFusionHistory& stream = solofusion_history_of(*state);
  if (!stream.continued_by(queue.scene, queue.frame_index)) stream.clear();
  if (history_seconds) *history_seconds = 0.0;  // the history is the stream's state: no pass of its own
  const int64_t fused = stream.empty() ? 0 : static_cast<int64_t>(cfg_.history_indices.size());
  auto frame = forward(queue.images[0], queue.ego2img[0], queue.image_h, queue.image_w, queue.ego2global[0], stream);
  stream = advance(stream, frame, queue.ego2img[0], queue.ego2global[0], queue.scene, queue.frame_index);
  frame.network.history_frames = fused;
  return std::move(frame.network);
}

}  // namespace cvtocc
