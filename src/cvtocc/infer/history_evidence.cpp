#include "cvtocc/infer/history_evidence.h"

#include <algorithm>
#include <cmath>
#include <functional>

#include <torch/torch.h>

#include "cvtocc/core/error.h"
#include "cvtocc/infer/occupancy_predictor.h"
#include "cvtocc/models/bev_history.h"
#include "cvtocc/models/occupancy_network.h"
#include "cvtocc/models/fusion/cost_volume.h"
#include "cvtocc/ops/cost_volume_sampling.h"

namespace cvtocc {

namespace {
constexpr int64_t kBins = 400;  // cosine similarity in [-1, 1]

struct Histogram {
  std::vector<int64_t> bins = std::vector<int64_t>(kBins, 0);
  double sum = 0;
  int64_t n = 0;
  void add(const torch::Tensor& similarity, const torch::Tensor& mask) {
    const auto values = similarity.masked_select(mask).to(torch::kFloat64).contiguous();
    const auto index = ((values + 1.0) * 0.5 * kBins).floor().clamp(0, kBins - 1).to(torch::kLong);
    const auto counts = torch::bincount(index, {}, kBins);
    const auto c = counts.accessor<int64_t, 1>();
    for (int64_t i = 0; i < kBins; ++i) bins[static_cast<size_t>(i)] += c[i];
    sum += values.sum().item<double>();
    n += values.numel();
  }
  double mean() const { return n > 0 ? sum / static_cast<double>(n) : 0.0; }
};

struct Accumulator {
  Histogram occupied, free, objects;
};
}  // namespace

double histogram_auc(const std::vector<int64_t>& a, const std::vector<int64_t>& b) {
  CVTOCC_INTERNAL_CHECK(a.size() == b.size(), "histogram_auc: ", a.size(), " and ", b.size(), " bins");
  double na = 0, nb = 0, wins = 0, below = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    wins += static_cast<double>(a[i]) * (below + 0.5 * static_cast<double>(b[i]));
    below += static_cast<double>(b[i]);
    na += static_cast<double>(a[i]);
    nb += static_cast<double>(b[i]);
  }
  return na > 0 && nb > 0 ? wins / (na * nb) : 0.5;
}

