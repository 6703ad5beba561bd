#include "cvtocc/data/sample_loader.h"

#include <map>

#include "cvtocc/core/error.h"

namespace cvtocc {

void LoaderConfig::visit(ConfigVisitor& v) {
  field(v, "workers", workers, "loading threads (0 = load on the calling thread)");
  field(v, "prefetch", prefetch, "samples prepared ahead of the consumer");
  v.check(workers >= 0, "workers", "must be non-negative");
  v.check(prefetch >= 1, "prefetch", "must be at least 1");
}

void DataConfig::visit(ConfigVisitor& v) {
  field(v, "images", images, "image pipeline");
  field(v, "masks", masks, "which visibility masks make a voxel valid (loss and metrics)");
  field(v, "temporal", temporal, "temporal sampling of frames");
  field(v, "loader", loader, "background loading");
}

SampleLoader::SampleLoader(std::shared_ptr<const Manifest> manifest, const std::string& split, DataConfig cfg,
                           SampleMode mode, uint64_t seed)
    : manifest_(std::move(manifest)), index_(*manifest_, split), cfg_(std::move(cfg)), mode_(mode), seed_(seed) {
  if (index_.size() == 0) {
    throw input_error((manifest_->root / "manifest.json").string(), ": split '", split, "' has no frames");
  }
}

Sample SampleLoader::load(int64_t idx, uint64_t draw) const {
  CVTOCC_INTERNAL_CHECK(idx >= 0 && idx < index_.size());
  std::vector<QueueElement> queue;
  Sample s;
  if (mode_ == SampleMode::Train) {
    Rng rng = Rng::derive(seed_, static_cast<uint64_t>(idx), draw);
    queue = training_queue(index_, idx, cfg_.temporal, rng);
  } else {
    queue = {{idx, false}};
    s.test_history = test_history(index_, idx, cfg_.temporal);
    s.scene_start = index_.position(idx) == 0;
  }
  const VoxelGrid grid(manifest_->grid);
  std::map<int64_t, CameraImages> cache;  // a queue may repeat a frame
  std::vector<torch::Tensor> images, ego2img, ego2global, exists;
  for (const auto& e : queue) {
    const Frame& f = index_.frame(e.index);
    auto it = cache.find(e.index);
    if (it == cache.end()) {
      it = cache.emplace(e.index, with_context("scene " + index_.scene(e.index).name + " frame " +
                                                   std::to_string(f.index),
                                               [&] { return load_camera_images(*manifest_, f, cfg_.images); }))
               .first;
    }
    const CameraImages& ci = it->second;
    if (s.image_height == 0) {
      s.image_height = ci.height;
      s.image_width = ci.width;
    } else if (s.image_height != ci.height || s.image_width != ci.width) {
      throw input_error("scene ", index_.scene(e.index).name, " frame ", f.index, ": padded image size ", ci.width,
                        "x", ci.height, " differs from the queue's ", s.image_width, "x", s.image_height);
    }
    images.push_back(ci.images);
    ego2img.push_back(ci.ego2img);
    ego2global.push_back(f.ego2global.to_tensor());
    s.indices.push_back(e.index);
    s.scenes.push_back(index_.scene(e.index).name);
    s.frame_indices.push_back(f.index);
    exists.push_back(torch::tensor(e.prev_bev_exists));
  }
  s.images = torch::stack(images);
  s.ego2img = torch::stack(ego2img);
  s.ego2global = torch::stack(ego2global);
  s.prev_bev_exists = torch::stack(exists);
  const Frame& current = index_.frame(idx);
  if (!current.label.empty()) {
    const auto labels = read_occ_labels(manifest_->resolve(current.label), manifest_->label_format, grid.dims(),
                                        static_cast<int64_t>(manifest_->classes.size()), cfg_.masks);
    s.semantics = labels.semantics;
    s.valid = labels.valid;
    s.infov = labels.infov;
  }
  if (queue_labels_) {
    const auto d = grid.dims();
    std::vector<torch::Tensor> all;
    for (const auto& e : queue) {
      const Frame& f = index_.frame(e.index);
      if (e.index == idx && s.semantics.defined()) {  // the current frame's, read above
        all.push_back(s.semantics);
        continue;
      }
      if (f.label.empty()) {
        all.push_back(torch::full({d[0], d[1], d[2]}, manifest_->free_label, torch::kUInt8));
        continue;
      }
      all.push_back(read_occ_labels(manifest_->resolve(f.label), manifest_->label_format, d,
                                    static_cast<int64_t>(manifest_->classes.size()), cfg_.masks)
                        .semantics);
    }
    s.queue_semantics = torch::stack(all);
  }
  return s;
}

std::vector<int64_t> SampleLoader::epoch_order(int64_t epoch) const {
  std::vector<int64_t> order(static_cast<size_t>(index_.size()));
  for (size_t i = 0; i < order.size(); ++i) order[i] = static_cast<int64_t>(i);
  if (mode_ == SampleMode::Train) {
    Rng rng = Rng::derive(seed_ + static_cast<uint64_t>(epoch), 0x0e90c4);
    if (cfg_.temporal.policy == QueuePolicy::Streaming) return streaming_order(index_, rng, cfg_.temporal.streams);
    rng.shuffle(order);
  }
  return order;
}

SampleLoader::Epoch SampleLoader::epoch(int64_t epoch, int64_t start) const {
  CVTOCC_INTERNAL_CHECK(start >= 0 && start <= index_.size());
  auto order = std::make_shared<std::vector<int64_t>>(epoch_order(epoch));
  Epoch e;
  e.size_ = index_.size() - start;
  e.prefetch_ = std::make_unique<OrderedPrefetcher<Sample>>(
      e.size_,
      [this, order, start, epoch](int64_t i) {
        const int64_t pos = start + i;
        return load((*order)[static_cast<size_t>(pos)], static_cast<uint64_t>(epoch));
      },
      static_cast<int>(cfg_.loader.workers), static_cast<int>(cfg_.loader.prefetch));
  return e;
}

}  // namespace cvtocc
