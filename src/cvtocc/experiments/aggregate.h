// Seeds to numbers: the mean, standard deviation and per-seed values of a metric over a cell's runs, and the
// verdict on a claim of the paper.
//
// The rule (docs/results.md): a claim is a signed sum of cell means, e.g. mIoU(CVT-Occ) − mIoU(BEVFormer), or
// a difference of such differences for "larger gains near than far". Its pooled standard deviation is
//   σ_p = sqrt( Σ_i (n_i − 1) s_i² / Σ_i (n_i − 1) )
// over the distinct (cell, metric) groups of its terms, s_i the sample standard deviation (n − 1) of group i.
// The claim reproduces when the sum exceeds 2 σ_p, is reversed when it is below −2 σ_p, and is otherwise not
// significant; with fewer than two runs in any group there is no σ_p and no verdict.
#pragma once

#include <string>
#include <vector>

#include "cvtocc/experiments/grid_spec.h"
#include "cvtocc/experiments/run_record.h"

namespace cvtocc::experiments {

struct Stats {
  int n = 0;                     ///< runs with a defined value
  double mean = 0.0;             ///< NaN when n = 0
  double std = 0.0;              ///< sample standard deviation (n − 1); NaN when n < 2
  std::vector<double> values;    ///< per seed, in seed order
  std::vector<uint64_t> seeds;
};

/// Mean and spread of `metric` over the records of `cell` (NaN values are left out).
Stats cell_stats(const std::vector<RunRecord>& records, const std::string& cell, const std::string& metric);

/// Stats of plain values (the same arithmetic as cell_stats).
Stats stats_of(const std::vector<double>& values);

/// sqrt(Σ (n_i − 1) s_i² / Σ (n_i − 1)); NaN when a group has fewer than two values.
double pooled_std(const std::vector<Stats>& groups);

enum class Verdict { Reproduced, NotSignificant, Reversed, Undetermined };
const char* verdict_name(Verdict v);

struct ClaimResult {
  double value = 0.0;       ///< Σ coef · mean (NaN when a cell has no run)
  double pooled_std = 0.0;  ///< σ_p of the claim's groups
  Verdict verdict = Verdict::Undetermined;
  int min_runs = 0;         ///< the fewest runs of any group
};

/// own_grid: the grid the claim belongs to; a term's records are those of its grid (ClaimTerm::grid, or own_grid
/// when it names none). Empty own_grid: the records are taken as they are, whatever their grid.
ClaimResult evaluate_claim(const ClaimSpec& claim, const std::vector<RunRecord>& records,
                           const std::string& own_grid = "");

}  // namespace cvtocc::experiments
