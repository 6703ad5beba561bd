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
StreamFrame stream_frame(const PredictorFrame& frame) {
  StreamFrame f;
  f.images = frame.images;
  f.ego2img = frame.ego2img;
  f.ego2global = frame.ego2global;
  f.image_h = frame.image_height;
  f.image_w = frame.image_width;
  f.scene = frame.scene;  // the frame's index is not known at test time: the scene alone tells the stream
  f.semantics = frame.semantics;
  return f;
}

StreamOptions stream_options(const ExperimentConfig& cfg) {
  StreamOptions o;
  o.offsets = cfg.data.temporal.test_offsets;
  o.zero_bev_when_empty = cfg.data.temporal.zero_bev_when_empty;
  return o;
}

OccupancyModel load_network(const ExperimentConfig& cfg, const std::filesystem::path& weights,
                            const c10::Device& device) {
  auto net = make_occupancy_model(cfg.model, cfg.grid);
  net->to(device);
  load_state_dict_strict(*net, load_model_weights(weights), weights.string());  // copied onto the device
  return net;
}
}  // namespace

OccupancyPredictor::OccupancyPredictor(const ExperimentConfig& cfg, const std::filesystem::path& weights,
                                       const c10::Device& device)
    : OccupancyPredictor(cfg, load_network(cfg, weights, device)) {}

OccupancyPredictor::OccupancyPredictor(const ExperimentConfig& cfg, OccupancyModel net)
    : cfg_(cfg), net_(std::move(net)), ablation_(cfg.eval.history) {
  net_->eval();
  const auto options = stream_options(cfg);
  state_ = net_->new_stream(options);
  donor_state_ = net_->new_stream(options);
  if (net_->stream_length(options) == 0) ablation_ = HistoryAblation::Frames;  // no history: nothing to ablate
}

bool OccupancyPredictor::needs_donor() const { return ablation_ == HistoryAblation::Shuffled; }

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
  const StreamFrame d = shuffled ? stream_frame(*donor) : StreamFrame();
  const auto out = net_->stream_step(stream_frame(frame), *state_, ablation_, shuffled ? &d : nullptr, donor_state_.get());
  peak_bytes_ = std::max(peak_bytes_, state_->bytes() + donor_state_->bytes());
  r.semantics = decide_classes(out.logits, offsets_).to(torch::kCPU);
  r.logits = out.logits.to(torch::kCPU);
  r.history_frames = out.history_frames;
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

}  // namespace cvtocc
