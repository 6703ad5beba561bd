#include "cvtocc/models/view_transformer/lss_view_transformer.h"

#include <cmath>

#include <torch/nn/modules/activation.h>
#include <torch/nn/modules/linear.h>

#include "cvtocc/ops/voxel_pooling.h"

namespace cvtocc {

void ViewTransformerConfig::visit(ConfigVisitor& v) {
  field(v, "depth_bins", depth_bins, "depth bins: start, stop, step in metres (BEVDet's dbound)");
  field(v, "channels", channels, "numC_Trans: width of the context features and of the BEV");
  field(v, "downsample", downsample, "stride of the image neck's map");
  field(v, "z_range", z_range, "the BEV's one z bin: [min, max) in metres");
  field(v, "depth_channels", depth_channels, "width of the depth branch (SE, extra depth net, DCN)");
  field(v, "depth_blocks", depth_blocks, "BasicBlocks of the extra depth net");
  v.check(depth_bins.size() == 3 && depth_bins[2] > 0 && depth_bins[1] > depth_bins[0] && depth_bins[0] > 0,
          "depth_bins", "must be [start, stop, step] with 0 < start < stop and step > 0");
  v.check(channels >= 1, "channels", "must be positive");
  v.check(downsample >= 1, "downsample", "must be positive");
  v.check(z_range.size() == 2 && z_range[1] > z_range[0], "z_range", "must be [min, max) with min < max");
  v.check(depth_channels >= 1, "depth_channels", "must be positive");
  v.check(depth_blocks >= 1, "depth_blocks", "must be at least 1");
}

int64_t ViewTransformerConfig::num_bins() const {
  return static_cast<int64_t>(std::ceil((depth_bins[1] - depth_bins[0]) / depth_bins[2] - 1e-9));
}

CameraAwareSEImpl::CameraAwareSEImpl(int64_t in, int64_t out, int64_t camera_params) {
  input_conv = register_module("input_conv", torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 1)));
  fc = register_module("fc", torch::nn::Sequential(torch::nn::BatchNorm1d(camera_params),
                                                   torch::nn::Linear(camera_params, out), torch::nn::Sigmoid()));
}

torch::Tensor CameraAwareSEImpl::forward(const torch::Tensor& x, const torch::Tensor& params) {
  const auto y = input_conv(x);
  return y * fc->forward(params).view({y.size(0), y.size(1), 1, 1});
}

LSSViewTransformerImpl::LSSViewTransformerImpl(int64_t in_channels, const ViewTransformerConfig& cfg,
                                               const VoxelGrid& grid)
    : cfg_(cfg), grid_(grid) {
  const int64_t D = cfg.num_bins(), c = cfg.depth_channels;
  bins_ = torch::arange(D, torch::kFloat64) * cfg.depth_bins[2] + cfg.depth_bins[0];
  se = register_module("se", CameraAwareSE(in_channels, c, kCameraParams));
  extra_depthnet = register_module("extra_depthnet", BEVDetResNet(c, std::vector<int64_t>{cfg.depth_blocks}, std::vector<int64_t>{c}, std::vector<int64_t>{1}));
  dcn = register_module("dcn", torch::nn::Sequential(ModulatedDeformConv2dPack(c, c),
                                                     torch::nn::BatchNorm2d(torch::nn::BatchNormOptions(c))));
  depthnet = register_module("depthnet", torch::nn::Conv2d(torch::nn::Conv2dOptions(c, D, 1)));
  featnet = register_module("featnet", torch::nn::Conv2d(torch::nn::Conv2dOptions(in_channels, cfg.channels, 1)));
}

torch::Tensor LSSViewTransformerImpl::camera_parameters(const torch::Tensor& ego2img, int64_t image_h,
                                                        int64_t image_w) {
  TORCH_CHECK(ego2img.dim() == 3 && ego2img.size(1) == 4 && ego2img.size(2) == 4,
              "LSSViewTransformer: expected ego2img (N, 4, 4), got ", ego2img.sizes());
  const auto scale = torch::tensor({1.0 / static_cast<double>(image_w), 1.0 / static_cast<double>(image_h), 1.0},
                                   ego2img.options().dtype(torch::kFloat64))
                         .view({1, 3, 1});
  return (ego2img.to(torch::kFloat64).narrow(1, 0, 3) * scale).reshape({ego2img.size(0), 12}).to(torch::kFloat32);
}

