#include "cvtocc/config/experiment_config.h"

#include "cvtocc/core/config_yaml.h"
#include "cvtocc/core/error.h"

namespace cvtocc {

void ExperimentConfig::visit(ConfigVisitor& v) {
  field(v, "grid", grid, "occupancy grid geometry");
  field(v, "data", data, "how samples are made from a dataset folder");
  field(v, "model", model, "the network (spec section 3)");
  field(v, "loss", loss, "loss terms (spec section 3.11)");
  field(v, "train", train, "training (spec section 4)");
  field(v, "eval", eval, "evaluation (spec section 5)");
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

void validate_against_dataset(const ExperimentConfig& cfg, const Manifest& manifest) {
  const auto where = (manifest.root / "manifest.json").string();
  const VoxelGrid ours(cfg.grid), theirs(manifest.grid);
  if (ours.dims() != theirs.dims() || cfg.grid.point_cloud_range != manifest.grid.point_cloud_range) {
    const auto describe = [](const VoxelGrid& g) {
      return std::to_string(g.size_x()) + " x " + std::to_string(g.size_y()) + " x " + std::to_string(g.size_z());
    };
    throw input_error(where, ": the dataset's grid (", describe(theirs), " voxels) differs from the config's (",
                      describe(ours), " voxels, or another point_cloud_range)");
  }
  if (static_cast<int64_t>(manifest.classes.size()) != cfg.model.num_classes) {
    throw input_error(where, ": the dataset has ", manifest.classes.size(), " classes, the config's model ",
                      cfg.model.num_classes, " (model.num_classes)");
  }
  if (static_cast<int64_t>(manifest.cameras.size()) != cfg.model.num_cameras) {
    throw input_error(where, ": the dataset has ", manifest.cameras.size(), " cameras, the config's model ",
                      cfg.model.num_cameras, " (model.num_cameras)");
  }
}

std::string experiment_config_yaml(const ExperimentConfig& cfg, bool with_docs) { return to_yaml(cfg, with_docs); }

}  // namespace cvtocc
