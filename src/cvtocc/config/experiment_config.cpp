#include "cvtocc/config/experiment_config.h"

#include "cvtocc/core/config_yaml.h"
#include "cvtocc/core/error.h"

namespace cvtocc {

void ExperimentConfig::visit(ConfigVisitor& v) {
  field(v, "grid", grid, "occupancy grid geometry");
  field(v, "data", data, "how samples are made from a dataset folder");
  field(v, "model", model, "the network (spec section 3)");
  field(v, "loss", loss, "loss terms (spec section 3.11)");
}

ExperimentConfig load_experiment_config(const std::filesystem::path& file,
                                        const std::vector<std::string>& overrides) {
  auto cfg = load_config<ExperimentConfig>(file, overrides);
  if (file.empty()) {
    validate_model_config(cfg.model, cfg.grid);
  } else {
    with_context(file.string(), [&] { validate_model_config(cfg.model, cfg.grid); });
  }
  return cfg;
}

std::string experiment_config_yaml(const ExperimentConfig& cfg, bool with_docs) { return to_yaml(cfg, with_docs); }

}  // namespace cvtocc
