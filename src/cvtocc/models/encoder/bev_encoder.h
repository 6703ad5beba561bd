// The BEV encoder (spec §3.5): pillar reference points projected into every camera, then a stack of
// post-norm layers, each (cross_attn, norm, ffn, norm), or with temporal self-attention first
// (self_attn, norm, cross_attn, norm, ffn, norm) for the BEVFormer baseline.
// Parameter names: layers.{i}.attentions.{k}.*, layers.{i}.ffns.0.layers.{0.0,1}.*, layers.{i}.norms.{k}.*
#pragma once

#include <vector>

#include <torch/nn/module.h>
#include <torch/nn/modules/container/modulelist.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/normalization.h>

#include "cvtocc/core/config.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/models/encoder/spatial_cross_attention.h"
#include "cvtocc/models/encoder/temporal_self_attention.h"
#include "cvtocc/models/layer_macs.h"

namespace cvtocc {

struct EncoderConfig {
  int64_t embed_dims = 256;
  int64_t num_layers = 4;
  int64_t num_heads = 8;
  int64_t num_levels = 4;
  int64_t num_points = 4;
  int64_t num_points_in_pillar = 4;
  int64_t ffn_channels = 512;
  double dropout = 0.1;
  int64_t tsa_points = 4;
  void visit(ConfigVisitor& v);
};

/// Pillar reference points in the ego frame (A, H·W, 3) float32: x = (w + 0.5)/W·(x_max − x_min) + x_min,
/// likewise y, and z = linspace(0.5, Z − 0.5, A)/Z·Z + z_min with Z the range height, computed in float32 as
/// the official code does; q = h·W + w.
torch::Tensor pillar_reference_points(const VoxelGrid& grid, int64_t num_anchors);

/// BEV cell centres (H·W, 2) normalised: ((w + 0.5)/W, (h + 0.5)/H), float32.
torch::Tensor bev_reference_points_2d(int64_t bev_h, int64_t bev_w);

struct CameraSampling {
  torch::Tensor reference_points_cam;  ///< (N_cam, Q, A, 2) normalised (u, v)
  torch::Tensor bev_mask;              ///< (N_cam, Q, A) bool: depth > 1e-5, 0 < u, v < 1 strictly
};
/// Projects the anchors (A, Q, 3) through ego2img (N_cam, 4, 4) in float32 (spec §3.5 point_sampling);
/// the image size is the padded size the features were computed on.
CameraSampling project_pillars(const torch::Tensor& anchors, const torch::Tensor& ego2img, int64_t image_h,
                               int64_t image_w);

/// mmcv FFN: x + Dropout(Linear(Dropout(ReLU(Linear(x))))) under the names layers.0.0 and layers.1.
class FeedForwardImpl : public torch::nn::Module {
 public:
  FeedForwardImpl(int64_t embed_dims, int64_t hidden, double dropout);
  torch::Tensor forward(const torch::Tensor& x);
  torch::nn::ModuleList layers{nullptr};
};
TORCH_MODULE(FeedForward);

/// What every layer reads besides its query.
struct EncoderInputs {
  torch::Tensor value;                 ///< (N_cam, S, E) flattened features with camera and level embeddings
                                       ///< (F·N_cam cameras, frame-major, for F frames at once)
  torch::Tensor spatial_shapes;        ///< (levels, 2) int64
  torch::Tensor level_start_index;     ///< (levels) int64
  CameraSampling sampling;
  // temporal self-attention only
  torch::Tensor bev_pos;               ///< (Q, E)
  torch::Tensor tsa_value;             ///< (2, Q, E) [previous BEV; initial query], or undefined (no history)
  torch::Tensor ref_2d;                ///< (Q, 2)
  int64_t bev_h = 0, bev_w = 0;
};

class BEVEncoderLayerImpl : public torch::nn::Module {
 public:
  BEVEncoderLayerImpl(const EncoderConfig& cfg, int64_t num_cams, bool temporal_self_attention);
  torch::Tensor forward(const torch::Tensor& query, const EncoderInputs& in);
  int64_t macs(int64_t Q, int64_t num_cams, int64_t S) const;

  torch::nn::ModuleList attentions{nullptr}, ffns{nullptr}, norms{nullptr};

 private:
  bool tsa_;
};
TORCH_MODULE(BEVEncoderLayer);

class BEVEncoderImpl : public torch::nn::Module {
 public:
  BEVEncoderImpl(const EncoderConfig& cfg, int64_t num_cams, bool temporal_self_attention);
  /// bev_query (Q, E) -> bev_embed (Q, E); without temporal self-attention also F frames at once, (F, Q, E) with
  /// the inputs of F·N_cam cameras frame-major (SpatialCrossAttention::forward) -> (F, Q, E).
  torch::Tensor forward(const torch::Tensor& bev_query, const EncoderInputs& in);
  /// The official re-initialisation of the attentions (after the transformer-wide xavier pass).
  void reset_attention_parameters();
  int64_t macs(int64_t Q, int64_t num_cams, int64_t S) const;
  /// The profiler range of layer i in forward() (layer_macs.h).
  static std::string layer_range(int64_t i) { return layer_scope("encoder.layers." + std::to_string(i)); }

  torch::nn::ModuleList layers{nullptr};
};
TORCH_MODULE(BEVEncoder);

}  // namespace cvtocc
