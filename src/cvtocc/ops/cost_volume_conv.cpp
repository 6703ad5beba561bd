#include "cvtocc/ops/cost_volume_conv.h"

#include "cvtocc/core/precision.h"

#include <algorithm>

#include <torch/autograd.h>

#include "cvtocc/ops/conv3d_depth_slices.h"
#include "cvtocc/ops/grid_arguments.h"

namespace cvtocc::ops {

namespace {

void check(const std::vector<torch::Tensor>& frames, const torch::Tensor& mats, const std::vector<double>& scales,
           int64_t slots, const torch::Tensor& weight, const torch::Tensor& bias) {
  TORCH_CHECK(!frames.empty(), "cost_volume_conv: expected at least one frame (the current one)");
  const auto shape = frames[0].sizes();
  TORCH_CHECK(frames[0].dim() == 4, "cost_volume_conv: expected frames (C, Z, H, W), got ", shape);
  for (const auto& f : frames)
    TORCH_CHECK(f.sizes() == shape, "cost_volume_conv: frames of different shapes, ", shape, " and ", f.sizes());
  const int64_t T = static_cast<int64_t>(frames.size());
  TORCH_CHECK(T <= slots, "cost_volume_conv: ", T, " frames do not fit ", slots, " slots");
  TORCH_CHECK(mats.dim() == 3 && mats.size(0) == T, "cost_volume_conv: expected curr_to_frame (", T, ", 4, 4), got ",
              mats.sizes());
  const int64_t in = slots * static_cast<int64_t>(scales.size()) * frames[0].size(0);
  TORCH_CHECK(weight.dim() == 5 && weight.size(1) == in && weight.size(2) % 2 == 1 && weight.size(2) == weight.size(3) &&
                  weight.size(3) == weight.size(4),
              "cost_volume_conv: expected a weight (O, ", in, ", k, k, k) with odd k, got ", weight.sizes());
  TORCH_CHECK(!bias.defined() || (bias.dim() == 1 && bias.size(0) == weight.size(0)),
              "cost_volume_conv: expected a bias (", weight.size(0), "), got ", bias.sizes());
}

/// The block's convolution: stride 1, padding k / 2, no bias.
torch::Tensor convolve(const torch::Tensor& x, const torch::Tensor& w, const CostVolumeConvOptions& o) {
  const int64_t p = w.size(2) / 2;
  if (o.depth_slices && w.size(2) > 1) {
    return conv3d_depth_slices(x, w, {}, {p, p, p}, o.fused_depth_sum, o.channels_last_slices);
  }
  return torch::conv3d(x, w, {}, 1, p);
}

/// Everything a block needs to be sampled and to find its weight slice.
struct Plan {
  int64_t T, S, C, pad;
  std::vector<CostVolumeBlock> blocks;

