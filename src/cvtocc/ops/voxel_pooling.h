// Voxel pooling of the LSS view transformer (Lift-Splat-Shoot; BEVDet's bev_pool): every frustum point
// (camera n, depth bin d, feature pixel (h, w)) carries the context feature of its pixel weighted by its depth
// probability, and the points falling in one BEV voxel are summed (spec §3.12, SOLOFusion's view transformer).
//
//   depth         (N, D, H, W)  the depth distribution of each feature pixel (softmax over D)
//   features      (N, H, W, C)  the context features, channels last
//   voxel_index   (N, D, H, W)  int64: the flat voxel of each frustum point in [0, num_voxels), or −1 (outside)
//   returns       (num_voxels, C) = Σ_{p : index(p) = v} depth(p) · features(pixel(p))
//
// The outer product depth ⊗ features (N·D·H·W·C values: 430 MB at paper scale) is never written: the kernel
// reads each point's weight and its pixel's feature row and adds the product into the voxel's row, and its
// backward reads the gradient rows back the same way. voxel_pooling_reference is the obvious formulation beside
// it: the outer product, then index_add_ over the points (autograd differentiates it).
#pragma once

#include <torch/types.h>

namespace cvtocc::ops {

torch::Tensor voxel_pooling(const torch::Tensor& depth, const torch::Tensor& features, const torch::Tensor& voxel_index,
                            int64_t num_voxels);

torch::Tensor voxel_pooling_reference(const torch::Tensor& depth, const torch::Tensor& features,
                                      const torch::Tensor& voxel_index, int64_t num_voxels);

}  // namespace cvtocc::ops
