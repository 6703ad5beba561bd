#include "cvtocc/models/bev_history.h"

#include <algorithm>

#include <torch/torch.h>

namespace cvtocc {

torch::Tensor oracle_history_bev(const torch::Tensor& semantics, int64_t embed_dims, int64_t free_label) {
  TORCH_CHECK(semantics.dim() == 3, "oracle_history_bev: expected labels [X, Y, Z], got ", semantics.sizes());
  const int64_t Z = semantics.size(2);
  TORCH_CHECK(embed_dims % Z == 0 && embed_dims / Z >= 2, "oracle_history_bev: ", embed_dims,
              " BEV channels do not give at least 2 per voxel for ", Z, " levels");
  const int64_t C = embed_dims / Z;
  const auto labels = semantics.to(torch::kLong).permute({2, 1, 0});  // (Z, Y, X)
  const auto occupied = labels != free_label;
  std::vector<torch::Tensor> channels{occupied.to(torch::kFloat32)};
  for (int64_t j = 0; j + 1 < C; ++j) {
    channels.push_back((occupied & (labels.remainder(C - 1) == j)).to(torch::kFloat32));
  }
  return volume_to_bev(torch::stack(channels).unsqueeze(0))[0];  // (1, C, Z, Y, X) -> (Y·X, C·Z)
}

HistorySelection training_history(OccupancyNetworkImpl& net, const torch::Tensor& images, const torch::Tensor& ego2img,
                                  const torch::Tensor& ego2global, const torch::Tensor& prev_bev_exists,
                                  int64_t image_h, int64_t image_w, const torch::Tensor& queue_labels,
                                  int64_t max_batched_queries) {
  const int64_t T = images.size(0), N = images.size(1);
  TORCH_CHECK(images.dim() == 5 && ego2img.size(0) == T && ego2global.size(0) == T && prev_bev_exists.numel() == T,
              "training_history: expected T frames of images, ego2img, ego2global and prev_bev_exists, got ",
              images.sizes(), ", ", ego2img.sizes(), ", ", ego2global.sizes(), ", ", prev_bev_exists.sizes());
  const auto exists = prev_bev_exists.to(torch::kCPU, torch::kBool).contiguous();  // read on the host
  const bool* ex = exists.data_ptr<bool>();
  HistorySelection sel;
  sel.ego2global = ego2global.slice(0, T - 1, T);
  if (T == 1 || !ex[T - 1]) return sel;  // no frame of the current scene in the queue: fusion is bypassed

  torch::NoGradGuard no_grad;
  const bool oracle = net.config().fusion.history_source == HistorySource::OracleLabels;
  if (oracle) {
    TORCH_CHECK(queue_labels.defined() && queue_labels.size(0) == T,
                "training_history: history_source oracle_labels needs the labels of every queue frame");
  }
  // Backbone and neck on all history frames in one batch, in the network's current (train) mode.
  std::vector<torch::Tensor> feats;
  if (!oracle) {
    const auto hist = images.slice(0, 0, T - 1).reshape({(T - 1) * N, images.size(2), images.size(3), images.size(4)});
    feats = net.image_features(hist);
  }
  const bool was_training = net.is_training();
  net.eval();
  const bool tsa = net.config().fusion.kind == FusionKind::TemporalSelfAttention;
  std::vector<int64_t> frames;
  if (!oracle && !tsa && net.fast_paths()) {
    // The fast path: nothing chains the frames, so the ones the loop below keeps (from the last scene change on)
    // are encoded in batches, and the ones it drops are not encoded at all.
    int64_t first = 0;
    for (int64_t i = 0; i < T - 1; ++i) {
      if (!ex[i]) first = i;
    }
    const int64_t per_batch = std::max<int64_t>(1, max_batched_queries / net.num_queries());
    std::vector<torch::Tensor> batches;
    for (int64_t b = first; b < T - 1; b += per_batch) {
      const int64_t n = std::min(per_batch, T - 1 - b);
      std::vector<torch::Tensor> f;
      for (const auto& level : feats) f.push_back(level.narrow(0, b * N, n * N));
      batches.push_back(net.encode_frames(f, ego2img.slice(0, b, b + n), image_h, image_w));
    }
    sel.bevs = batches.size() == 1 ? batches[0] : torch::cat(batches);
    for (int64_t i = first; i < T - 1; ++i) frames.push_back(i);
  } else {
    std::vector<torch::Tensor> bevs;
    for (int64_t i = 0; i < T - 1; ++i) {
      if (!ex[i]) {  // a new scene starts here: the previous scene's BEVs are dropped
        bevs.clear();
        frames.clear();
      }
      if (oracle) {
        bevs.push_back(oracle_history_bev(queue_labels[i], net.config().encoder.embed_dims, net.config().num_classes - 1)
                           .to(net.device()));
        frames.push_back(i);
        continue;
      }
      std::vector<torch::Tensor> f;
      for (const auto& level : feats) f.push_back(level.narrow(0, i * N, N));
      torch::Tensor prev;
      if (tsa && !bevs.empty()) prev = net.previous_bev_for_tsa(bevs.back(), ego2global[frames.back()], ego2global[i]);
      bevs.push_back(net.encode(f, ego2img[i], image_h, image_w, prev));
      frames.push_back(i);
    }
    sel.bevs = torch::stack(bevs);
  }
  net.train(was_training);
  frames.push_back(T - 1);
  sel.ego2global = ego2global.index_select(0, torch::tensor(frames, torch::kLong));
  return sel;
}

BevHistory::BevHistory(BevHistoryOptions opts) : opts_(std::move(opts)) {
  for (int64_t s : opts_.offsets) {
    TORCH_CHECK(s >= 0, "BevHistory: offsets must be non-negative, got ", s);
    if (s > 0) offsets_.push_back(s);
  }
  std::sort(offsets_.begin(), offsets_.end(), std::greater<>());
  offsets_.erase(std::unique(offsets_.begin(), offsets_.end()), offsets_.end());
  capacity_ = offsets_.empty() ? 0 : offsets_.front();
}

void BevHistory::reset() {
  entries_.clear();
  started_ = false;
  scene_.clear();
}

bool BevHistory::begin_frame(const std::string& scene) {
  if (started_ && scene == scene_) return false;
  entries_.clear();
  scene_ = scene;
  started_ = true;
  return true;
}

HistorySelection BevHistory::select(const torch::Tensor& ego2global, const std::vector<int64_t>& bev_shape,
                                    const torch::TensorOptions& bev_options) const {
  HistorySelection sel;
  const int64_t n = size();
  std::vector<torch::Tensor> bevs, poses;
  for (int64_t s : offsets_) {  // oldest first
    if (s > n) continue;
    bevs.push_back(entries_[n - s].bev);
    poses.push_back(entries_[n - s].ego2global);
  }
  if (bevs.empty() && opts_.zero_bev_when_empty && capacity_ > 0) {
    bevs.push_back(torch::zeros(bev_shape, bev_options));
    poses.push_back(ego2global);  // identity warp
  }
  poses.push_back(ego2global);
  if (!bevs.empty()) sel.bevs = torch::stack(bevs);
  sel.ego2global = torch::stack(poses);
  return sel;
}

void BevHistory::push(const torch::Tensor& bev, const torch::Tensor& ego2global) {
  if (capacity_ == 0) return;  // single-frame configs keep nothing
  entries_.push_back({bev.detach(), ego2global.detach()});
  while (size() > capacity_) entries_.pop_front();
  peak_bytes_ = std::max(peak_bytes_, bytes());
}

int64_t BevHistory::bytes() const {
  int64_t b = 0;
  for (const auto& e : entries_) b += e.bev.nbytes() + e.ego2global.nbytes();
  return b;
}

}  // namespace cvtocc