  Plan(int64_t frames, int64_t slots, int64_t scales, const torch::Tensor& frame, int64_t block_bytes)
      : T(frames), S(scales), C(frame.size(0)), pad(slots - frames) {
    const int64_t per_scale = frame.numel() * static_cast<int64_t>(frame.element_size());
    blocks = cost_volume_blocks(T, S, per_scale, block_bytes);
  }
  /// The block's first input channel of the weight: slot pad + t, scale s, channel 0.
  int64_t first_channel(const CostVolumeBlock& b) const { return ((pad + b.frame_begin) * S + b.scale_begin) * C; }
};

/// One block of the cost volume: the frames [frame_begin, frame_end) sampled at their scales.
torch::Tensor sample_block(const std::vector<torch::Tensor>& frames, const CostVolumeBlock& b, const torch::Tensor& mats,
                           const std::vector<double>& scales, const VoxelGrid& grid, const torch::Tensor& origins,
                           SampleMask mask) {
  const std::vector<torch::Tensor> run(frames.begin() + b.frame_begin, frames.begin() + b.frame_end);
  const std::vector<double> sub(scales.begin() + b.scale_begin, scales.begin() + b.scale_end);
  return cost_volume_sample(torch::stack(run), mats.slice(0, b.frame_begin, b.frame_end), sub, grid,
                            b.frame_end - b.frame_begin, origins, mask);
}

torch::Tensor forward_blocks(const std::vector<torch::Tensor>& frames, const torch::Tensor& mats,
                             const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                             const torch::Tensor& origins, SampleMask mask, const torch::Tensor& weight,
                             const CostVolumeConvOptions& o) {
  const Plan plan(static_cast<int64_t>(frames.size()), slots, static_cast<int64_t>(scales.size()), frames[0],
                  o.block_bytes);
  torch::Tensor y;
  for (const auto& b : plan.blocks) {
    auto cost = sample_block(frames, b, mats, scales, grid, origins, mask);
    const auto w = weight.narrow(1, plan.first_channel(b), cost.size(0));
    const auto yb = convolve(cost.unsqueeze(0), w, o);
    cost = torch::Tensor();  // the block's samples go before the next block is sampled
    y = y.defined() ? y.add_(yb) : yb;
  }
  return y;
}

class CostVolumeConvFunction : public torch::autograd::Function<CostVolumeConvFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, at::TensorList frames, const torch::Tensor& weight,
                               const torch::Tensor& mats, const torch::Tensor& origins, std::vector<double> scales,
                               std::vector<double> range, std::vector<double> voxel, int64_t slots, bool strict_range,
                               int64_t block_bytes, bool depth_slices, bool fused_depth_sum,
                               bool channels_last_slices) {
    const std::vector<torch::Tensor> f(frames.begin(), frames.end());
    const VoxelGrid grid = detail::grid_from_arguments(range, voxel);
    const CostVolumeConvOptions o{block_bytes, depth_slices, fused_depth_sum, channels_last_slices};
    const auto mask = strict_range ? SampleMask::StrictRange : SampleMask::PaddingOnly;
    auto saved = f;
    saved.push_back(weight);
    saved.push_back(mats);
    saved.push_back(origins);
    ctx->save_for_backward(saved);
    ctx->saved_data["scales"] = scales;
    ctx->saved_data["range"] = range;
    ctx->saved_data["voxel"] = voxel;
    ctx->saved_data["slots"] = slots;
    ctx->saved_data["strict_range"] = strict_range;
    ctx->saved_data["block_bytes"] = block_bytes;
    ctx->saved_data["depth_slices"] = depth_slices;
    ctx->saved_data["fused_depth_sum"] = fused_depth_sum;
    ctx->saved_data["channels_last_slices"] = channels_last_slices;
    return forward_blocks(f, mats, scales, grid, slots, origins.numel() > 0 ? origins : torch::Tensor(), mask, weight, o);
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    // The recomputation below builds graphs of its own and returns gradients without one.
    TORCH_CHECK(!torch::GradMode::is_enabled(),
                "cost_volume_conv: differentiable once; its backward cannot build a graph (create_graph)");
    const auto saved = ctx->get_saved_variables();
    const int64_t T = static_cast<int64_t>(saved.size()) - 3;
    const std::vector<torch::Tensor> frames(saved.begin(), saved.begin() + T);
    const auto& weight = saved[static_cast<size_t>(T)];
    const auto& mats = saved[static_cast<size_t>(T + 1)];
    const auto origins = saved[static_cast<size_t>(T + 2)].numel() > 0 ? saved[static_cast<size_t>(T + 2)] : torch::Tensor();
    const auto scales = ctx->saved_data["scales"].toDoubleVector();
    const VoxelGrid grid = detail::grid_from_arguments(ctx->saved_data["range"].toDoubleVector(),
                                                       ctx->saved_data["voxel"].toDoubleVector());
    const int64_t slots = ctx->saved_data["slots"].toInt();
    const auto mask = ctx->saved_data["strict_range"].toBool() ? SampleMask::StrictRange : SampleMask::PaddingOnly;
    const int64_t block_bytes = ctx->saved_data["block_bytes"].toInt();
    const CostVolumeConvOptions o{block_bytes, ctx->saved_data["depth_slices"].toBool(),
                                  ctx->saved_data["fused_depth_sum"].toBool(),
                                  ctx->saved_data["channels_last_slices"].toBool()};
    const auto& grad = grads[0];

    std::vector<bool> need_frame(static_cast<size_t>(T));
    for (int64_t i = 0; i < T; ++i) need_frame[static_cast<size_t>(i)] = ctx->needs_input_grad(static_cast<size_t>(i));
    const bool need_weight = ctx->needs_input_grad(static_cast<size_t>(T));
    std::vector<torch::Tensor> grad_frames(static_cast<size_t>(T));
    torch::Tensor grad_weight = need_weight ? torch::zeros_like(weight) : torch::Tensor();

    const Plan plan(T, slots, static_cast<int64_t>(scales.size()), frames[0], block_bytes);
    for (const auto& b : plan.blocks) {
      bool any_frame = false;
      for (int64_t i = b.frame_begin; i < b.frame_end; ++i) any_frame = any_frame || need_frame[static_cast<size_t>(i)];
      if (!any_frame && !need_weight) continue;
      // Recompute the block with a graph of its own, then its gradients from the incoming one.
      torch::AutoGradMode grad_mode(true);
      // Every frame detached (a frame that needs no gradient here must not lead back into the outer graph).
      std::vector<torch::Tensor> leaves(frames.size()), inputs;
      std::vector<int64_t> owner;  // which frame each input is (-1: the weight slice)
      for (int64_t i = b.frame_begin; i < b.frame_end; ++i) {
        auto& leaf = leaves[static_cast<size_t>(i)];
        leaf = frames[static_cast<size_t>(i)].detach();
        if (!need_frame[static_cast<size_t>(i)]) continue;
        leaf.requires_grad_();
        inputs.push_back(leaf);
        owner.push_back(i);
      }
      const auto cost = sample_block(leaves, b, mats, scales, grid, origins, mask);
      const int64_t first = plan.first_channel(b);
      auto w = weight.narrow(1, first, cost.size(0)).detach();
      if (need_weight) {
        w.requires_grad_();
        inputs.push_back(w);
        owner.push_back(-1);
      }
      const auto yb = convolve(cost.unsqueeze(0), w, o);
      const auto g = torch::autograd::grad({yb}, inputs, {grad}, /*retain_graph=*/false, /*create_graph=*/false,
                                           /*allow_unused=*/true);
      for (size_t j = 0; j < g.size(); ++j) {
        if (!g[j].defined()) continue;
        if (owner[j] < 0) {
          grad_weight.narrow(1, first, cost.size(0)).copy_(g[j]);
        } else {
          auto& gf = grad_frames[static_cast<size_t>(owner[j])];
          gf = gf.defined() ? gf.add_(g[j]) : g[j];
        }
      }
    }
    torch::autograd::variable_list out(grad_frames.begin(), grad_frames.end());
    out.push_back(grad_weight);
    out.resize(out.size() + 2 + 9);  // mats, origins; the nine non-tensor arguments
    return out;
  }
};

}  // namespace

