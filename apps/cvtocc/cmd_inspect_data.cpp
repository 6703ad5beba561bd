// cvtocc inspect-data: what a dataset folder holds, and with --check whether every file it references is sound.
#include <iostream>

#include "cli_common.h"
#include "cvtocc/data/dataset_stats.h"

namespace cvtocc::cli {

void register_inspect_data_command(CLI::App& app, const GlobalOptions& globals) {
  struct Options {
    std::string data;
    std::string split;
    bool check = false;
    bool no_labels = false;
    double speed_threshold = 1.0;
    ConfigOptions config;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("inspect-data", "summarise a dataset folder (scenes, cameras, labels, ego speed)");
  cmd->add_option("--data,-d", opts->data, "dataset folder (holding manifest.json) or the manifest itself")->required();
  cmd->add_option("--split", opts->split, "only this split (train, val, ...); default: all");
  cmd->add_flag("--check", opts->check,
                "open every referenced image and label file and list every problem (exit 1 if any; labels are read "
                "even with --no-labels); default: off");
  cmd->add_flag("--no-labels", opts->no_labels, "skip reading label files (no class histogram); default: read");
  cmd->add_option("--speed-threshold", opts->speed_threshold, "fast/slow scene threshold in m/frame (spec 5.3)")
      ->check(positive());
  opts->config.add_to(cmd, false);
  cmd->callback([opts]() {
    const ExperimentConfig cfg = opts->config.resolve();
    const Manifest m = load_manifest(opts->data);
    if (!opts->split.empty() && m.scenes_of(opts->split).empty()) {
      throw input_error(opts->data, ": no scenes in split '", opts->split, "'");
    }
    // --check opens every file in the same pass that gathers the statistics (labels are then always read).
    std::vector<std::string> problems;
    const auto stats = compute_dataset_stats(m, opts->split, cfg.data.masks, !opts->no_labels, opts->speed_threshold,
                                             opts->check ? &problems : nullptr);
    std::cout << format_dataset_stats(m, stats, cfg.data.masks);
    if (opts->check) {
      for (const auto& p : problems) std::cout << "problem: " << p << "\n";
      if (!problems.empty()) {
        throw input_error(opts->data, ": ", problems.size(), " problem(s) found by --check");
      }
      std::cout << "check: every referenced file is readable and consistent\n";
    }
  });
}

}  // namespace cvtocc::cli
