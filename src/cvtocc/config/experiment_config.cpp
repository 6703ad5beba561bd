#include "cvtocc/config/experiment_config.h"

#include <cmath>

#include "cvtocc/core/config_yaml.h"
#include "cvtocc/core/error.h"
#include "cvtocc/data/dataset_stats.h"

namespace cvtocc {

void ExperimentConfig::visit(ConfigVisitor& v) {
  field(v, "grid", grid, "occupancy grid geometry (Occ3D: 200 x 200 x 16 at 0.4 m over [-40, -40, -1, 40, 40, 5.4])");
  field(v, "data", data,
        "how samples are made from a dataset folder: image pipeline, masks, temporal sampling and loading");
  field(v, "model", model, "the network (spec section 3): its type, then its parts (bevformer: backbone, neck, encoder, "
        "temporal fusion, decoder; solofusion: backbone, its own parts, decoder)");
  field(v, "loss", loss, "loss terms and weights (spec section 3.11)");
  field(v, "train", train, "training: optimiser, schedule, epochs, checkpoints (spec section 4)");
  field(v, "eval", eval, "evaluation: the evaluation split and the analysis splits (spec section 5)");
}

namespace {
// The rules that join sections: the model's and the data's (validate_model_config joins the model and the grid).
void validate_sections(const ExperimentConfig& cfg) {
  validate_model_config(cfg.model, cfg.grid);
  const bool solofusion = cfg.model.type == ModelType::SoloFusion;
  if (solofusion != (cfg.data.temporal.policy == QueuePolicy::Streaming)) {
    throw input_error("data.temporal.policy: streaming goes with model.type solofusion, and only with it");
  }
  // A step takes the next samples_per_step positions of the streaming order, one frame of each of as many
  // streams: they must divide data.temporal.streams so that every step's frames are of distinct streams.
  if (solofusion && cfg.data.temporal.streams % cfg.train.samples_per_step != 0) {
    throw input_error("train.samples_per_step: ", cfg.train.samples_per_step,
                      " must divide data.temporal.streams (", cfg.data.temporal.streams,
                      "): a step takes one frame of each of that many streams");
  }
}

// Configs written before model.type (the records, run folders and checkpoints of 2026-12-23 and earlier: the full
// resolved configs that experiment_config_yaml wrote) have no model.type: SOLOFusion was model.fusion.kind
// solofusion, and every such config carries both networks' keys, each network having read only its own. They are
// read as the network they built, without the other's keys. Only such a whole written config is read so: a file
// that spells SOLOFusion the old way is refused with the new spelling, and a stray key is refused as any other.
void read_schema_before_model_type(ConfigDocument& doc, const std::string& origin) {
  if (doc.has("model.type")) return;
  const bool solofusion = doc.scalar("model.fusion.kind") == "solofusion";
  // Keys that only a whole written config holds together (the writer wrote every key of both networks).
  const bool written = doc.has("model.solofusion.view_transformer") && doc.has("model.fusion.temporal_net_plan") &&
                       doc.has("model.encoder.tsa_points") && doc.has("model.neck.num_outs");
  if (!written) {
    if (solofusion) {
      throw input_error(origin, ": model.fusion.kind: solofusion is its own network now: model.type: solofusion "
                        "(and no model.fusion, neck, encoder or positional keys)");
    }
    return;
  }
  if (solofusion) {
    for (const char* key : {"model.fusion", "model.neck", "model.encoder", "model.positional_encoding",
                            "model.positional_height_rows"}) {
      doc.erase(key);
    }
    doc.set("model.type=solofusion");
  } else {
    doc.erase("model.solofusion");
  }
}

ExperimentConfig fill_experiment_config(ConfigDocument& doc, const std::string& origin) {
  read_schema_before_model_type(doc, origin);
  ExperimentConfig cfg;
  fill_config(doc, cfg);
  return cfg;
}
}  // namespace

ExperimentConfig load_experiment_config(const std::filesystem::path& file,
                                        const std::vector<std::string>& overrides) {
  ConfigDocument doc = file.empty() ? ConfigDocument() : ConfigDocument::load(file);
  doc.set_all(overrides);
  auto cfg = fill_experiment_config(doc, file.empty() ? std::string("the built-in defaults") : file.string());
  if (file.empty()) {
    validate_sections(cfg);
  } else {
    with_context(file.string(), [&] { validate_sections(cfg); });
  }
  return cfg;
}

ExperimentConfig parse_experiment_config(const std::string& yaml_text, const std::string& origin) {
  ConfigDocument doc = ConfigDocument::parse(yaml_text, origin);
  auto cfg = fill_experiment_config(doc, origin);
  with_context(origin, [&] { validate_sections(cfg); });
  return cfg;
}

std::vector<double> resolved_class_weights(const ExperimentConfig& cfg, const Manifest& manifest,
                                           std::vector<int64_t>* class_counts) {
  if (cfg.loss.kind != OccupancyLossKind::CeOhem) return {};  // the plain cross entropy weighs no class
  if (cfg.loss.class_weight_power <= 0) return cfg.loss.class_weights;
  if (manifest.num_frames(cfg.train.split) == 0) {
    throw input_error((manifest.root / "manifest.json").string(), ": loss.class_weight_power fits the class weights ",
                      "to split '", cfg.train.split, "', which has no frames here");
  }
  const auto stats = compute_dataset_stats(manifest, cfg.train.split, cfg.data.masks, true);
  if (class_counts) *class_counts = stats.class_counts;
  return power_class_weights(stats.class_counts, cfg.loss.class_weight_power);
}

std::vector<double> logit_adjustment_offsets(const std::vector<double>& class_weights, double tau,
                                             int64_t num_classes, const std::string& where) {
  if (tau == 0 || class_weights.empty()) return {};
  if (static_cast<int64_t>(class_weights.size()) != num_classes) {
    throw input_error(where, ": eval.logit_adjustment needs one class weight per class; the loss has ",
                      class_weights.size(), " for ", num_classes, " classes");
  }
  std::vector<double> offsets;
  for (double w : class_weights) {
    if (!(w > 0) || !std::isfinite(w)) {
      throw input_error(where, ": eval.logit_adjustment needs positive finite class weights, the loss has ", w);
    }
    offsets.push_back(tau * std::log(w));
  }
  return offsets;
}

std::vector<double> decision_offsets(const ExperimentConfig& cfg, const Manifest& manifest) {
  if (cfg.eval.logit_adjustment == 0) return {};
  return logit_adjustment_offsets(resolved_class_weights(cfg, manifest), cfg.eval.logit_adjustment,
                                  cfg.model.num_classes, (manifest.root / "manifest.json").string());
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
