#include "cvtocc/infer/occupancy_predictor.h"

#include <chrono>

#include <torch/torch.h>

#include "cvtocc/core/error.h"
#include "cvtocc/data/safetensors.h"
#include "cvtocc/models/state_dict.h"

namespace cvtocc {

PredictorFrame predictor_frame(const Sample& sample) {
  const int64_t T = sample.T();
  PredictorFrame f;
  f.images = sample.images[T - 1];
  f.ego2img = sample.ego2img[T - 1];
  f.ego2global = sample.ego2global[T - 1];
  f.image_height = sample.image_height;
  f.image_width = sample.image_width;
  f.scene = sample.scenes.back();
  f.semantics = sample.semantics;
  return f;
}

torch::Tensor decide_classes(const torch::Tensor& logits, const std::vector<double>& offsets) {
  if (offsets.empty()) return logits.argmax(-1).to(torch::kUInt8);
  TORCH_CHECK(static_cast<int64_t>(offsets.size()) == logits.size(-1), "decide_classes: ", offsets.size(),
              " offsets for ", logits.size(-1), " classes");
  const auto off = torch::tensor(offsets, torch::kFloat64).to(logits.options());
  return (logits - off).argmax(-1).to(torch::kUInt8);
}

namespace {
// Voxel by voxel, class by class, in the logits' own precision (the fast path subtracts in that precision too).
template <class T>
void decide_rows(const torch::Tensor& flat, const std::vector<double>& offsets, torch::Tensor& out) {
  const auto a = flat.accessor<T, 2>();
  auto o = out.accessor<uint8_t, 1>();
  for (int64_t i = 0; i < flat.size(0); ++i) {
    int64_t best = 0;
    T best_score = 0;
    for (int64_t c = 0; c < flat.size(1); ++c) {
      const T score = a[i][c] - (offsets.empty() ? T(0) : static_cast<T>(offsets[c]));
      if (c == 0 || score > best_score) {
        best = c;
        best_score = score;
      }
    }
    o[i] = static_cast<uint8_t>(best);
  }
}
}  // namespace

torch::Tensor decide_classes_reference(const torch::Tensor& logits, const std::vector<double>& offsets) {
  const int64_t C = logits.size(-1);
  TORCH_CHECK(offsets.empty() || static_cast<int64_t>(offsets.size()) == C, "decide_classes_reference: ",
              offsets.size(), " offsets for ", C, " classes");
  const auto flat = logits.to(torch::kCPU).reshape({-1, C}).contiguous();  // read on the host
  auto out = torch::empty({flat.size(0)}, torch::kUInt8);
  if (flat.scalar_type() == torch::kFloat64) {
    decide_rows<double>(flat, offsets, out);
  } else {
    decide_rows<float>(flat.to(torch::kFloat32), offsets, out);
  }
  auto shape = logits.sizes().vec();
  shape.pop_back();
  return out.reshape(shape);
}

namespace {
BevHistoryOptions history_options(const ExperimentConfig& cfg) {
  BevHistoryOptions o;
  if (cfg.model.fusion.kind != FusionKind::None) o.offsets = cfg.data.temporal.test_offsets;
  o.zero_bev_when_empty = cfg.data.temporal.zero_bev_when_empty;
  return o;
}

OccupancyNetwork load_network(const ExperimentConfig& cfg, const std::filesystem::path& weights,
                              const c10::Device& device) {
  OccupancyNetwork net(cfg.model, cfg.grid);
  net->to(device);
  load_state_dict_strict(*net, load_model_weights(weights), weights.string());  // copied onto the device
  return net;
}
}  // namespace

OccupancyPredictor::OccupancyPredictor(const ExperimentConfig& cfg, const std::filesystem::path& weights,
                                       const c10::Device& device)
    : OccupancyPredictor(cfg, load_network(cfg, weights, device)) {}

OccupancyPredictor::OccupancyPredictor(const ExperimentConfig& cfg, OccupancyNetwork net)
    : cfg_(cfg), net_(std::move(net)), history_(history_options(cfg)), ablation_(cfg.eval.history) {
  net_->eval();
  if (cfg.model.fusion.kind == FusionKind::None) ablation_ = HistoryAblation::Frames;  // nothing to ablate
}

bool OccupancyPredictor::needs_donor() const { return ablation_ == HistoryAblation::Shuffled; }

namespace {
// SOLOFusion's `shuffled` history: the donor stream's BEVs and stereo features with this scene's poses.
SoloFusionHistory posed_like(const SoloFusionHistory& content, const SoloFusionHistory& poses) {
  CVTOCC_INTERNAL_CHECK(content.bevs.size() == poses.bevs.size() &&
                            content.stereo_features.size() == poses.stereo_features.size(),
                        "OccupancyPredictor: the donor stream holds ", content.bevs.size(), " BEVs and ",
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

void OccupancyPredictor::set_decision_offsets(std::vector<double> offsets) {
  if (!offsets.empty() && static_cast<int64_t>(offsets.size()) != cfg_.model.num_classes) {
    throw usage_error("OccupancyPredictor: ", offsets.size(), " decision offsets for ", cfg_.model.num_classes,
                      " classes");
  }
  offsets_ = std::move(offsets);
}

PredictorOutput OccupancyPredictor::push(const PredictorFrame& frame, const PredictorFrame* donor) {
  const auto start = std::chrono::steady_clock::now();
  torch::NoGradGuard no_grad;
  net_->eval();
  PredictorOutput r;
  const bool shuffled = needs_donor();
  if (shuffled && donor == nullptr) {
    throw usage_error("OccupancyPredictor: eval.history=shuffled needs a frame of another scene for every frame");
  }
  const auto device = net_->device();
  if (net_->streams()) {
    // SOLOFusion keeps its own history (30 BEVs, 5 stereo maps), refilled with the frame's copies at a new scene.
    if (!stream_.continued_by(frame.scene) || ablation_ == HistoryAblation::Copies ||
        ablation_ == HistoryAblation::None) {
      stream_.clear();  // copies and none: every frame is a first frame (its rule: copies of the frame)
      donor_stream_.clear();
    }
    r.history_frames =
        stream_.empty() ? 0 : static_cast<int64_t>(net_->solofusion->config().history_indices.size());  // BEVs fused
    const auto seen = shuffled ? posed_like(donor_stream_, stream_) : stream_;
    auto out = net_->solofusion->forward(frame.images.to(device), frame.ego2img.to(torch::kCPU), frame.image_height,
                                         frame.image_width, frame.ego2global, seen);
    stream_ = net_->solofusion->advance(stream_, out, frame.ego2img, frame.ego2global, frame.scene);
    if (shuffled) {
      // The donor scene streams on its own frames and poses (its BEVs are right for its own scene), under this
      // scene's name so that both streams restart together.
      auto own = net_->solofusion->forward(donor->images.to(device), donor->ego2img.to(torch::kCPU),
                                           donor->image_height, donor->image_width, donor->ego2global, donor_stream_);
      donor_stream_ = net_->solofusion->advance(donor_stream_, own, donor->ego2img, donor->ego2global, frame.scene);
    }
    stream_peak_bytes_ = std::max(stream_peak_bytes_, stream_.bytes() + donor_stream_.bytes());
    r.semantics = decide_classes(out.network.logits, offsets_).to(torch::kCPU);
    r.logits = out.network.logits.to(torch::kCPU);
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    return r;
  }
  history_.begin_frame(frame.scene);
  // Poses and camera matrices stay on the host (core/device.h); the images and the BEVs live on the device.
  const auto ego2global = frame.ego2global.to(torch::kCPU, torch::kFloat64);
  const auto sel = history_.select(ego2global, {net_->num_queries(), cfg_.model.encoder.embed_dims},
                                   torch::TensorOptions().dtype(torch::kFloat32).device(device));
  // An oracle-history model keeps each frame's labels as its BEV (the donor's under `shuffled`, the current
  // frame's in every slot under `copies`).
  const bool oracle = cfg_.model.fusion.history_source == HistorySource::OracleLabels;
  const auto oracle_bev = [&](const PredictorFrame& f) {
    if (!f.semantics.defined()) {
      throw usage_error("model.fusion.history_source=oracle_labels: scene ", f.scene,
                        " has a frame without labels (the oracle history is the labels of every frame)");
    }
    return oracle_history_bev(f.semantics, cfg_.model.encoder.embed_dims, cfg_.model.num_classes - 1).to(device);
  };
  const bool copies = ablation_ == HistoryAblation::Copies;
  NetworkOutput out;
  if (copies && oracle) {
    const int64_t n = std::max<int64_t>(sel.size(), 1);
    out = net_->forward(frame.images.to(device), frame.ego2img.to(torch::kCPU), frame.image_height, frame.image_width,
                        oracle_bev(frame).unsqueeze(0).repeat({n, 1, 1}), ego2global.unsqueeze(0).repeat({n + 1, 1, 1}));
  } else {
    // `copies`: the network fills the slots with the current frame for this pass (its own setting restored after).
    const HistorySource source = net_->config().fusion.history_source;
    if (copies) net_->set_history_source(HistorySource::CurrentCopies);
    try {
      out = net_->forward(frame.images.to(device), frame.ego2img.to(torch::kCPU), frame.image_height,
                          frame.image_width, sel.bevs, sel.ego2global);
    } catch (...) {
      net_->set_history_source(source);
      throw;
    }
    net_->set_history_source(source);
  }
  if (shuffled) {
    // The history keeps the donor's BEVs at this scene's poses; temporal self-attention's chain runs through
    // them (the donor frame's previous BEV is the one this frame was given).
    history_.push(oracle ? oracle_bev(*donor)
                         : net_->history_bev(donor->images.to(device), donor->ego2img.to(torch::kCPU),
                                             donor->image_height, donor->image_width, sel.bevs, sel.ego2global),
                  ego2global);
  } else if (ablation_ != HistoryAblation::None) {
    history_.push(oracle ? oracle_bev(frame) : out.bev, ego2global);
  }
  r.semantics = decide_classes(out.logits, offsets_).to(torch::kCPU);
  r.logits = out.logits.to(torch::kCPU);
  r.history_frames = sel.size();
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

}  // namespace cvtocc
