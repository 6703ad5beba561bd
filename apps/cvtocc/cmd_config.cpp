// cvtocc config: prints (and optionally writes) the resolved experiment config.
#include <iostream>

#include "cli_common.h"
#include "cvtocc/core/atomic_file.h"

namespace cvtocc::cli {

void register_config_command(CLI::App& app, const GlobalOptions& globals) {
  struct Options {
    ConfigOptions config;
    std::string out;
    bool no_docs = false;
  };
  auto opts = std::make_shared<Options>();
  auto* cmd = app.add_subcommand("config", "print the resolved experiment config as commented YAML");
  opts->config.add_to(cmd, false);
  cmd->add_option("--out,-o", opts->out, "also write it to this file (atomically); default: none");
  cmd->add_flag("--no-docs", opts->no_docs, "omit the comments that document each key; default: with comments");
  cmd->callback([opts]() {
    const ExperimentConfig cfg = opts->config.resolve();
    const std::string yaml = experiment_config_yaml(cfg, !opts->no_docs);
    std::cout << yaml;
    if (!opts->out.empty()) write_text_atomically(opts->out, yaml);
  });
}

}  // namespace cvtocc::cli
