// YAML experiment configs (core/config_yaml, config/experiment_config): the _base_ chain resolved against
// configs/tiny (so that `_base_: ../cvtocc_waymo.yaml` and the like reach the shipped configs), strict filling
// of every option, the model's validation, and the resolved YAML written back.
#include "cvtocc/config/experiment_config.h"
#include "cvtocc/core/config_yaml.h"
#include "fuzz_target.h"

void cvtocc::fuzz::read_input(const std::string& bytes) {
  const auto doc = ConfigDocument::parse(bytes, "fuzz.yaml", CVTOCC_SOURCE_DIR "/configs/tiny");
  ExperimentConfig cfg;
  fill_config(doc, cfg);
  validate_model_config(cfg.model, cfg.grid);
  experiment_config_yaml(cfg);
}
