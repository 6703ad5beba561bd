#include "cvtocc/train/training_step.h"

#include <chrono>
#include <cmath>

#include <torch/torch.h>

#include "cvtocc/core/device.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/random.h"

namespace cvtocc {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

std::vector<int64_t> rank_epoch_positions(int64_t first_step, int64_t steps, int64_t per_rank, int rank, int ranks) {
  const int64_t batch = per_rank * ranks;
  std::vector<int64_t> out;
  for (int64_t k = first_step; k < steps; ++k) {
    for (int64_t j = 0; j < per_rank; ++j) out.push_back(k * batch + rank * per_rank + j);
  }
  return out;
}

StepOutcome training_step(OccupancyModelImpl& net, AdamW& optimizer, const OccupancyLossConfig& loss_cfg,
                          const std::vector<const Sample*>& samples, double lr, double grad_clip,
                          const StepSync& sync, TrainingPrecision precision) {
  CVTOCC_INTERNAL_CHECK(!samples.empty() && sync.global_samples >= static_cast<int64_t>(samples.size()),
                        "training_step: ", samples.size(), " samples of ", sync.global_samples);
  StepOutcome out;
  out.device = net.device();
  optimizer.set_lr(lr);
  net.train();
  optimizer.zero_grad();
  const int64_t n = sync.global_samples;
  double loss_sum = 0.0;
  std::map<std::string, double> term_sums;
  for (size_t i = 0; i < samples.size(); ++i) {
    const Sample& sample = *samples[i];
    const int64_t T = sample.T();
    // The batch moves to the device once: images and labels (a no-op on the CPU); poses stay on the host.
    const auto images = sample.images.to(out.device);
    const auto semantics = sample.semantics.to(out.device, torch::kLong);
    const auto valid = sample.valid.defined() ? sample.valid.to(out.device) : sample.valid;
    TrainingQueue queue;
    queue.images = images;
    queue.ego2img = sample.ego2img;
    queue.ego2global = sample.ego2global;
    queue.prev_bev_exists = sample.prev_bev_exists;
    queue.queue_semantics = sample.queue_semantics;
    queue.image_h = sample.image_height;
    queue.image_w = sample.image_width;
    queue.scene = sample.scenes.back();
    queue.frame_index = sample.frame_indices.back();
    StreamState* stream = nullptr;
    if (net.trains_by_streaming()) {
      // One frame, the history its stream's state (spec §3.12): the frames before it in its scene.
      CVTOCC_INTERNAL_CHECK(T == 1 && sample.stream >= 0 && sample.stream < static_cast<int64_t>(sync.streams.size()),
                            "training_step: a streaming network trains frames of its streams with their states");
      stream = sync.streams[static_cast<size_t>(sample.stream)];
    }
    const auto t = Clock::now();
    double history_seconds = 0.0;
    NetworkOutput result;
    {
      const AutocastScope autocast(precision, out.device);
      result = net.train_forward(queue, stream, &history_seconds);
    }
    if (i == 0) out.history_frames = result.history_frames;
    out.seconds.history += history_seconds;
    // The losses are a float32 island: under bfloat16 autocast the logits come back to float32 first.
    const auto terms = occupancy_losses(loss_cfg, float32_input(result.logits), semantics, valid,
                                        float32_input(result.refine_logits));
    torch::Tensor total;
    for (const auto& [name, term] : terms) total = total.defined() ? total + term : term;
    const double loss = total.item<double>();
    loss_sum += loss;
    for (const auto& [name, term] : terms) term_sums[name] += term.item<double>();
    out.seconds.forward += seconds_since(t) - history_seconds;

    const auto backward_start = Clock::now();
    // Weight 1 / n: the step's loss is the mean over its n samples (exactly the sample's own loss when n = 1).
    // The step's last backward launches the finished gradient buckets while it runs (overlap on).
    const bool last = i + 1 == samples.size();
    if (std::isfinite(loss)) {
      const auto weighted = n == 1 ? total : total / static_cast<double>(n);
      if (last && sync.gradients) sync.gradients->arm(weighted);
      weighted.backward();
    } else if (last && sync.gradients) {
      sync.gradients->arm(torch::Tensor());  // no backward: reduce() launches every bucket
    }
    synchronize(out.device);  // the device's queue, so that the seconds are the backward's
    out.seconds.backward += seconds_since(backward_start);
  }

  auto t = Clock::now();
  // The gradients first: buckets the backward launched come first in every rank's sequence of collectives.
  if (sync.gradients && sync.comm) sync.gradients->reduce(*sync.comm, 1.0, "the gradient all-reduce");
  if (sync.comm && sync.comm->size() > 1) {
    std::vector<double> sums{loss_sum};
    for (const auto& [name, s] : term_sums) sums.push_back(s);
    sums = sync.comm->all_reduce_sum(sums, "the step's losses");
    loss_sum = sums[0];
    size_t k = 1;
    for (auto& [name, s] : term_sums) s = sums[k++];
  }
  out.seconds.communication = seconds_since(t);
  out.loss = n == 1 ? loss_sum : loss_sum / static_cast<double>(n);
  for (const auto& [name, s] : term_sums) out.terms[name] = n == 1 ? s : s / static_cast<double>(n);

  t = Clock::now();
  out.update = guarded_step(optimizer, out.loss, grad_clip);
  synchronize(out.device);
  out.seconds.optimizer = seconds_since(t);
  return out;
}

std::unique_ptr<OrderedPrefetcher<Sample>> rank_epoch_samples(const SampleLoader& loader, int64_t epoch,
                                                             int64_t first_step, int64_t steps, int64_t per_rank,
                                                             int rank, int ranks) {
  const auto order = std::make_shared<std::vector<int64_t>>(loader.epoch_order(epoch));
  const std::vector<int64_t> mine = rank_epoch_positions(first_step, steps, per_rank, rank, ranks);
  const int64_t streams =
      loader.config().temporal.policy == QueuePolicy::Streaming ? loader.config().temporal.streams : 1;
  return std::make_unique<OrderedPrefetcher<Sample>>(
      static_cast<int64_t>(mine.size()),
      [&loader, order, mine, epoch, streams](int64_t i) {
        const int64_t pos = mine[static_cast<size_t>(i)];
        auto s = loader.load((*order)[static_cast<size_t>(pos)], static_cast<uint64_t>(epoch));
        s.stream = pos % streams;  // streaming_order takes the streams in turn
        return s;
      },
      static_cast<int>(loader.config().loader.workers), static_cast<int>(loader.config().loader.prefetch));
}

StepOutcome rank_training_step(OccupancyModelImpl& net, AdamW& optimizer, const OccupancyLossConfig& loss_cfg,
                               const std::vector<const Sample*>& samples, double lr, double grad_clip,
                               const StepSync& sync, uint64_t seed, int64_t step_index,
                               TrainingPrecision precision) {
  if (sync.comm && sync.comm->size() > 1) {
    torch::manual_seed(Rng::derive(seed, static_cast<uint64_t>(step_index), static_cast<uint64_t>(sync.comm->rank()),
                                   0x0d15cULL)
                           .next_u64());
    broadcast_from_root(*sync.comm, net.buffers(), "the buffers' broadcast from rank 0");
  }
  return training_step(net, optimizer, loss_cfg, samples, lr, grad_clip, sync, precision);
}

StepOutcome training_step(OccupancyModelImpl& net, AdamW& optimizer, const OccupancyLossConfig& loss_cfg,
                          const Sample& sample, double lr, double grad_clip) {
  return training_step(net, optimizer, loss_cfg, std::vector<const Sample*>{&sample}, lr, grad_clip);
}

}  // namespace cvtocc
