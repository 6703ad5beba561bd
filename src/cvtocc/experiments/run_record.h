// The record of one finished run (one cell, one seed, one tier): what ran (commit, resolved config, seed,
// world), where (machine), how long and how big (wall time, peak memory), and its Occ3D metrics. A run is done
// exactly when its record exists; records are small JSON files meant to be committed (experiments/records/),
// so that a grid spans several sittings and machines and its report can be rebuilt from the repository.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace cvtocc::experiments {

inline constexpr const char* kRunRecordSchema = "cvtocc-run-record/1";

/// One training session of a run (train.sessions.json): a first start or a resume.
struct TrainingSession {
  std::string started;     ///< UTC, ISO 8601
  bool resumed = false;
  double wall_seconds = 0, peak_rss_mib = 0;
  std::string result;      ///< "exit 0", "exit 75", "killed by signal 9"
  std::string commit;      ///< `git describe` of the cvtocc that ran it; empty in sessions before 2026-12-24
};

/// A run record, field by field: the runner writes it with write_run_record and everything reads it with
/// read_run_record, the same code both ways (run_record_json / run_record_from_json). The blocks whose shape
/// belongs to another part (the machine, the training log's statistics, the streaming figures, the splits, the
/// ablations' and checkpoints' own evaluations) are kept as that part writes them.
struct RunRecord {
  std::filesystem::path file;            ///< where it was read from, or is written to
  std::string grid, grid_file, tier, cell, label;
  uint64_t seed = 0;
  std::string fingerprint;               ///< of the resolved config, the seed and the world (runner.h)
  std::string config_file;               ///< the cell's config file
  std::vector<std::string> overrides;    ///< the tier's and the cell's --set, in that order
  nlohmann::json attrs = nlohmann::json::object();  ///< the cell's attributes (free-form, for tables)
  std::string config_yaml;               ///< the resolved config the run trained with
  struct World {
    std::string key, preset, path;
    uint64_t seed = 0;
  } world;
  std::string version, commit;           ///< of the cvtocc that made the record
  nlohmann::json machine;                ///< machine_description()
  int threads = 0;
  std::optional<std::string> device;     ///< records made before --device (2026-12-17) have none
  std::string finished;                  ///< UTC, ISO 8601
  struct Train {
    std::vector<TrainingSession> sessions;
    double wall_seconds = 0, peak_rss_mib = 0;
    nlohmann::json log;                  ///< the training log's statistics (steps, seconds per step, losses)
  } train;
  struct Eval {
    double wall_seconds = 0, peak_rss_mib = 0;
    int64_t frames = 0;
    nlohmann::json streaming, speed_split;
    std::optional<nlohmann::json> classes, confusion_matrix;  ///< records made before 2026-12-16 have none
  } eval;
  std::vector<std::string> headline_classes;
  std::map<std::string, double> measured;  ///< the evaluation's own metrics (metrics_from_report; NaN = null)
  /// Each history ablation's evaluation ({metrics, wall_seconds, peak_rss_mib, history} or {skipped}), and each
  /// checkpoint's, keyed by its step ({epoch, checkpoint, metrics, wall_seconds, peak_rss_mib}).
  std::optional<nlohmann::json> history_ablations, checkpoints;
  std::string run_dir;

  /// Derived on reading and writing: `measured`, and with history_ablations also history:<ablation>:<metric> and
  /// reliance:<ablation>:<metric> (the run's metric minus the ablation's), with checkpoints step:<N>:<metric>
  /// (the final weights' at the run's last step too). Names as in grid_spec.h, values in %.
  std::map<std::string, double> metrics;
};

/// The record as its JSON file holds it, and back (an input Error naming `origin` if the JSON is not a record).
nlohmann::json run_record_json(const RunRecord& rec);
RunRecord run_record_from_json(const nlohmann::json& j, const std::string& origin);

/// Writes rec to rec.file atomically (its folder created), after deriving its metrics again.
void write_run_record(RunRecord& rec);

/// The metrics of an evaluation report.json (cvtocc eval), in %: miou, miou_nonfree, occupied_iou, free_iou,
/// near_miou, far_miou, fast_miou, slow_miou and class:<NAME> for every class. A report without these keys
/// is an input Error naming `origin`. From its confusion matrix (when it has one), the prediction volume:
///   occupied_volume   voxels predicted occupied / voxels occupied in the ground truth (100 = as many)
///   free_as_occupied  share of the ground-truth free voxels predicted occupied (any class)
///   occupied_as_free  share of the ground-truth occupied voxels predicted free
///   volume:<NAME>     voxels predicted <NAME> / voxels of <NAME> in the ground truth, per non-free class
/// (NaN where the ground truth has none), all over the evaluated voxels.
std::map<std::string, double> metrics_from_report(const nlohmann::json& report, const std::string& origin);

/// Reads a record (an input Error naming the file if it is not one).
RunRecord read_run_record(const std::filesystem::path& file);

/// Every record under `dir` (recursively, *.json), sorted by cell then seed; a file that is not a record is an
/// input Error. A missing folder gives none.
std::vector<RunRecord> read_run_records(const std::filesystem::path& dir);

/// The host, core count, CPU model and memory of this machine, for records.
nlohmann::json machine_description();

}  // namespace cvtocc::experiments
