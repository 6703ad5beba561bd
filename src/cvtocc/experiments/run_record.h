// The record of one finished run (one cell, one seed, one tier): what ran (commit, resolved config, seed,
// world), where (machine), how long and how big (wall time, peak memory), and its Occ3D metrics. A run is done
// exactly when its record exists; records are small JSON files meant to be committed (experiments/records/),
// so that a grid spans several sittings and machines and its report can be rebuilt from the repository.
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

namespace cvtocc::experiments {

inline constexpr const char* kRunRecordSchema = "cvtocc-run-record/1";

struct RunRecord {
  std::filesystem::path file;
  std::string grid, tier, cell;
  uint64_t seed = 0;
  std::string fingerprint;               ///< of the resolved config, the seed and the world (runner.h)
  /// metric name (grid_spec.h) -> value in % (NaN when undefined); with the record's history_ablations also
  /// history:<ablation>:<metric> and reliance:<ablation>:<metric> (the record's metric minus the ablation's)
  std::map<std::string, double> metrics;
  nlohmann::json json;                   ///< the whole record
};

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