ViewTransformerOutput LSSViewTransformerImpl::forward(const torch::Tensor& x, const torch::Tensor& ego2img,
                                                      int64_t image_h, int64_t image_w) {
  TORCH_CHECK(x.dim() == 4 && ego2img.dim() == 3 && ego2img.size(0) == x.size(0),
              "LSSViewTransformer: expected features (N, C, h, w) and ego2img (N, 4, 4), got ", x.sizes(), " and ",
              ego2img.sizes());
  const auto params = camera_parameters(ego2img, image_h, image_w).to(x.device(), x.scalar_type());
  auto d = se(x, params);
  d = extra_depthnet->forward(d).back();
  d = dcn->forward(d);
  return {depthnet(d), featnet(x)};
}

torch::Tensor LSSViewTransformerImpl::frustum_points(const torch::Tensor& ego2img, int64_t h, int64_t w) const {
  const auto f64 = torch::TensorOptions().dtype(torch::kFloat64);
  const double s = static_cast<double>(cfg_.downsample);
  const auto us = (torch::arange(w, f64) + 0.5) * s, vs = (torch::arange(h, f64) + 0.5) * s;
  const int64_t D = bins_.size(0);
  // Image points (D, h, w, 4) = (u·d, v·d, d, 1), back through img2ego = ego2img⁻¹.
  const auto d = bins_.view({D, 1, 1}).expand({D, h, w});
  const auto u = us.view({1, 1, w}).expand({D, h, w}), v = vs.view({1, h, 1}).expand({D, h, w});
  const auto pts = torch::stack({u * d, v * d, d, torch::ones_like(d)}, -1);  // (D, h, w, 4)
  const auto img2ego = torch::inverse(ego2img.to(torch::kCPU, torch::kFloat64));    // (N, 4, 4)
  const auto ego = torch::einsum("nij,dhwj->ndhwi", {img2ego, pts});                  // (N, D, h, w, 4)
  return ego.narrow(-1, 0, 3).contiguous();
}

torch::Tensor LSSViewTransformerImpl::frustum_cells(const torch::Tensor& ego2img, int64_t h, int64_t w) const {
  const auto p = frustum_points(ego2img, h, w);
  const auto& r = grid_.range();
  const auto& v = grid_.voxel_size();
  const auto i = torch::floor((p.select(-1, 0) - r[0]) / v[0]), j = torch::floor((p.select(-1, 1) - r[1]) / v[1]);
  const auto z = p.select(-1, 2);
  const auto inside = (i >= 0) & (i < grid_.size_x()) & (j >= 0) & (j < grid_.size_y()) & (z >= cfg_.z_range[0]) &
                      (z < cfg_.z_range[1]);
  const auto cell = (j * static_cast<double>(grid_.size_x()) + i).to(torch::kInt64);
  return torch::where(inside, cell, torch::full_like(cell, -1));
}

torch::Tensor LSSViewTransformerImpl::splat(const torch::Tensor& depth, const torch::Tensor& context,
                                            const torch::Tensor& cells) const {
  const int64_t X = grid_.size_x(), Y = grid_.size_y(), C = context.size(1);
  const auto pooled = ops::voxel_pooling(depth, context.permute({0, 2, 3, 1}), cells.to(depth.device()), X * Y);
  return pooled.t().reshape({C, Y, X});
}

int64_t LSSViewTransformerImpl::macs(int64_t h, int64_t w) const {
  const int64_t in = featnet->options.in_channels(), c = cfg_.depth_channels, D = bins_.size(0);
  int64_t total = h * w * (in * c + in * cfg_.channels + c * D);  // input_conv, featnet, depthnet
  total += extra_depthnet->macs(h, w);
  total += dcn->ptr(0)->as<ModulatedDeformConv2dPackImpl>()->macs(h, w);
  return total;
}

}  // namespace cvtocc
