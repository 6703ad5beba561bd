#include "cvtocc/parity/stage_runner.h"

#include <algorithm>
#include <functional>
#include <map>

#include "cvtocc/core/error.h"
#include "cvtocc/losses/occupancy_losses.h"
#include "cvtocc/models/occupancy_network.h"
#include "cvtocc/models/state_dict.h"

namespace cvtocc {

const std::vector<std::string>& stage_names() {
  static const std::vector<std::string> names{"backbone", "neck",    "encoder", "temporal_fusion",
                                              "decoder",  "head",    "loss",    "model"};
  return names;
}

namespace {

struct Stage {
  std::string prefix;                      ///< official key prefix of the stage's own names
  std::vector<std::string> own;            ///< sub-prefixes (after `prefix`) the stage owns; empty = all
};

Stage stage_of(const ExperimentConfig& cfg, const std::string& stage) {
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
    return {"pts_bbox_head.transformer.", {"\x01"}};  // no parameters
  }
  if (stage == "decoder") return {"pts_bbox_head.transformer.", {"decoder.", "predicter."}};
  if (stage == "head") return {"pts_bbox_head.", {}};
  if (stage == "loss") return {"", {"\x01"}};
  if (stage == "model") return {"", {}};
  throw usage_error("unknown stage '", stage, "' (one of backbone, neck, encoder, temporal_fusion, decoder, head, loss, model)");
}

bool owned(const Stage& s, const std::string& key) {
  if (key.compare(0, s.prefix.size(), s.prefix) != 0) return false;
  if (s.own.empty()) return true;
  const std::string rest = key.substr(s.prefix.size());
  return std::any_of(s.own.begin(), s.own.end(), [&](const std::string& o) { return rest.compare(0, o.size(), o) == 0; });
}

class Inputs {
 public:
  Inputs(const NamedTensors& t, std::string source) : source_(std::move(source)) {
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
  torch::Tensor floats(const std::string& k, int64_t dim, std::vector<torch::Tensor>* track) const {
    auto t = get(k, dim).to(torch::kFloat32).detach().clone();
    t.set_requires_grad(track != nullptr);
    if (track) names_.emplace_back(k, t);
    return t;
  }
  std::pair<int64_t, int64_t> image_size() const {
    const auto s = get("image_size", 1);
    if (s.numel() != 2) throw input_error(source_, ": input 'image_size' must hold [H, W]");
    return {s[0].item<int64_t>(), s[1].item<int64_t>()};
  }
  std::vector<torch::Tensor> levels(const std::string& stem, std::vector<torch::Tensor>* track) const {
    std::vector<torch::Tensor> out;
    for (int i = 0; has(stem + std::to_string(i)); ++i) out.push_back(floats(stem + std::to_string(i), 4, track));
    if (out.empty()) throw input_error(source_, ": missing input tensor '", stem, "0'");
    return out;
  }
  mutable NamedTensors names_;  ///< float inputs that take gradients

 private:
  std::map<std::string, torch::Tensor> map_;
  std::string source_;
};

}  // namespace

std::string stage_weight_prefix(const ExperimentConfig& cfg, const std::string& stage) {
  return stage_of(cfg, stage).prefix;
}

NamedTensors run_stage(const ExperimentConfig& cfg, const std::string& stage, const NamedTensors& inputs,
                       const std::string& inputs_source, const NamedTensors& weights,
                       const std::string& weights_source, const StageRunOptions& opts) {
  const Stage st = stage_of(cfg, stage);
  OccupancyNetwork net(cfg.model, cfg.grid);
  if (!weights.empty()) {
    // Strict over the stage's own tensors: prefix the given names and compare with the owned subset.
    StateDict prefixed;
    for (const auto& [k, v] : weights) prefixed.emplace_back(st.prefix + k, v);
    StateDict own;
    for (auto& [k, v] : state_dict(*net)) {
      if (owned(st, k)) own.emplace_back(k, v);
    }
    std::map<std::string, torch::Tensor> targets(own.begin(), own.end());
    std::vector<std::string> unknown, missing, misshaped;
    std::map<std::string, torch::Tensor> given;
    for (const auto& [k, v] : prefixed) {
      if (!targets.count(k)) {
        unknown.push_back(k.substr(st.prefix.size()));
      } else {
        given[k] = v;
      }
    }
    for (const auto& [k, t] : targets) {
      auto it = given.find(k);
      if (it == given.end()) {
        missing.push_back(k.substr(st.prefix.size()));
      } else if (it->second.sizes() != t.sizes()) {
        misshaped.push_back(k.substr(st.prefix.size()));
      }
    }
    if (!unknown.empty() || !missing.empty() || !misshaped.empty()) {
      std::string msg = "weights do not match stage '" + stage + "'";
      auto add = [&](const char* what, const std::vector<std::string>& keys) {
        if (keys.empty()) return;
        msg += "; " + std::to_string(keys.size()) + " " + what + ": ";
        for (size_t i = 0; i < keys.size() && i < 10; ++i) msg += (i ? ", " : "") + keys[i];
        if (keys.size() > 10) msg += ", ...";
      };
      add("unknown", unknown);
      add("missing", missing);
      add("mis-shaped", misshaped);
      throw input_error(weights_source, ": ", msg);
    }
    torch::NoGradGuard no_grad;
    for (auto& [k, t] : targets) t.copy_(given.at(k).to(t.scalar_type()));
  }
  net->train(opts.train);
  torch::AutoGradMode grad_mode(opts.grad);
  Inputs in(inputs, inputs_source);
  std::vector<torch::Tensor> dummy;
  auto* track = opts.grad ? &dummy : nullptr;
  NamedTensors out;
  auto f64 = [&](const std::string& k, int64_t dim) { return in.get(k, dim).to(torch::kFloat64); };
  const int64_t Q = net->num_queries();

  if (stage == "backbone") {
    const auto feats = net->img_backbone->forward(in.floats("images", 4, track));
    for (size_t i = 0; i < feats.size(); ++i) out.emplace_back("feat" + std::to_string(i), feats[i]);
  } else if (stage == "neck") {
    const auto levels = net->img_neck->forward(in.levels("feat", track));
    for (size_t i = 0; i < levels.size(); ++i) out.emplace_back("level" + std::to_string(i), levels[i]);
  } else if (stage == "encoder") {
    const auto [h, w] = in.image_size();
    const auto prev = in.has("prev_bev") ? in.floats("prev_bev", 2, track) : torch::Tensor();
    out.emplace_back("bev", net->encode(in.levels("level", track), f64("ego2img", 3), h, w, prev));
  } else if (stage == "temporal_fusion") {
    const auto bev = in.floats("bev", 3, track);
    const auto poses = f64("ego2global", 3);
    if (bev.size(0) != poses.size(0) || bev.size(1) != Q) {
      throw input_error(inputs_source, ": 'bev' must be (T, ", Q, ", E) with T = the frames of 'ego2global' (",
                        poses.size(0), "), got ", bev.sizes());
    }
    if (cfg.model.fusion.kind == FusionKind::TemporalSelfAttention) {
      // TSA fuses inside the encoder: this stage gives the previous BEV as TSA reads it.
      const int64_t T = bev.size(0);
      out.emplace_back("bev_fused", bev[T - 1]);
      if (T > 1) out.emplace_back("prev_bev", net->previous_bev_for_tsa(bev[T - 2], poses[T - 2], poses[T - 1]));
    } else {
      const auto fused = net->fuse(bev, poses);
      out.emplace_back("bev_fused", fused.bev);
      if (fused.refine_logits.defined()) out.emplace_back("refine_logits", fused.refine_logits);
    }
  } else if (stage == "decoder") {
    out.emplace_back("logits", net->decode(in.floats("bev_fused", 2, track)));
  } else if (stage == "head" || stage == "model") {
    const auto [h, w] = in.image_size();
    const auto ego2img = f64("ego2img", 3);
    const auto history = in.has("bev_history") ? in.floats("bev_history", 3, track) : torch::Tensor();
    const auto poses = in.has("ego2global") ? f64("ego2global", 3) : torch::Tensor();
    NetworkOutput o;
    if (stage == "model") {
      o = net->forward(in.floats("images", 4, track), ego2img, h, w, history, poses);
    } else {
      torch::Tensor prev;
      const bool has_history = history.defined() && history.size(0) > 0;
      if (has_history && cfg.model.fusion.kind == FusionKind::TemporalSelfAttention) {
        const int64_t T = poses.size(0);
        prev = net->previous_bev_for_tsa(history[T - 2], poses[T - 2], poses[T - 1]);
      }
      o.bev = net->encode(in.levels("level", track), ego2img, h, w, prev);
      if (has_history && cfg.model.fusion.kind != FusionKind::TemporalSelfAttention) {
        auto fused = net->fuse(torch::cat({history, o.bev.unsqueeze(0)}), poses);
        o.fused_bev = fused.bev;
        o.refine_logits = fused.refine_logits;
      } else {
        o.fused_bev = o.bev;
      }
      o.logits = net->decode(o.fused_bev);
    }
    out.emplace_back("bev", o.bev);
    out.emplace_back("bev_fused", o.fused_bev);
    out.emplace_back("logits", o.logits);
    if (o.refine_logits.defined()) out.emplace_back("refine_logits", o.refine_logits);
  } else if (stage == "loss") {
    const auto logits = in.floats("logits", 4, track);
    const auto labels = in.get("labels", 3).to(torch::kInt64);
    const auto valid = in.get("valid", 3).to(torch::kBool);
    const auto refine = in.has("refine_logits") ? in.floats("refine_logits", 4, track) : torch::Tensor();
    for (const auto& [k, v] : occupancy_losses(cfg.loss, logits, labels, valid, refine)) out.emplace_back(k, v);
  }

  if (opts.grad) {
    auto total = torch::zeros({});
    for (const auto& [k, v] : out) {
      if (v.is_floating_point() && v.requires_grad()) total = total + v.sum();
    }
    if (total.requires_grad()) total.backward();
    for (const auto& [k, t] : in.names_) {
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
