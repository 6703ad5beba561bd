#include "cvtocc/infer/occupancy_predictor.h"

#include <chrono>

#include <torch/torch.h>

#include "cvtocc/core/error.h"
#include "cvtocc/models/state_dict.h"
#include "cvtocc/train/checkpoint.h"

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
  return f;
}

namespace {
BevHistoryOptions history_options(const ExperimentConfig& cfg) {
  BevHistoryOptions o;
  if (cfg.model.fusion.kind != FusionKind::None) o.offsets = cfg.data.temporal.test_offsets;
  o.zero_bev_when_empty = cfg.data.temporal.zero_bev_when_empty;
  return o;
}

OccupancyNetwork load_network(const ExperimentConfig& cfg, const std::filesystem::path& weights) {
  OccupancyNetwork net(cfg.model, cfg.grid);
  load_state_dict_strict(*net, load_model_weights(weights), weights.string());
  return net;
}
}  // namespace

OccupancyPredictor::OccupancyPredictor(const ExperimentConfig& cfg, const std::filesystem::path& weights)
    : OccupancyPredictor(cfg, load_network(cfg, weights)) {}

OccupancyPredictor::OccupancyPredictor(const ExperimentConfig& cfg, OccupancyNetwork net)
    : cfg_(cfg), net_(std::move(net)), history_(history_options(cfg)) {
  net_->eval();
}

PredictorOutput OccupancyPredictor::push(const PredictorFrame& frame) {
  const auto start = std::chrono::steady_clock::now();
  torch::NoGradGuard no_grad;
  net_->eval();
  history_.begin_frame(frame.scene);
  const auto ego2global = frame.ego2global.to(torch::kFloat64);
  const auto sel = history_.select(ego2global, {net_->num_queries(), cfg_.model.encoder.embed_dims},
                                   torch::TensorOptions().dtype(torch::kFloat32));
  const auto out = net_->forward(frame.images, frame.ego2img, frame.image_height, frame.image_width, sel.bevs,
                                 sel.ego2global);
  history_.push(out.bev, ego2global);
  PredictorOutput r;
  r.logits = out.logits;
  r.semantics = out.logits.argmax(-1).to(torch::kUInt8);
  r.history_frames = sel.size();
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

}  // namespace cvtocc
