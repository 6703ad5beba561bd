// cvtocc train: trains a config on a dataset folder (spec §4), with checkpoints and --resume.
#include <csignal>
#include <cstdio>
#include <map>

#include <spdlog/spdlog.h>

#include "cli_common.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/core/stop_request.h"
#include "cvtocc/models/model_config.h"
#include "cvtocc/train/trainer.h"

namespace cvtocc::cli {

void register_train_command(CLI::App& app, const GlobalOptions& globals) {
  struct Options {
    ConfigOptions config;
    TrainOptions train;
    std::string data, work_dir;
    RankOptions ranks;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("train", "train a config on a dataset folder (checkpoints, --resume, JSONL log)");
  opts->config.add_to(cmd, true);
  cmd->add_option("-d,--data", opts->data, "dataset folder (manifest.json)")->required();
  cmd->add_option("-w,--work-dir", opts->work_dir,
                  "output folder: config.yaml, train.jsonl, checkpoints/, model.safetensors")->required();
  cmd->add_flag("--resume", opts->train.resume,
                "continue from WORK_DIR/checkpoints/latest.safetensors; default: start afresh");
  cmd->add_flag("--force", opts->train.overwrite,
                "start afresh in a WORK_DIR that holds an earlier run, replacing its weights, checkpoints and log; "
                "default: refuse")
      ->excludes(cmd->get_option("--resume"));
  opts->ranks.add_to(cmd, "train");
  cmd->add_option("--abort-after-step", opts->train.abort_after_step,
                  "testing: kill the process right after this step, as a crash would; default: 0 (never)")
      ->check(non_negative());
  cmd->add_option("--abort-signal", opts->train.abort_signal,
                  "testing: with --abort-after-step, the signal it raises: KILL (a crash) or TERM, INT, USR1 (a stop "
                  "that saves a checkpoint); default: KILL")
      ->transform(CLI::CheckedTransformer(std::map<std::string, int>{{"KILL", SIGKILL}, {"TERM", SIGTERM},
                                                                      {"INT", SIGINT}, {"USR1", SIGUSR1}}));
  cmd->add_option("--abort-rank", opts->train.abort_rank,
                  "testing: with --abort-after-step, the rank that is killed; default: 0")
      ->check(non_negative());
  cmd->callback([opts, &globals]() {
    // SIGTERM, SIGINT and SIGUSR1 stop training after the step in progress, with a checkpoint (exit code 75); the
    // launcher of --nproc passes them on to its ranks.
    const StopOnSignals stop_on_signals;
    RankSetup ranks = setup_ranks(globals, opts->ranks, "train");
    if (ranks.launcher) {
      std::printf("trained with %d ranks; weights: %s\nlog: %s\n", opts->ranks.nproc,
                  final_weights_path(opts->work_dir).string().c_str(),
                  train_log_path(opts->work_dir).string().c_str());
      return;
    }
    if (ranks.comm && opts->train.abort_rank >= ranks.comm->size()) {
      throw usage_error("train --abort-rank ", opts->train.abort_rank, ": there are ", ranks.comm->size(), " ranks");
    }
    const ExperimentConfig cfg = opts->config.resolve();
    // The whole resolved config goes to the debug log (and, once the inputs are checked, to WORK_DIR/config.yaml);
    // the console gets one line, so that an input error stays the last thing printed.
    spdlog::debug("resolved config:\n{}", experiment_config_yaml(cfg, false));
    const std::string fusion = cfg.model.method();
    spdlog::info("train {}: {}, ResNet-{}, {} epochs; data {}; work folder {} (the resolved config: "
                 "--log-level debug, or config.yaml there)",
                 opts->config.file.empty() ? std::string("(built-in defaults)") : opts->config.file, fusion,
                 cfg.model.backbone.depth, cfg.train.epochs, opts->data, opts->work_dir);
    opts->train.data = opts->data;
    opts->train.work_dir = opts->work_dir;
    opts->train.seed = globals.seed;
    opts->train.device = ranks.device;
    opts->train.comm = ranks.comm.get();
    const TrainSummary s = train_model(cfg, opts->train);
    if (ranks.comm && !ranks.comm->is_root()) return;
    std::printf("trained %lld steps (%lld this run, %lld skipped) in %.1f s; last loss %.4f; peak memory %.0f MiB\n",
                (long long)s.steps, (long long)s.steps_this_run, (long long)s.skipped_steps, s.seconds, s.last_loss,
                static_cast<double>(s.peak_rss_bytes) / (1 << 20));
    std::printf("weights: %s\nlog: %s\n", s.weights.string().c_str(),
                train_log_path(opts->work_dir).string().c_str());
  });
}

}  // namespace cvtocc::cli
