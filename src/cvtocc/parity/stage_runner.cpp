#include "cvtocc/parity/stage_runner.h"

#include <algorithm>
#include <functional>
#include <map>

#include <torch/nn/functional/normalization.h>

#include "cvtocc/core/error.h"
#include "cvtocc/losses/occupancy_losses.h"
#include "cvtocc/models/occupancy_network.h"
#include "cvtocc/models/solofusion_network.h"
#include "cvtocc/models/state_dict.h"

namespace cvtocc {

const std::vector<std::string>& stage_names() {
  static const std::vector<std::string> names{"backbone", "neck", "encoder", "temporal_fusion", "decoder", "head",
                                              "loss", "model",
                                              // SOLOFusion's own (model.type solofusion)
                                              "view_transformer", "stereo_depth", "bev_fusion"};
  return names;
}

namespace {

struct Stage {
  std::string prefix;            ///< official key prefix of the stage's own names
  std::vector<std::string> own;  ///< sub-prefixes (after `prefix`) the stage owns; empty = all
  bool parameterless = false;    ///< the stage owns no parameters
};

// SOLOFusion's stages: their parameters keep their full names (the prefix is empty).
Stage solofusion_stage_of(const std::string& stage) {
  if (stage == "backbone") return {"img_backbone.", {}};
  if (stage == "neck") return {"", {"img_neck.", "stereo_neck."}};
  if (stage == "view_transformer") return {"", {"img_view_transformer."}};
  if (stage == "stereo_depth") return {"", {"stereo."}};
  if (stage == "bev_fusion") return {"", {"pre_process_net.", "embed.", "history_fusion."}};
  if (stage == "head") return {"", {"img_bev_encoder_backbone.", "img_bev_encoder_neck.", "pts_bbox_head."}};
  if (stage == "loss") return {"", {}, /*parameterless=*/true};
  if (stage == "model") return {"", {}};
  throw usage_error("stage '", stage, "' is not one of SOLOFusion's (backbone, neck, view_transformer, stereo_depth, "
                    "bev_fusion, head, loss, model)");
}

Stage stage_of(const ExperimentConfig& cfg, const std::string& stage) {
  if (cfg.model.type == ModelType::SoloFusion) return solofusion_stage_of(stage);
  if (stage == "view_transformer" || stage == "stereo_depth" || stage == "bev_fusion") {
    throw usage_error("stage '", stage, "' belongs to SOLOFusion (model.type solofusion)");
  }
  if (stage == "backbone") return {"img_backbone.", {}};
  if (stage == "neck") return {"img_neck.", {}};
  if (stage == "encoder") {
    return {"pts_bbox_head.",
            {"bev_embedding.", "positional_encoding.", "transformer.level_embeds", "transformer.cams_embeds",
             "transformer.encoder."}};
  }
  if (stage == "temporal_fusion") {
    if (cfg.model.fusion.kind == FusionKind::CostVolume) return {"pts_bbox_head.transformer.costvolume.", {}};
    if (cfg.model.fusion.kind == FusionKind::WarpConcat) return {"pts_bbox_head.transformer.concatconv.", {}};
    return {"pts_bbox_head.transformer.", {}, /*parameterless=*/true};
  }
  if (stage == "decoder") return {"pts_bbox_head.transformer.", {"decoder.", "predicter."}};
  if (stage == "head") return {"pts_bbox_head.", {}};
  if (stage == "loss") return {"", {}, /*parameterless=*/true};
  if (stage == "model") return {"", {}};
  throw usage_error("unknown stage '", stage, "' (one of backbone, neck, encoder, temporal_fusion, decoder, head, loss, model)");
}

bool owned(const Stage& s, const std::string& key) {
  if (s.parameterless) return false;
  if (key.compare(0, s.prefix.size(), s.prefix) != 0) return false;
  if (s.own.empty()) return true;
  const std::string rest = key.substr(s.prefix.size());
  return std::any_of(s.own.begin(), s.own.end(), [&](const std::string& o) { return rest.compare(0, o.size(), o) == 0; });
}

class Inputs {
 public:
  Inputs(const NamedTensors& t, std::string source, bool track_grad, const c10::Device& device)
      : source_(std::move(source)), track_grad_(track_grad), device_(device) {
    for (const auto& [k, v] : t) map_[k] = v;
  }
  bool has(const std::string& k) const { return map_.count(k) != 0; }
  torch::Tensor get(const std::string& k, int64_t dim) const {
    auto it = map_.find(k);
    if (it == map_.end()) throw input_error(source_, ": missing input tensor '", k, "'");
    if (dim >= 0 && it->second.dim() != dim) {
      throw input_error(source_, ": input '", k, "' has ", it->second.dim(), " dimensions, expected ", dim);
    }
    return it->second;
  }
  /// On the stage's device, as stored.
  torch::Tensor on_device(const std::string& k, int64_t dim) const { return get(k, dim).to(device_); }
  /// A float32 copy on the stage's device; with gradients tracked it is a leaf that collects its gradient.
  torch::Tensor floats(const std::string& k, int64_t dim) {
    auto t = get(k, dim).to(device_, torch::kFloat32).detach().clone();
    if (track_grad_) {
      t.set_requires_grad(true);
      tracked_.emplace_back(k, t);
    }
    return t;
  }
  torch::Tensor f64(const std::string& k, int64_t dim) const { return get(k, dim).to(torch::kFloat64); }
  std::pair<int64_t, int64_t> image_size() const {
    const auto s = get("image_size", 1);
    if (s.numel() != 2) throw input_error(source_, ": input 'image_size' must hold [H, W]");
    return {s[0].item<int64_t>(), s[1].item<int64_t>()};
  }
  std::vector<torch::Tensor> levels(const std::string& stem) {
    std::vector<torch::Tensor> out;
    for (int i = 0; has(stem + std::to_string(i)); ++i) out.push_back(floats(stem + std::to_string(i), 4));
    if (out.empty()) throw input_error(source_, ": missing input tensor '", stem, "0'");
    return out;
  }
  const NamedTensors& tracked() const { return tracked_; }

