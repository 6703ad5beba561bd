// An experiment grid (experiments/*.yaml): the synthetic world every run trains and evaluates on, the tiers
// (seeds and schedule), the cells (a method = a config plus overrides), and the tables, charts and paper claims
// that are computed from the cells' runs. docs/results.md documents the format; experiments/paper.yaml is the
// paper's set.
//
//   name: paper
//   dataset: {preset: experiment, seed: 0}            # `cvtocc synth` options; the world is the same for every run
//   tiers:
//     full:  {seeds: [0, 1, 2]}
//     quick: {seeds: [0], set: [train.max_iters=40], dataset: {scenes: 12, frames: 50, val_scenes: 4}}
//   cells:
//     cvtocc: {label: CVT-Occ, config: ../configs/experiment/cvtocc.yaml, set: [], attrs: {frames: 7}}
//   tables:
//     table1: {title: ..., kind: classes, cells: [...], paper: {cvtocc: {miou: 27.37}}}
//   claims:
//     - {text: CVT-Occ beats BEVFormer, table: table1, terms: [[1, cvtocc, miou], [-1, bevformer, miou]]}
#pragma once

#include <cstdint>
#include <filesystem>
#include <map>
#include <string>
#include <vector>

namespace cvtocc::experiments {

/// The synthetic world: `cvtocc --seed SEED synth --preset PRESET [--scenes --frames --val-scenes]`.
struct DatasetSpec {
  std::string preset = "experiment";
  uint64_t seed = 0;   ///< the world's seed (not a run's seed: every run sees the same world)
  int scenes = 0;      ///< 0 = the preset's
  int frames = 0;      ///< 0 = the preset's
  int val_scenes = 0;  ///< 0 = the preset's
  /// A folder name that changes whenever the world does ("experiment-w0-32x80-v8"; 0 fields stay "p").
  std::string key() const;
};

struct TierSpec {
  std::string name;
  std::vector<uint64_t> seeds;    ///< one run per seed per cell
  std::vector<std::string> set;   ///< config overrides for every cell of the tier (applied before the cell's)
  DatasetSpec dataset;            ///< the grid's dataset with the tier's fields over it
  /// A learning curve: each run is also evaluated from its epoch checkpoints of these epochs (the record's
  /// checkpoints block, metrics step:<steps>:<metric>); empty: the final weights only.
  std::vector<int64_t> checkpoint_epochs;
};

struct CellSpec {
  std::string name;                          ///< key in tables and claims
  std::string label;                         ///< row label in tables
  std::filesystem::path config;              ///< resolved against the grid file's folder
  std::vector<std::string> set;              ///< config overrides (after the tier's)
  std::map<std::string, std::string> attrs;  ///< extra table columns (frames, interval, span_s, ...)
};

/// How a table is laid out (docs/results.md).
enum class TableKind {
  Classes,     ///< the paper's Table 1: mIoU and the per-class IoU of the headline classes
  Summary,     ///< one row per cell: its attrs (`columns`) and mIoU (Table 2, the controls)
  Splits,      ///< the paper's Table 3: mIoU, Non-Free, Free, near, far, fast, slow
  Curve,       ///< a line chart of mIoU against the numeric attr `x` for each series (Fig. 4)
  Volume,      ///< a diagnostic beyond the paper: how much each cell predicts occupied against the ground truth
  Reliance,    ///< beyond the paper: each cell's metrics with its history ablated at test time, and the drops
  LearningCurve,  ///< mIoU against training steps per cell, from the tier's checkpoint_epochs and the final weights
};

struct TableSpec {
  std::string name;
  std::string title;
  std::string note;                      ///< a paragraph printed under the table
  TableKind kind = TableKind::Summary;
  std::vector<std::string> cells;        ///< rows, in order (Curve: every series' cells)
  std::vector<std::string> columns;      ///< Summary: the attrs shown before mIoU; LearningCurve: the metrics
                                         ///< (default miou; the first is charted)
  std::string x;                         ///< Curve: the attr on the x axis
  std::string x_label;                   ///< Curve: axis title
  std::vector<std::pair<std::string, std::vector<std::string>>> series;  ///< Curve: label -> cells in x order
  std::map<std::string, std::map<std::string, double>> paper;  ///< cell -> metric -> the paper's value (in %)
};

/// One term of a claim: coefficient × the mean of `metric` over the runs of `cell`.
struct ClaimTerm {
  double coef = 1.0;
  std::string cell;
  std::string metric;
  /// A cell of another grid (a claim across worlds, e.g. "a larger gain here than on the experiment world"):
  /// the grid's name and file (the optional fourth element of a term, relative to this grid's file); empty:
  /// this grid. Its records are those of the same tier in its own records folder.
  std::string grid;
  std::filesystem::path grid_file;
};

/// A claim of the paper: the sum of the terms is positive. It counts as reproduced when the sum exceeds twice
/// the pooled standard deviation of its terms (aggregate.h).
struct ClaimSpec {
  std::string text;
  std::string table;  ///< where it is reported
  std::vector<ClaimTerm> terms;
};

struct GridSpec {
  std::filesystem::path file;
  std::string name;
  std::string title;
  DatasetSpec dataset;
  std::vector<TierSpec> tiers;
  std::vector<CellSpec> cells;
  std::vector<TableSpec> tables;
  std::vector<ClaimSpec> claims;

  const TierSpec& tier(const std::string& name) const;    ///< usage Error listing the tiers if absent
  const CellSpec& cell(const std::string& name) const;    ///< input Error if absent
  const TableSpec& table(const std::string& name) const;  ///< usage Error listing the tables if absent
  /// The cells of the given tables (all tables if empty), each once, in the order of `cells`.
  std::vector<std::string> cells_of(const std::vector<std::string>& tables) const;
};

/// Reads and checks a grid file: unknown keys, wrong types, unknown cells or metrics and missing configs are
/// input Errors naming the file and the key.
GridSpec load_grid_spec(const std::filesystem::path& file);

/// Metric names a table or claim may use: miou, miou_nonfree, occupied_iou, free_iou, near_miou, far_miou,
/// fast_miou, slow_miou, class:<CLASS NAME> (a class IoU), and the prediction volume of run_record.h
/// (occupied_volume, free_as_occupied, occupied_as_free, volume:<CLASS NAME>); for the history ablations
/// (runner.h) history:<ABLATION>:<METRIC> (the metric under the ablation) and reliance:<ABLATION>:<METRIC>
/// (the metric with the protocol's history minus under the ablation, run by run), ABLATION copies, shuffled or
/// none; for a learning curve step:<STEPS>:<METRIC> (the metric of the run's weights after STEPS steps).
bool is_known_metric(const std::string& metric);

}  // namespace cvtocc::experiments
