// The result tables of a grid tier, from its run records: Markdown in the paper's layouts (mean ± standard
// deviation over seeds, the per-seed values, the paper's Occ3D-Waymo figures beside ours), the verdict on each
// claim, the runs' provenance (commits, machine, wall time, peak memory), and PNG charts with error bars.
#pragma once

#include <filesystem>
#include <string>
#include <vector>

#include "cvtocc/experiments/grid_spec.h"
#include "cvtocc/experiments/run_record.h"

namespace cvtocc::experiments {

struct ReportOptions {
  std::string tier = "full";
  std::filesystem::path charts_dir;   ///< where PNG charts go (empty: none)
  std::string charts_link_prefix;     ///< how the Markdown links a chart (e.g. "results/")
};

/// The Markdown of every table and claim of the grid for the tier's records (records of other tiers and
/// grids are ignored). Cells without runs show "–"; writes the charts when opts.charts_dir is set.
std::string results_markdown(const GridSpec& grid, const std::vector<RunRecord>& records, const ReportOptions& opts);

/// The few lines that prose quotes, generated so that they cannot go stale: the grid's first table of methods
/// (a classes or summary table) as method | runs | mIoU (| paper), then the claims grouped by verdict, each with
/// its value and 2 σ_p ("CVT-Occ beats WarpConcat (+2.69 against 0.19)"). `experiment report --summary FILE`
/// writes it into the block "<grid> <tier> summary" of FILE (the README's results at a glance).
std::string results_summary_markdown(const GridSpec& grid, const std::vector<RunRecord>& records,
                                     const ReportOptions& opts);

/// Replaces the text between "<!-- BEGIN GENERATED: <key> -->" and "<!-- END GENERATED: <key> -->" in `file`
/// (appending the block when absent, creating the file when missing), atomically.
void update_generated_block(const std::filesystem::path& file, const std::string& key, const std::string& text);

}  // namespace cvtocc::experiments