HistoryEvidence measure_history_evidence(const ExperimentConfig& cfg, const HistoryEvidenceOptions& opts) {
  if (cfg.model.type == ModelType::SoloFusion) {
    throw usage_error("inspect-history: SOLOFusion keeps its history in image space (stereo) and as 2-D BEVs; the "
                      "diagnostic reads BEV-family feature volumes");
  }
  if (cfg.model.fusion.history_source == HistorySource::OracleLabels) {
    throw usage_error("inspect-history: the model fuses an oracle history (model.fusion.history_source=oracle_labels), "
                      "not its own BEVs: there is no feature evidence to measure");
  }
  const auto manifest = std::make_shared<const Manifest>(load_manifest(opts.data));
  validate_against_dataset(cfg, *manifest);
  OccupancyPredictor predictor(cfg, opts.weights, opts.device);
  const auto model = predictor.network();
  auto* net = dynamic_cast<OccupancyNetworkImpl*>(model.get());  // a BEVFormer-family config builds one
  CVTOCC_INTERNAL_CHECK(net != nullptr, "inspect-history: the network of a bevformer config is not OccupancyNetwork");
  net->eval();
  torch::NoGradGuard no_grad;
  const VoxelGrid grid(cfg.grid);
  const int64_t Z = grid.size_z(), H = grid.size_y(), W = grid.size_x(), E = cfg.model.encoder.embed_dims;
  if (E % Z != 0) throw usage_error("inspect-history: the BEV width ", E, " is not a multiple of the grid's ", Z, " levels");
  const int64_t C = E / Z;
  BevHistoryOptions ho;
  ho.offsets = cfg.data.temporal.test_offsets;
  ho.zero_bev_when_empty = cfg.data.temporal.zero_bev_when_empty;  // the protocol's (TSA's chain starts from it)
  BevHistory history(ho);
  std::vector<int64_t> offsets;
  for (int64_t s : cfg.data.temporal.test_offsets) {
    if (s > 0) offsets.push_back(s);
  }
  std::sort(offsets.begin(), offsets.end(), std::greater<>());
  offsets.erase(std::unique(offsets.begin(), offsets.end()), offsets.end());
  if (offsets.empty()) throw usage_error("inspect-history: the config's test offsets select no history frame");
  std::vector<Accumulator> acc(offsets.size());
  SampleLoader loader(manifest, opts.split, cfg.data, SampleMode::Test, 0);
  const int64_t n = opts.max_frames > 0 ? std::min(opts.max_frames, loader.size()) : loader.size();
  HistoryEvidence out;
  const auto options = torch::TensorOptions().dtype(torch::kFloat32).device(net->device());
  for (int64_t i = 0; i < n; ++i) {
    const Sample sample = loader.load(i);
    const PredictorFrame f = predictor_frame(sample);
    history.begin_frame(f.scene);
    const int64_t stored = history.size();
    const auto pose = f.ego2global.to(torch::kCPU, torch::kFloat64);
    const auto sel = history.select(pose, {net->num_queries(), E}, options);
    const auto bev = net->history_bev(f.images.to(net->device()), f.ego2img.to(torch::kCPU), f.image_height,
                                      f.image_width, sel.size() > 0 ? sel.bevs : torch::Tensor(),
                                      sel.size() > 0 ? sel.ego2global : torch::Tensor());
    // The selected entries are the offsets the history could serve, oldest first (none: a zero BEV or nothing,
    // which is not compared).
    std::vector<size_t> served;
    for (size_t k = 0; k < offsets.size(); ++k) {
      if (offsets[k] <= stored) served.push_back(k);
    }
    if (!served.empty() && sample.semantics.defined()) {
      ++out.frames;
      const int64_t T = sel.size() + 1;
      const auto volumes = bev_to_volume(torch::cat({sel.bevs, bev.unsqueeze(0)}), C, Z, H, W).to(torch::kCPU);
      const auto sampled = ops::cost_volume_sample(volumes.contiguous(), relative_transforms(sel.ego2global), {1.0},
                                                   grid, T);  // (T·C, Z, H, W)
      const auto current = volumes[T - 1];
      const auto sem = sample.semantics.permute({2, 1, 0}).to(torch::kLong);  // [X, Y, Z] -> (Z, Y, X)
      const auto seen = sample.valid.defined() ? sample.valid.permute({2, 1, 0}) : torch::ones_like(sem, torch::kBool);
      const auto occupied = sem != manifest->free_label;
      // The objects: occupied voxels above the level that holds the ground (z = 0).
      const int64_t ground_level = static_cast<int64_t>(std::floor(-cfg.grid.point_cloud_range[2] / cfg.grid.voxel_size[2]));
      const auto above_ground = (torch::arange(Z) > ground_level).view({Z, 1, 1}).expand_as(occupied);
      const auto current_norm = current.norm(2, 0);
      CVTOCC_INTERNAL_CHECK(static_cast<int64_t>(served.size()) == T - 1, "inspect-history: ", served.size(),
                            " offsets for ", T - 1, " history frames");
      for (int64_t k = 0; k + 1 < T; ++k) {
        const auto h = sampled.slice(0, k * C, (k + 1) * C);
        const auto h_norm = h.norm(2, 0);
        const auto similarity = (h * current).sum(0) / (h_norm * current_norm).clamp_min(1e-12);
        const auto in_range = (h_norm > 0) & (current_norm > 0) & seen;
        auto& a = acc[served[static_cast<size_t>(k)]];
        a.occupied.add(similarity, in_range & occupied);
        a.free.add(similarity, in_range & ~occupied);
        a.objects.add(similarity, in_range & occupied & above_ground);
      }
    }
    history.push(bev, pose);
  }
  for (size_t k = 0; k < offsets.size(); ++k) {
    const auto& a = acc[k];
    HistoryEvidenceRow r;
    r.offset = offsets[k];
    r.occupied = a.occupied.n;
    r.free = a.free.n;
    r.occupied_mean = a.occupied.mean();
    r.free_mean = a.free.mean();
    r.auc = histogram_auc(a.occupied.bins, a.free.bins);
    r.objects = a.objects.n;
    r.objects_mean = a.objects.mean();
    r.objects_auc = histogram_auc(a.objects.bins, a.free.bins);
    out.rows.push_back(r);
  }
  return out;
}

}  // namespace cvtocc
