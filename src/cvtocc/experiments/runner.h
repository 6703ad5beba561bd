// The resumable grid runner: for each cell of the chosen tables and each seed of the tier, train the cell's
// config on the grid's synthetic world and evaluate it with the test-time history protocol, one run at a time,
// each in its own child process (`cvtocc train`, `cvtocc eval`), seed-major: every cell with the first seed,
// then every cell with the next.
//
//   RUNS/<grid>/<tier>/<cell>/seed_<s>/   config.yaml (resolved), train/ (the training work folder), eval/
//                                         (report.json, report.md), train.log, eval.log
//   RECORDS/<tier>/<cell>/seed_<s>.json   the run record (run_record.h): its existence means "done"
//   DATA/<world key>/                     the synthetic world, generated once (cvtocc synth)
//
// A run whose record exists with the same fingerprint is skipped; one with a different fingerprint (its config,
// seed or world changed) is an error unless `rerun_changed`. A record (or an interrupted run folder) made
// before the config gained a key is the same run when its stored config is exactly what its fingerprint was
// computed from and, read by the current code (the key takes its default), gives the cell's config: a new
// option's default must keep the old behaviour, or the change must alter the cells' configs so that their
// records are refused. A run interrupted during training resumes from its latest checkpoint (`cvtocc train
// --resume`, bit-identical to an uninterrupted run); one interrupted during evaluation evaluates again.
#pragma once

#include <cstdint>
#include <filesystem>
#include <functional>
#include <string>
#include <vector>

#include "cvtocc/experiments/grid_spec.h"
#include "cvtocc/experiments/run_record.h"

namespace cvtocc::experiments {

struct RunnerOptions {
  std::filesystem::path cvtocc;        ///< the binary that trains and evaluates (normally this one)
  std::filesystem::path runs_dir = "work_dirs/experiments";
  std::filesystem::path records_dir;   ///< default: <grid file folder>/records/<grid name>
  std::filesystem::path data_dir = "work_dirs/experiments/data";
  std::string tier = "full";
  std::vector<std::string> tables;     ///< empty: every table of the grid
  std::vector<std::string> cells;      ///< further restrict to these cells (empty: all of the tables')
  int threads = 0;                     ///< passed to the children (0 = all cores)
  std::string device = "cpu";          ///< passed to the children (--device)
  bool dry_run = false;                ///< list what would run
  bool rerun_changed = false;          ///< replace records whose fingerprint changed instead of failing
  bool reevaluate = false;             ///< refresh: first evaluate each finished run's weights again (this binary)
  /// Continue a run folder that another commit of cvtocc trained (its sessions or its checkpoint say so); by
  /// default that is refused, since the record would name this commit alone. The record lists each session's.
  bool allow_mixed_commits = false;
  /// Keep every checkpoint of a finished run. By default, once a run's record is written, its run folder keeps
  /// the final weights and the checkpoints of the tier's checkpoint_epochs only: latest.safetensors (the
  /// optimizer state, for resuming) and the other epoch checkpoints are deleted (a tiny run's 7 checkpoints
  /// take about 1 GB).
  bool keep_checkpoints = false;
  int64_t abort_after_step = 0;        ///< testing: the first training started is killed after this step
  /// The history ablations (eval --history) every temporal run is evaluated under besides the protocol, each
  /// one more streaming pass (RUN/eval_<ablation>/), kept in the record's history_ablations; finished records
  /// that lack one take it from their run's final weights where the run folder kept them. Empty: none.
  std::vector<std::string> ablations{"copies", "shuffled", "none"};
  std::function<void(const std::string&)> log;  ///< progress lines (default: stdout)
};

struct PlannedRun {
  std::string cell;
  uint64_t seed = 0;
  std::string fingerprint;
  /// Done: the record's (and its run folder's); Resumable: the run folder's. It differs from `fingerprint` for a
  /// record or folder made before the config gained a key.
  std::string existing_fingerprint;
  std::string config_yaml;             ///< the resolved config with its documentation
  std::filesystem::path run_dir, record;
  enum class State { Done, Pending, Resumable, Changed } state = State::Pending;
};

struct RunnerSummary {
  int planned = 0, skipped = 0, ran = 0, resumed = 0;
  int ablated = 0;     ///< runs evaluated under the history ablations (new runs and finished records)
  int no_weights = 0;  ///< finished temporal records that lack an ablation and kept no weights to take it
};

/// The runs of the tier and tables, with their state, without running anything.
std::vector<PlannedRun> plan_runs(const GridSpec& grid, const RunnerOptions& opts);

/// Generates the world if needed, then runs every pending run in order. A failing child stops the grid with an
/// input Error naming the run and its log (finished runs keep their records).
RunnerSummary run_grid(const GridSpec& grid, const RunnerOptions& opts);

struct RefreshSummary {
  int refreshed = 0, unchanged = 0;
  int no_run = 0;                    ///< no run folder with the record's fingerprint and an eval/report.json
  std::vector<std::string> refused;  ///< "<record>: left as it is: <why> (<report>)", one line each
};

/// Re-derives the metrics of the tier's finished records (those of opts' tables and cells) from their runs'
/// eval/report.json, adding what newer code derives (the prediction volume, the confusion matrix) without
/// rerunning anything. A record is rewritten (atomically) only when its run folder has the same fingerprint
/// and its report scored the same frames and gives every metric the record already has, unchanged; records
/// whose run folder is gone (a run made on another machine) are left as they are, and so is a record whose
/// report is unreadable or disagrees (listed in `refused`; the others are still refreshed).
/// With opts.reevaluate each such run's final weights are first evaluated again by opts.cvtocc, with the
/// runner's own eval command, into <run>/eval.new; the new report replaces <run>/eval only when it passes the
/// same check (every metric the record has, unchanged), so newer metrics (RayIoU) join old records without
/// retraining, and a code change that moved an old metric is caught and left in eval.new for inspection; a run
/// without its final weights, or a tier whose world is missing, is refused with the reason.
RefreshSummary refresh_records(const GridSpec& grid, const RunnerOptions& opts);

/// The folder of the tier's world under opts.data_dir.
std::filesystem::path world_dir(const GridSpec& grid, const RunnerOptions& opts);

/// The records folder of a grid (opts.records_dir or the default).
std::filesystem::path records_dir(const GridSpec& grid, const RunnerOptions& opts);

/// The tier's run records of the grid (from records_dir) and of every grid its claims name (each from its own
/// default folder): what `experiment report` tabulates.
std::vector<RunRecord> records_for_report(const GridSpec& grid, const RunnerOptions& opts);

/// FNV-1a 64 of the text, as 16 hex digits.
std::string fingerprint_of(const std::string& text);

}  // namespace cvtocc::experiments
