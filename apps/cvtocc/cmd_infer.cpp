// cvtocc infer: streams a split (or one scene) through the OccupancyPredictor and writes prediction files.
#include <cstdio>

#include "cli_common.h"
#include "cvtocc/core/folder_lock.h"
#include "cvtocc/infer/stream_runner.h"

namespace cvtocc::cli {

void register_infer_command(CLI::App& app, const GlobalOptions& globals) {
  struct Options {
    ConfigOptions config;
    std::string data, ckpt, out, split = "val", scene;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("infer", "stream frames through the network: prediction files, per-frame latency and memory");
  opts->config.add_to(cmd, true);
  cmd->add_option("-d,--data", opts->data, "dataset folder (manifest.json)")->required();
  cmd->add_option("-k,--ckpt", opts->ckpt, "weights or training checkpoint")->required();
  cmd->add_option("-o,--out", opts->out, "output folder: <scene>/<frame>.npz, latency.jsonl, summary.json")->required();
  cmd->add_option("--split", opts->split, "manifest split to stream");
  cmd->add_option("--scene", opts->scene, "only this scene; default: every scene of the split");
  cmd->callback([opts, &globals]() {
    const ExperimentConfig cfg = opts->config.resolve();
    const FolderLock lock(opts->out, "infer");
    InferOptions o;
    o.data = opts->data;
    o.weights = opts->ckpt;
    o.device = globals.compute_device;
    o.out = opts->out;
    o.split = opts->split;
    o.scene = opts->scene;
    const auto s = run_inference(cfg, o);
    std::printf("streamed %lld frames: %.3f s per frame (median %.3f, max %.3f); peak memory %.0f MiB, BEV history %.1f MiB\n",
                (long long)s.frames, s.mean_seconds, s.median_seconds, s.max_seconds, s.peak_rss_bytes / double(1 << 20),
                s.history_peak_bytes / double(1 << 20));
    std::printf("predictions: %s\n", opts->out.c_str());
  });
}


}  // namespace cvtocc::cli