std::vector<CostVolumeBlock> cost_volume_blocks(int64_t frames, int64_t scales, int64_t bytes_per_frame_scale,
                                                int64_t block_bytes) {
  TORCH_CHECK(frames > 0 && scales > 0 && bytes_per_frame_scale > 0, "cost_volume_blocks: expected positive sizes");
  std::vector<CostVolumeBlock> blocks;
  const int64_t frame_bytes = scales * bytes_per_frame_scale;
  if (frame_bytes <= block_bytes) {  // whole frames, as many as fit
    const int64_t per = std::max<int64_t>(1, block_bytes / frame_bytes);
    for (int64_t t = 0; t < frames; t += per) blocks.push_back({t, std::min(frames, t + per), 0, scales});
    return blocks;
  }
  const int64_t per = std::max<int64_t>(1, block_bytes / bytes_per_frame_scale);  // runs of one frame's scales
  for (int64_t t = 0; t < frames; ++t)
    for (int64_t s = 0; s < scales; s += per) blocks.push_back({t, t + 1, s, std::min(scales, s + per)});
  return blocks;
}

torch::Tensor cost_volume_conv(const std::vector<torch::Tensor>& frames_in, const torch::Tensor& curr_to_frame,
                               const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                               const torch::Tensor& origins, SampleMask mask, const torch::Tensor& weight_in,
                               const torch::Tensor& bias_in, const CostVolumeConvOptions& options) {
  // A float32 island (core/precision.h): the fused head samples and convolves in float32 under autocast too.
  const Float32Island island;
  std::vector<torch::Tensor> frames;
  for (const auto& f : frames_in) frames.push_back(float32_input(f));
  const auto weight = float32_input(weight_in), bias = float32_input(bias_in);
  check(frames, curr_to_frame, scales, slots, weight, bias);
  TORCH_CHECK(options.block_bytes > 0, "cost_volume_conv: expected a positive block size, got ", options.block_bytes);
  bool grad = false;
  if (torch::GradMode::is_enabled()) {
    grad = weight.requires_grad();
    for (const auto& f : frames) grad = grad || f.requires_grad();
  }
  torch::Tensor y;
  if (!grad) {
    y = forward_blocks(frames, curr_to_frame, scales, grid, slots, origins, mask, weight, options);
  } else {
    const auto g = detail::grid_arguments(grid);
    // autograd::Function wants defined tensors: "no origins" travels as an empty one.
    const auto o = origins.defined() ? origins : torch::empty({0}, torch::kFloat64);
    y = CostVolumeConvFunction::apply(at::TensorList(frames), weight, curr_to_frame, o, scales, g.range, g.voxel, slots,
                                      mask == SampleMask::StrictRange, options.block_bytes, options.depth_slices,
                                      options.fused_depth_sum, options.channels_last_slices);
  }
  if (!bias.defined()) return y;
  return grad ? y + bias.view({1, -1, 1, 1, 1}) : y.add_(bias.view({1, -1, 1, 1, 1}));
}

torch::Tensor cost_volume_conv_reference(const std::vector<torch::Tensor>& frames, const torch::Tensor& curr_to_frame,
                                         const std::vector<double>& scales, const VoxelGrid& grid, int64_t slots,
                                         const torch::Tensor& origins, SampleMask mask, const torch::Tensor& weight,
                                         const torch::Tensor& bias) {
  check(frames, curr_to_frame, scales, slots, weight, bias);
  const auto cost = cost_volume_sample(torch::stack(frames), curr_to_frame, scales, grid, slots, origins, mask);
  return torch::conv3d(cost.unsqueeze(0), weight, bias, 1, weight.size(2) / 2);
}

}  // namespace cvtocc::ops
