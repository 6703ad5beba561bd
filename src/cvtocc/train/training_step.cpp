#include "cvtocc/train/training_step.h"

#include <chrono>
#include <cmath>

#include <torch/torch.h>

#include "cvtocc/core/device.h"
#include "cvtocc/models/bev_history.h"

namespace cvtocc {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) { return std::chrono::duration<double>(Clock::now() - t).count(); }

StepOutcome training_step(OccupancyNetworkImpl& net, AdamW& optimizer, const OccupancyLossConfig& loss_cfg,
                          const Sample& sample, double lr, double grad_clip) {
  StepOutcome out;
  const int64_t T = sample.T();
  out.device = net.device();
  // The batch moves to the device once: images and labels (a no-op on the CPU); poses stay on the host.
  const auto images = sample.images.to(out.device);
  const auto semantics = sample.semantics.to(out.device, torch::kLong);
  const auto valid = sample.valid.defined() ? sample.valid.to(out.device) : sample.valid;
  optimizer.set_lr(lr);
  net.train();
  auto t = Clock::now();
  const auto history = training_history(net, images, sample.ego2img, sample.ego2global, sample.prev_bev_exists,
                                        sample.image_height, sample.image_width);
  out.history_frames = history.size();
  synchronize(out.device);
  out.seconds.history = seconds_since(t);

  t = Clock::now();
  const auto result = net.forward(images[T - 1], sample.ego2img[T - 1], sample.image_height, sample.image_width,
                                  history.bevs, history.ego2global);
  const auto terms = occupancy_losses(loss_cfg, result.logits, semantics, valid, result.refine_logits);
  torch::Tensor total;
  for (const auto& [name, term] : terms) total = total.defined() ? total + term : term;
  out.loss = total.item<double>();
  for (const auto& [name, term] : terms) out.terms[name] = term.item<double>();
  out.seconds.forward = seconds_since(t);

  t = Clock::now();
  optimizer.zero_grad();
  if (std::isfinite(out.loss)) total.backward();
  synchronize(out.device);  // the device's queue, so that the seconds are the backward's
  out.seconds.backward = seconds_since(t);

  t = Clock::now();
  out.update = guarded_step(optimizer, out.loss, grad_clip);
  synchronize(out.device);
  out.seconds.optimizer = seconds_since(t);
  return out;
}

}  // namespace cvtocc
