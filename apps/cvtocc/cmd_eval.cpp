// cvtocc eval: the Occ3D protocol and the paper's splits, for a model (--ckpt) or a prediction folder (--pred-dir).
#include <cstdio>

#include <optional>

#include "cli_common.h"
#include "cvtocc/core/folder_lock.h"
#include "cvtocc/eval/evaluate.h"
#include "cvtocc/eval/occupancy_evaluator.h"

namespace cvtocc::cli {

void register_eval_command(CLI::App& app, const GlobalOptions& globals) {
  struct Options {
    ConfigOptions config;
    std::string data, out, ckpt, pred_dir, method;
    bool save_predictions = false;
    bool no_rayiou = false;
    std::vector<double> decision_sweep;
    std::string history;
    RankOptions ranks;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("eval", "score a model (--ckpt) or prediction files (--pred-dir): report.json, report.md");
  opts->config.add_to(cmd, false);
  cmd->add_option("-d,--data", opts->data, "dataset folder (manifest.json)")->required();
  cmd->add_option("-o,--out", opts->out, "report folder (report.json, report.md)")->required();
  cmd->add_option("-k,--ckpt", opts->ckpt, "weights or training checkpoint to stream through (needs --config); default: none");
  cmd->add_option("-p,--pred-dir", opts->pred_dir,
                  "score PRED_DIR/<scene>/<frame>.npz from any method instead of a model; default: none");
  cmd->add_option("--method", opts->method, "a name for the method in the report; default: model / prediction files");
  cmd->add_flag("--save-predictions", opts->save_predictions,
                "with --ckpt: also write OUT/predictions/<scene>/<frame>.npz; default: off");
  cmd->add_flag("--no-rayiou", opts->no_rayiou,
                "score the voxel mIoU only (eval.ray_iou.enabled=false; RayIoU casts up to 8 x 8,280 query rays per Waymo frame); "
                "default: both");
  cmd->add_option("--decision-sweep", opts->decision_sweep,
                  "with --ckpt, a diagnostic: also score the decision at these eval.logit_adjustment values "
                  "(comma-separated, e.g. 0,0.5,1,2) in the same pass (report.json decision_sweep); default: none")
      ->delimiter(',')
      ->check(in_range(-100, 100));
  cmd->add_option("--history", opts->history,
                  "with --ckpt, the history the model sees (eval.history): frames (the protocol) | copies (the current "
                  "frame in every slot) | shuffled (another scene's frames, this scene's poses) | none (no history); "
                  "default: the config's, frames")
      ->check(CLI::IsMember({"frames", "copies", "shuffled", "none"}));
  opts->ranks.add_to(cmd, "with --ckpt, stream the split's scenes");
  cmd->callback([opts, &globals]() {
    RankSetup ranks = setup_ranks(globals, opts->ranks, "eval");
    if (ranks.launcher) {
      std::printf("evaluated with %d ranks: %s/report.json and report.md\n", opts->ranks.nproc, opts->out.c_str());
      return;
    }
    if (!opts->ckpt.empty() && opts->config.file.empty()) {
      throw usage_error("eval --ckpt: --config is required (the network the weights belong to)");
    }
    // One writer per report folder: rank 0, which writes it.
    std::optional<FolderLock> lock;
    if (!ranks.comm || ranks.comm->is_root()) lock.emplace(opts->out, "eval");
    ExperimentConfig cfg = opts->config.resolve();
    if (opts->no_rayiou) cfg.eval.ray_iou.enabled = false;
    if (!opts->history.empty()) {
      if (opts->ckpt.empty()) throw usage_error("eval --history: needs --ckpt (prediction files have no history)");
      for (const auto& [name, value] : history_ablation_names()) {
        if (opts->history == name) cfg.eval.history = value;
      }
    }
    EvalOptions e;
    e.data = opts->data;
    e.out = opts->out;
    e.weights = opts->ckpt;
    e.pred_dir = opts->pred_dir;
    e.config_file = opts->config.file;
    e.method = opts->method;
    e.save_predictions = opts->save_predictions;
    e.decision_sweep = opts->decision_sweep;
    e.device = ranks.device;
    e.comm = ranks.comm.get();
    if (!e.decision_sweep.empty() && e.weights.empty()) {
      throw usage_error("eval --decision-sweep: needs --ckpt (prediction files carry no logits)");
    }
    const auto report = evaluate(cfg, e);
    if (ranks.comm && !ranks.comm->is_root()) return;
    std::fputs(report_markdown(report).c_str(), stdout);
    std::printf("\nwrote %s/report.json and report.md\n", opts->out.c_str());
  });
}

}  // namespace cvtocc::cli
