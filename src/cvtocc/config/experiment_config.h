// The whole configuration of one experiment, as written in a configs/*.yaml file. Each section is the
// options struct of the layer that uses it; this struct only assembles them.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "cvtocc/config/run_config.h"
#include "cvtocc/core/config.h"
#include "cvtocc/data/sample_loader.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/losses/occupancy_losses.h"
#include "cvtocc/models/model_config.h"
#include "cvtocc/models/occupancy_model.h"

namespace cvtocc {

struct ExperimentConfig {
  GridConfig grid;
  DataConfig data;
  ModelConfig model;
  OccupancyLossConfig loss;
  TrainConfig train;
  EvalConfig eval;

  void visit(ConfigVisitor& v);
};

/// Defaults, then `file` (if not empty) with its _base_ chain, then the --set overrides.
ExperimentConfig load_experiment_config(const std::filesystem::path& file,
                                        const std::vector<std::string>& overrides = {});

/// Defaults, then the YAML text (a resolved config as runs save it; no _base_), strictly; `origin` names it in
/// errors.
ExperimentConfig parse_experiment_config(const std::string& yaml_text, const std::string& origin);

/// The class weights the occupancy loss uses: none for the plain cross entropy; for CE-OHEM loss.class_weights
/// as given, or, with loss.class_weight_power > 0,
/// power_class_weights of the class histogram of the config's train split (valid voxels under data.masks), as
/// the trainer fits them (that histogram goes to `class_counts` when given). Empty: no weighting.
std::vector<double> resolved_class_weights(const ExperimentConfig& cfg, const Manifest& manifest,
                                           std::vector<int64_t>* class_counts = nullptr);

/// The per-class offsets of the decision (eval.logit_adjustment τ): τ · log w_c for class weights w (one per
/// class, positive), empty when τ = 0 or there are no weights (then the decision is the plain argmax). Bad
/// weights are an input Error naming `where`.
std::vector<double> logit_adjustment_offsets(const std::vector<double>& class_weights, double tau,
                                             int64_t num_classes, const std::string& where);
/// logit_adjustment_offsets of the config's τ and resolved class weights (reads the train split's labels when
/// the weights are fitted and τ ≠ 0).
std::vector<double> decision_offsets(const ExperimentConfig& cfg, const Manifest& manifest);

/// Checks that a dataset can feed the config: the same grid, class count and camera count. Throws an input
/// Error naming the manifest and the mismatch.
void validate_against_dataset(const ExperimentConfig& cfg, const Manifest& manifest);

/// The resolved config as commented YAML (what `cvtocc config` prints and what runs save next to outputs).
std::string experiment_config_yaml(const ExperimentConfig& cfg, bool with_docs = true);

}  // namespace cvtocc
