#include "cvtocc/config/experiment_config.h"

#include "cvtocc/core/config_yaml.h"

namespace cvtocc {

void ExperimentConfig::visit(ConfigVisitor& v) {
  field(v, "grid", grid, "occupancy grid geometry");
  field(v, "data", data, "how samples are made from a dataset folder");
}

ExperimentConfig load_experiment_config(const std::filesystem::path& file,
                                        const std::vector<std::string>& overrides) {
  return load_config<ExperimentConfig>(file, overrides);
}

std::string experiment_config_yaml(const ExperimentConfig& cfg, bool with_docs) { return to_yaml(cfg, with_docs); }

}  // namespace cvtocc
