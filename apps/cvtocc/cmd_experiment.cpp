// cvtocc experiment: the paper's tables on the synthetic world (docs/results.md).
//   experiment run GRID [--tier T] [--table NAME ...]   train + evaluate every pending run, resumably
//   experiment report GRID [--tier T] [--update FILE] [--summary FILE...]   tables, claims, charts from the records
//   experiment refresh GRID [--tier T]                   re-derive finished records from their runs' reports
//   experiment parallax --config C --preset P            the parallax budget of a temporal configuration
#include <algorithm>
#include <cstdio>
#include <iostream>
#include <set>

#include "cli_common.h"
#include "cvtocc/core/stop_request.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/subprocess.h"
#include "cvtocc/experiments/grid_spec.h"
#include "cvtocc/experiments/parallax.h"
#include "cvtocc/experiments/results_report.h"
#include "cvtocc/experiments/run_record.h"
#include "cvtocc/experiments/runner.h"

namespace cvtocc::cli {

namespace {

void add_location_options(CLI::App* cmd, experiments::RunnerOptions& o) {
  cmd->add_option("--tier", o.tier, "grid tier: its seeds, schedule and world (e.g. full, quick)");
  cmd->add_option("--records-dir", o.records_dir,
                  "run records (one JSON per finished run); default: <grid folder>/records/<grid name>");
}

}  // namespace

void register_experiment_command(CLI::App& app, const GlobalOptions& globals) {
  auto* cmd = app.add_subcommand("experiment", "the paper's tables: resumable training grids, seeds, reports");
  cmd->require_subcommand(1);

  {
    struct Options {
      std::string grid;
      experiments::RunnerOptions runner;
    };
    auto opts = std::make_shared<Options>();
    auto* run = cmd->add_subcommand("run", "train and evaluate every pending run of a grid tier (skips finished runs, resumes interrupted ones)");
    run->add_option("grid", opts->grid, "grid file (experiments/*.yaml)")->required();
    add_location_options(run, opts->runner);
    run->add_option("--table", opts->runner.tables, "only the cells of these tables (repeatable); default: all");
    run->add_option("--cell", opts->runner.cells, "only these cells (repeatable); default: all of the tables'");
    run->add_option("--runs-dir", opts->runner.runs_dir, "work folders of the runs (checkpoints, logs, reports)");
    run->add_option("--data-dir", opts->runner.data_dir, "where the synthetic worlds are generated");
    run->add_flag("--dry-run", opts->runner.dry_run, "list the runs and their state; default: run them");
    run->add_flag("--rerun-changed", opts->runner.rerun_changed,
                  "replace records whose config, seed or world changed; default: stop with an error");
    run->add_flag("--allow-mixed-commits", opts->runner.allow_mixed_commits,
                  "continue run folders that another commit of cvtocc trained (the record lists each session's "
                  "commit); default: stop with an error naming the folder");
    run->add_flag("--keep-checkpoints", opts->runner.keep_checkpoints,
                  "keep every checkpoint of a finished run; default: delete latest.safetensors and the epoch "
                  "checkpoints the tier's learning curve does not read once the run's record is written");
    run->add_option("--ablations", opts->runner.ablations,
                    "history ablations every temporal run is also evaluated under (eval --history), comma-separated; "
                    "'' for none; finished records lacking one take it where their run kept its weights; default: "
                    "copies,shuffled,none")
        ->delimiter(',')
        ->check(CLI::IsMember({"copies", "shuffled", "none", ""}));
    run->add_option("--abort-after-step", opts->runner.abort_after_step,
                    "testing: kill the first training after this step, as a crash would; default: 0 (never)")
        ->check(non_negative());
    run->callback([opts, &globals]() {
      // SIGTERM, SIGINT and SIGUSR1 reach the run in progress, which saves its checkpoint; the grid then stops with
      // exit code 75 and resumes next time.
      const StopOnSignals stop_on_signals;
      const auto grid = experiments::load_grid_spec(opts->grid);
      auto o = opts->runner;
      o.cvtocc = current_executable();
      o.threads = globals.threads;
      o.device = globals.device;
      o.ablations.erase(std::remove(o.ablations.begin(), o.ablations.end(), std::string()), o.ablations.end());
      const auto s = experiments::run_grid(grid, o);
      const std::string work = o.dry_run ? std::to_string(s.planned - s.skipped) + " to run"
                                         : std::to_string(s.ran) + " run now (" + std::to_string(s.resumed) + " resumed)";
      std::printf("%s tier %s: %d runs, %d already done, %s; records in %s\n", grid.name.c_str(), o.tier.c_str(),
                  s.planned, s.skipped, work.c_str(), experiments::records_dir(grid, o).string().c_str());
      if (!o.dry_run && !o.ablations.empty()) {
        std::printf("history ablations: %d runs evaluated under them now; %d finished temporal records lack them and "
                    "kept no weights here\n", s.ablated, s.no_weights);
      }
    });
  }
  {
    struct Options {
      std::string grid, out, update, charts, link_prefix = "results/";
      std::vector<std::string> summary;
      experiments::RunnerOptions runner;
    };
    auto opts = std::make_shared<Options>();
    auto* rep = cmd->add_subcommand("report", "result tables, claims and charts of a grid tier from its run records");
    rep->add_option("grid", opts->grid, "grid file (experiments/*.yaml)")->required();
    add_location_options(rep, opts->runner);
    rep->add_option("--out,-o", opts->out, "write the Markdown here; default: stdout");
    rep->add_option("--update", opts->update,
                    "replace the tier's generated block in this Markdown file (e.g. docs/results.md); default: none");
    rep->add_option("--summary", opts->summary,
                    "replace the tier's summary block (\"<grid> <tier> summary\": the first table of methods and "
                    "the claims by verdict, the figures prose quotes) in these Markdown files, e.g. README.md");
    rep->add_option("--charts", opts->charts, "write PNG charts into this folder; default: none");
    rep->add_option("--link-prefix", opts->link_prefix, "how the Markdown links the charts");
    rep->callback([opts]() {
      const auto grid = experiments::load_grid_spec(opts->grid);
      grid.tier(opts->runner.tier);
      const auto records = experiments::records_for_report(grid, opts->runner);
      experiments::ReportOptions ro;
      ro.tier = opts->runner.tier;
      ro.charts_dir = opts->charts;
      ro.charts_link_prefix = opts->link_prefix;
      const std::string md = experiments::results_markdown(grid, records, ro);
      for (const auto& file : opts->summary) {
        experiments::update_generated_block(file, grid.name + " " + ro.tier + " summary",
                                            experiments::results_summary_markdown(grid, records, ro));
        std::printf("updated the summary block of %s\n", file.c_str());
      }
      if (!opts->update.empty()) {
        experiments::update_generated_block(opts->update, grid.name + " " + ro.tier, md);
        std::printf("updated %s (%zu records)\n", opts->update.c_str(), records.size());
      } else if (!opts->out.empty()) {
        write_text_atomically(opts->out, md);
      } else if (opts->summary.empty()) {  // nothing but the summaries asked for: no tables on stdout
        std::cout << md;
      }
    });
  }
  {
    struct Options {
      std::string grid;
      experiments::RunnerOptions runner;
    };
    auto opts = std::make_shared<Options>();
    auto* ref = cmd->add_subcommand(
        "refresh", "re-derive finished records' metrics from their runs' evaluation reports (nothing is rerun)");
    ref->add_option("grid", opts->grid, "grid file (experiments/*.yaml)")->required();
    add_location_options(ref, opts->runner);
    ref->add_option("--table", opts->runner.tables, "only the cells of these tables (repeatable); default: all");
    ref->add_option("--cell", opts->runner.cells, "only these cells (repeatable); default: all of the tables'");
    ref->add_option("--runs-dir", opts->runner.runs_dir, "work folders of the runs (checkpoints, logs, reports)");
    ref->add_flag("--reevaluate", opts->runner.reevaluate,
                  "first evaluate each finished run's final weights again with this binary (new metrics such as "
                  "RayIoU join the records; a run whose old metrics move is refused); default: reports as they are");
    ref->add_option("--data-dir", opts->runner.data_dir, "where the synthetic worlds are (with --reevaluate)");
    ref->callback([opts, &globals]() {
      const auto grid = experiments::load_grid_spec(opts->grid);
      auto o = opts->runner;
      o.cvtocc = current_executable();
      o.threads = globals.threads;
      o.device = globals.device;
      const auto s = experiments::refresh_records(grid, o);
      for (const auto& line : s.refused) std::fprintf(stderr, "%s\n", line.c_str());
      std::printf("%s tier %s: %d records refreshed, %d unchanged, %d without their run folder and report, %zu "
                  "refused\n",
                  grid.name.c_str(), opts->runner.tier.c_str(), s.refreshed, s.unchanged, s.no_run, s.refused.size());
      if (!s.refused.empty()) {
        throw input_error(opts->grid, ": ", s.refused.size(), " records left as they are (listed above)");
      }
    });
  }
  {
    struct Options {
      ConfigOptions config;
      std::string preset = "experiment";
      std::vector<double> ranges{10, 20, 40}, speeds{3, 7, 14};
    };
    auto opts = std::make_shared<Options>();
    auto* par = cmd->add_subcommand("parallax", "feature cells the line-of-sight sweep spans in the oldest history frame");
    opts->config.add_to(par, true);
    par->add_option("--preset", opts->preset, "synthetic rig and image size: tiny | experiment | parallax | waymo")
        ->check(CLI::IsMember({"tiny", "experiment", "parallax", "waymo"}));
    par->add_option("--ranges", opts->ranges, "voxel ranges abeam, metres")->delimiter(',')->check(in_range(0.1, 1000));
    par->add_option("--speeds", opts->speeds, "ego speeds, m/s")->delimiter(',')->check(in_range(0, 100));
    par->callback([opts]() {
      const auto cfg = opts->config.resolve();
      const auto rows = experiments::parallax_budget(cfg, opts->preset, opts->ranges, opts->speeds);
      std::printf("oldest history frame %.1f s back; finest feature stride %d; voxel %.2f m\n",
                  rows.empty() ? 0.0 : rows[0].span_s, experiments::finest_feature_stride(cfg), cfg.grid.voxel_size[1]);
      std::printf("| range (m) | speed (m/s) | camera | sweep (px) | feature cells | voxels swept | cells per voxel |\n");
      std::printf("|---|---|---|---|---|---|---|\n");
      for (const auto& r : rows) {
        std::printf("| %.0f | %.0f | %s | %.1f | %.1f | %.1f | %.2f |\n", r.range_m, r.speed_mps,
                    r.camera.empty() ? "none" : r.camera.c_str(), r.pixels, r.feature_cells, r.voxels_swept,
                    r.cells_per_voxel);
      }
    });
  }
}

}  // namespace cvtocc::cli