 private:
  std::map<std::string, torch::Tensor> map_;
  std::string source_;
  bool track_grad_;
  c10::Device device_;
  NamedTensors tracked_;  ///< float inputs that take gradients
};


// SOLOFusion's stages (docs/parity.md): one frame; `model` and `bev_fusion` without a history input fuse copies of
// the frame (a scene's first frame).
void run_solofusion_stage(SoloFusionNetworkImpl& net, const std::string& stage, Inputs& in, const std::string& source,
                          NamedTensors& out) {
  if (stage == "backbone") {
    const auto feats = net.img_backbone->forward(in.floats("images", 4));
    for (size_t i = 0; i < feats.size(); ++i) out.emplace_back("feat" + std::to_string(i), feats[i]);
  } else if (stage == "neck") {
    const auto [level0, stereo_features] = net.necks(in.levels("feat"));
    out.emplace_back("level0", level0);
    if (stereo_features.defined()) out.emplace_back("stereo_features", stereo_features);
  } else if (stage == "view_transformer") {
    const auto [h, w] = in.image_size();
    const auto vt = net.img_view_transformer->forward(in.floats("level0", 4), in.f64("ego2img", 3), h, w);
    out.emplace_back("depth_logits", vt.depth_logits);
    out.emplace_back("context", vt.context);
  } else if (stage == "stereo_depth") {
    if (!net.stereo) throw input_error(source, ": the config's stereo is off (model.solofusion.stereo.enabled)");
    const auto [h, w] = in.image_size();
    out.emplace_back("stereo_logits",
                     net.stereo_logits(in.floats("depth_logits", 4), in.floats("stereo_features", 4),
                                       in.f64("ego2img", 3), in.floats("prev_stereo_features", 4),
                                       in.f64("prev_ego2img", 3), in.f64("cur2prev", 2), h, w));
  } else if (stage == "bev_fusion") {
    const auto logits = in.floats("depth_logits", 4);
    const auto context = in.floats("context", 4);
    const auto ego2img = in.f64("ego2img", 3);
    const auto pose = in.f64("ego2global", 2);
    const auto bev = net.frame_bev(torch::softmax(logits, 1), context, ego2img);
    const int64_t K = net.history_fusion->frames() - 1;
    torch::Tensor hist, poses;
    std::vector<int64_t> ages(static_cast<size_t>(K), 0);  // a scene's first frame: copies of itself, age 0
    if (in.has("bev_history")) {
      hist = in.floats("bev_history", 4);
      poses = in.f64("history_ego2global", 3);
      if (hist.size(0) != K || poses.size(0) != K) {
        throw input_error(source, ": 'bev_history' and 'history_ego2global' must hold the ", K, " fused history BEVs");
      }
      // Their ages in frames (the authors' sweep times): given, or a full history's (entry s is s + 1 frames old).
      if (in.has("history_ages")) {
        const auto a = in.f64("history_ages", 1);
        if (a.size(0) != K) throw input_error(source, ": 'history_ages' must hold ", K, " ages");
        for (int64_t k = 0; k < K; ++k) ages[static_cast<size_t>(k)] = std::llround(a[k].item<double>());
      } else {
        for (int64_t k = 0; k < K; ++k) ages[static_cast<size_t>(k)] = net.config().solofusion.history_indices[static_cast<size_t>(k)] + 1;
      }
    } else {
      hist = bev.detach().expand({K, bev.size(1), bev.size(2), bev.size(3)}).contiguous();
      poses = pose.unsqueeze(0).expand({K, 4, 4});
    }
    out.emplace_back("bev", bev);
    out.emplace_back("bev_fused", net.fuse(bev, hist, poses, pose, ages));
  } else if (stage == "head") {
    const auto fused = in.floats("bev_fused", 4);
    out.emplace_back("logits", net.pts_bbox_head->forward(net.encode_bev(fused)));
  } else if (stage == "model") {
    const auto [h, w] = in.image_size();
    const auto pose = in.has("ego2global") ? in.f64("ego2global", 2) : torch::eye(4, torch::kFloat64);
    const auto o = net.forward(in.floats("images", 4), in.f64("ego2img", 3), h, w, pose, {});
    out.emplace_back("bev", o.network.bev);  // (Q, C)
    out.emplace_back("depth", o.depth);
    if (o.stereo_features.defined()) out.emplace_back("stereo_features", o.stereo_features);
    out.emplace_back("logits", o.network.logits);
  }
}

// The BEVFormer family's stages (docs/parity.md).
void run_bevformer_stage(OccupancyNetworkImpl& net, const ExperimentConfig& cfg, const std::string& stage, Inputs& in,
                         const std::string& inputs_source, NamedTensors& out) {
  const int64_t Q = net.num_queries();
  if (stage == "backbone") {
    const auto feats = net.img_backbone->forward(in.floats("images", 4));
    for (size_t i = 0; i < feats.size(); ++i) out.emplace_back("feat" + std::to_string(i), feats[i]);
  } else if (stage == "neck") {
    const auto levels = net.img_neck->forward(in.levels("feat"));
    for (size_t i = 0; i < levels.size(); ++i) out.emplace_back("level" + std::to_string(i), levels[i]);
  } else if (stage == "encoder") {
    const auto [h, w] = in.image_size();
    const auto prev = in.has("prev_bev") ? in.floats("prev_bev", 2) : torch::Tensor();
    out.emplace_back("bev", net.encode(in.levels("level"), in.f64("ego2img", 3), h, w, prev));
  } else if (stage == "temporal_fusion") {
    const auto bev = in.floats("bev", 3);
    const auto poses = in.f64("ego2global", 3);
    if (bev.size(0) != poses.size(0) || bev.size(1) != Q) {
      throw input_error(inputs_source, ": 'bev' must be (T, ", Q, ", E) with T = the frames of 'ego2global' (",
                        poses.size(0), "), got ", bev.sizes());
    }
    if (cfg.model.fusion.kind == FusionKind::TemporalSelfAttention) {
      // TSA fuses inside the encoder: this stage gives the previous BEV as TSA reads it.
      const int64_t T = bev.size(0);
      out.emplace_back("bev_fused", bev[T - 1]);
      if (T > 1) out.emplace_back("prev_bev", net.previous_bev_for_tsa(bev[T - 2], poses[T - 2], poses[T - 1]));
    } else {
      const auto fused = net.fuse(bev, poses);
      out.emplace_back("bev_fused", fused.bev);
      if (fused.refine_logits.defined()) out.emplace_back("refine_logits", fused.refine_logits);
    }
  } else if (stage == "decoder") {
    out.emplace_back("logits", net.decode(in.floats("bev_fused", 2)));
  } else if (stage == "head" || stage == "model") {
    const auto [h, w] = in.image_size();
    const auto ego2img = in.f64("ego2img", 3);
    const auto history = in.has("bev_history") ? in.floats("bev_history", 3) : torch::Tensor();
    const auto poses = in.has("ego2global") ? in.f64("ego2global", 3) : torch::Tensor();
    const NetworkOutput o =
        stage == "model" ? net.forward(in.floats("images", 4), ego2img, h, w, history, poses)
                         : net.forward_features(in.levels("level"), ego2img, h, w, history, poses);
    out.emplace_back("bev", o.bev);
    out.emplace_back("bev_fused", o.fused_bev);
    out.emplace_back("logits", o.logits);
    if (o.refine_logits.defined()) out.emplace_back("refine_logits", o.refine_logits);
  }
}
}  // namespace

NamedTensors run_stage(const ExperimentConfig& cfg, const std::string& stage, const NamedTensors& inputs,
                       const std::string& inputs_source, const NamedTensors& weights,
                       const std::string& weights_source, const StageRunOptions& opts) {
  const Stage st = stage_of(cfg, stage);
  const OccupancyModel net = make_occupancy_model(cfg.model, cfg.grid);
  net->to(opts.device);
  if (!weights.empty()) {
    StrictLoadScope scope;
    scope.prefix = st.prefix;
    scope.include = [&st](const std::string& key) { return owned(st, key); };
    scope.what = "stage '" + stage + "'";
    load_state_dict_strict(*net, weights, weights_source, scope);
  }
  net->train(opts.train);
  torch::AutoGradMode grad_mode(opts.grad);
  Inputs in(inputs, inputs_source, opts.grad, opts.device);
  NamedTensors out;

  if (stage != "loss") {
    // Each network's own stages, through its own stage methods (the type decides which network was built).
    if (cfg.model.type == ModelType::SoloFusion) {
      run_solofusion_stage(dynamic_cast<SoloFusionNetworkImpl&>(*net), stage, in, inputs_source, out);
    } else {
      run_bevformer_stage(dynamic_cast<OccupancyNetworkImpl&>(*net), cfg, stage, in, inputs_source, out);
    }
  } else {
    const auto logits = in.floats("logits", 4);
    const auto labels = in.on_device("labels", 3).to(torch::kInt64);
    const auto valid = in.on_device("valid", 3).to(torch::kBool);
    const auto refine = in.has("refine_logits") ? in.floats("refine_logits", 4) : torch::Tensor();
    for (const auto& [k, v] : occupancy_losses(cfg.loss, logits, labels, valid, refine)) out.emplace_back(k, v);
  }

  if (opts.grad) {
    auto total = torch::zeros({}, torch::TensorOptions().device(opts.device));
    for (const auto& [k, v] : out) {
      if (v.is_floating_point() && v.requires_grad()) total = total + v.sum();
    }
    if (total.requires_grad()) total.backward();
    for (const auto& [k, t] : in.tracked()) {
      if (t.grad().defined()) out.emplace_back("grad.input." + k, t.grad());
    }
    for (const auto& p : net->named_parameters(true)) {
      if (owned(st, p.key()) && p.value().grad().defined()) {
        out.emplace_back("grad.param." + p.key().substr(st.prefix.size()), p.value().grad());
      }
    }
  }
  for (auto& [k, v] : out) v = v.detach().contiguous();
  return out;
}

}  // namespace cvtocc
