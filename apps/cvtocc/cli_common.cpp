#include "cli_common.h"

namespace cvtocc::cli {

void ConfigOptions::add_to(CLI::App* cmd, bool required) {
  auto* opt = cmd->add_option("--config,-c", file, "experiment config (YAML, may use _base_)");
  if (required) {
    opt->required();
  } else {
    opt->description("experiment config (YAML, may use _base_); default: the built-in defaults");
  }
  cmd->add_option("--set", overrides, "override a config value: key.path=value (repeatable; YAML values)")
      ->type_name("KEY=VALUE");
}

ExperimentConfig ConfigOptions::resolve() const { return load_experiment_config(file, overrides); }

}  // namespace cvtocc::cli
