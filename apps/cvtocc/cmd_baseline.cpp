// cvtocc baseline: prediction files of the class-prior baseline (most frequent class per height level).
#include <cstdio>

#include "cli_common.h"
#include "cvtocc/eval/class_prior.h"

namespace cvtocc::cli {

void register_baseline_command(CLI::App& app, const GlobalOptions& /*globals*/) {
  struct Options {
    ConfigOptions config;
    std::string data, out, fit_split = "train", split = "val";
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("baseline", "class-prior baseline: the most frequent class per height level, as prediction files");
  opts->config.add_to(cmd, false);
  cmd->add_option("-d,--data", opts->data, "dataset folder (manifest.json)")->required();
  cmd->add_option("-o,--out", opts->out, "prediction folder to write")->required();
  cmd->add_option("--fit-split", opts->fit_split, "split the prior is counted on");
  cmd->add_option("--split", opts->split, "split to write predictions for");
  cmd->callback([opts]() {
    const ExperimentConfig cfg = opts->config.resolve();
    const Manifest m = load_manifest(opts->data);
    const auto prior = fit_class_prior(m, opts->fit_split, cfg.data.masks);
    std::string levels;
    for (size_t z = 0; z < prior.size(); ++z) levels += (z ? ", " : "") + m.classes.at(prior[z]);
    const int64_t n = write_class_prior_predictions(m, opts->split, prior, opts->out);
    std::printf("class prior (bottom to top): %s\nwrote %lld prediction files to %s\n", levels.c_str(), (long long)n,
                opts->out.c_str());
  });
}

}  // namespace cvtocc::cli
