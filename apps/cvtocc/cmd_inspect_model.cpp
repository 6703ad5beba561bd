// cvtocc inspect-model: the network a config builds: parameter names, shapes and counts, and
// multiply-accumulates per stage at the config's input size.
#include <cstdio>
#include <iostream>
#include <map>

#include <nlohmann/json.hpp>
#include <torch/torch.h>

#include "cli_common.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/models/occupancy_model.h"
#include "cvtocc/models/solofusion_network.h"
#include "cvtocc/models/state_dict.h"
#include "cvtocc/synth/camera_rig.h"

namespace cvtocc::cli {

namespace {
std::string shape_string(const torch::Tensor& t) {
  std::string s = "[";
  for (int64_t i = 0; i < t.dim(); ++i) s += (i ? ", " : "") + std::to_string(t.size(i));
  return s + "]";
}

std::string group_of(const std::string& key) {
  static const std::vector<std::pair<std::string, std::string>> groups{
      {"img_backbone.", "backbone"},
      {"img_neck.", "neck"},
      {"pts_bbox_head.transformer.encoder.", "encoder"},
      {"pts_bbox_head.transformer.costvolume.", "temporal_fusion"},
      {"pts_bbox_head.transformer.concatconv.", "temporal_fusion"},
      {"pts_bbox_head.transformer.decoder.", "decoder"},
      {"pts_bbox_head.transformer.predicter.", "decoder"},
      // SOLOFusion (spec §3.12): the groups of its macs_per_stage.
      {"stereo_neck.", "neck"},
      {"img_view_transformer.", "view_transformer"},
      {"pre_process_net.", "view_transformer"},
      {"embed.", "view_transformer"},
      {"stereo.", "stereo"},
      {"history_fusion.", "temporal_fusion"},
      {"img_bev_encoder_backbone.", "bev_encoder"},
      {"img_bev_encoder_neck.", "bev_encoder"},
      {"pts_bbox_head.conv_layers.", "decoder"},
      {"pts_bbox_head.aspp_head.", "decoder"},
      {"pts_bbox_head.deconv.", "decoder"},
      {"pts_bbox_head.predicter.", "decoder"},
  };
  for (const auto& [prefix, name] : groups) {
    if (key.rfind(prefix, 0) == 0) return name;
  }
  return "head (embeddings)";
}
}  // namespace

void register_inspect_model_command(CLI::App& app, const GlobalOptions& /*globals*/) {
  struct Options {
    ConfigOptions config;
    bool names = true;
    std::string json;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("inspect-model", "list the network's parameters (official names) and MACs per stage");
  opts->config.add_to(cmd, false);
  cmd->add_flag("!--no-names", opts->names, "print only the per-stage summary; default: every parameter too");
  cmd->add_option("--json", opts->json, "also write the summary as JSON (atomically); default: none");
  cmd->callback([opts]() {
    const ExperimentConfig cfg = opts->config.resolve();
    const OccupancyModel net = make_occupancy_model(cfg.model, cfg.grid);
    std::map<std::string, std::pair<int64_t, int64_t>> per_group;  // total, trainable
    int64_t total = 0, trainable = 0;
    nlohmann::json j;
    j["config"] = opts->config.file;
    for (const auto& p : net->named_parameters(true)) {
      const auto& t = p.value();
      auto& g = per_group[group_of(p.key())];
      g.first += t.numel();
      total += t.numel();
      if (t.requires_grad()) {
        g.second += t.numel();
        trainable += t.numel();
      }
      if (opts->names) {
        std::printf("%-90s %-22s %11lld%s\n", p.key().c_str(), shape_string(t).c_str(),
                    static_cast<long long>(t.numel()), t.requires_grad() ? "" : "  frozen");
      }
      j["parameters"].push_back({{"name", p.key()}, {"shape", t.sizes().vec()}, {"trainable", t.requires_grad()}});
    }
    for (const auto& b : net->named_buffers(true)) {
      if (opts->names) std::printf("%-90s %-22s %11s  buffer\n", b.key().c_str(), shape_string(b.value()).c_str(), "");
      j["buffers"].push_back({{"name", b.key()}, {"shape", b.value().sizes().vec()}, {"dtype", std::string(c10::toString(b.value().scalar_type()))}});
    }
    const int64_t H = cfg.model.input_size[0], W = cfg.model.input_size[1];
    const auto macs = net->macs_per_stage(H, W);
    std::printf("\nparameters: %lld (%lld trainable)\n", static_cast<long long>(total), static_cast<long long>(trainable));
    std::printf("%-20s %14s %14s\n", "group", "parameters", "trainable");
    for (const auto& [g, n] : per_group) {
      std::printf("%-20s %14lld %14lld\n", g.c_str(), static_cast<long long>(n.first), static_cast<long long>(n.second));
      j["groups"][g] = {{"parameters", n.first}, {"trainable", n.second}};
    }
    std::printf("\nmultiply-accumulates at %lld x %lld x %lld cameras, grid %lld x %lld x %lld:\n",
                static_cast<long long>(H), static_cast<long long>(W), static_cast<long long>(cfg.model.num_cameras),
                static_cast<long long>(net->grid().size_x()), static_cast<long long>(net->grid().size_y()),
                static_cast<long long>(net->grid().size_z()));
    int64_t sum = 0;
    for (const auto& [stage, n] : macs) {
      std::printf("%-20s %10.2f GMAC\n", stage.c_str(), n / 1e9);
      j["macs"][stage] = n;
      sum += n;
    }
    std::printf("%-20s %10.2f GMAC\n", "total", sum / 1e9);
    const auto* solofusion = dynamic_cast<const SoloFusionNetworkImpl*>(net.get());
    if (solofusion && (cfg.model.num_cameras == 5 || cfg.model.num_cameras == 6)) {
      // How densely the LSS splat fills the BEV: its frustum points for the synthetic rig at the input size.
      const auto ego2img = stack_ego2img(
          synth::make_rig(cfg.model.num_cameras == 5 ? synth::RigKind::Waymo5 : synth::RigKind::Nuscenes6, W, H));
      const int64_t ds = cfg.model.solofusion.view_transformer.downsample;
      const auto cells = solofusion->img_view_transformer->frustum_cells(ego2img, H / ds, W / ds);
      const auto inside = cells.ge(0);
      const int64_t points = cells.numel(), in_bev = inside.sum().item<int64_t>();
      const int64_t reached = in_bev > 0 ? std::get<0>(torch::_unique(cells.masked_select(inside))).numel() : 0;
      const int64_t Q = net->grid().num_bev_cells();
      std::printf("\nfrustum (the synthetic rig at %lld x %lld): %lld points, %lld inside the BEV, reaching %lld of its "
                  "%lld cells (%.1f %%)\n",
                  static_cast<long long>(H), static_cast<long long>(W), static_cast<long long>(points),
                  static_cast<long long>(in_bev), static_cast<long long>(reached), static_cast<long long>(Q),
                  100.0 * static_cast<double>(reached) / static_cast<double>(Q));
      j["frustum"] = {{"points", points}, {"inside_bev", in_bev}, {"cells_reached", reached}, {"bev_cells", Q}};
    }
    j["parameters_total"] = total;
    j["parameters_trainable"] = trainable;
    j["input_size"] = cfg.model.input_size;
    if (!opts->json.empty()) write_text_atomically(opts->json, j.dump(2) + "\n");
  });
}

}  // namespace cvtocc::cli
