// cvtocc inspect-history: whether a trained model's history carries evidence of the surfaces (infer/history_evidence.h).
#include <cstdio>

#include <nlohmann/json.hpp>

#include "cli_common.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/infer/history_evidence.h"

namespace cvtocc::cli {

void register_inspect_history_command(CLI::App& app, const GlobalOptions& globals) {
  struct Options {
    ConfigOptions config;
    std::string data, ckpt, split = "val", json;
    int64_t max_frames = 0;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand(
      "inspect-history",
      "does the history carry evidence of the surfaces? an AUC per history frame");
  opts->config.add_to(cmd, true);
  cmd->add_option("-d,--data", opts->data, "dataset folder (manifest.json)")->required();
  cmd->add_option("-k,--ckpt", opts->ckpt, "weights or training checkpoint")->required();
  cmd->add_option("--split", opts->split, "manifest split to stream");
  cmd->add_option("--max-frames", opts->max_frames, "only the split's first N frames; default (or 0): all")
      ->check(CLI::Range(int64_t{0}, int64_t{1} << 40));
  cmd->add_option("--json", opts->json, "also write the figures as JSON to this file; default: none");
  cmd->callback([opts, &globals]() {
    const ExperimentConfig cfg = opts->config.resolve();
    HistoryEvidenceOptions o;
    o.data = opts->data;
    o.weights = opts->ckpt;
    o.split = opts->split;
    o.max_frames = opts->max_frames;
    o.device = globals.compute_device;
    const auto e = measure_history_evidence(cfg, o);
    std::printf("history evidence of %s over %lld frames of split %s (cosine similarity of the voxel's channels, "
                "history sampled at the current voxel)\n",
                opts->ckpt.c_str(), static_cast<long long>(e.frames), opts->split.c_str());
    std::printf("| offset | occupied voxels | free voxels | similarity, occupied | similarity, free | AUC | object voxels "
                "(above the ground) | similarity, objects | AUC, objects |\n|---|---|---|---|---|---|---|---|---|\n");
    nlohmann::json rows = nlohmann::json::array();
    for (const auto& r : e.rows) {
      std::printf("| %lld frames | %lld | %lld | %.4f | %.4f | %.4f | %lld | %.4f | %.4f |\n",
                  static_cast<long long>(r.offset), static_cast<long long>(r.occupied),
                  static_cast<long long>(r.free), r.occupied_mean, r.free_mean, r.auc,
                  static_cast<long long>(r.objects), r.objects_mean, r.objects_auc);
      rows.push_back({{"offset", r.offset}, {"occupied", r.occupied}, {"free", r.free},
                      {"occupied_mean", r.occupied_mean}, {"free_mean", r.free_mean}, {"auc", r.auc},
                      {"objects", r.objects}, {"objects_mean", r.objects_mean}, {"objects_auc", r.objects_auc}});
    }
    if (!opts->json.empty()) {
      const nlohmann::json j = {{"weights", opts->ckpt}, {"data", opts->data}, {"split", opts->split},
                                {"frames", e.frames}, {"rows", rows}};
      write_text_atomically(opts->json, j.dump(2) + "\n");
    }
  });
}

}  // namespace cvtocc::cli
