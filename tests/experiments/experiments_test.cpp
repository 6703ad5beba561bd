// The experiments layer: grid files, aggregation over seeds and the 2-sigma rule on hand-made records, the
// report's tables, the parallax budget against a worked pinhole case, (the runner: runner_test.cpp).
#include <cmath>
#include <fstream>
#include <regex>

#include <gtest/gtest.h>

#include "../test_util.h"
#include "cvtocc/config/experiment_config.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/experiments/aggregate.h"
#include "cvtocc/experiments/grid_spec.h"
#include "cvtocc/experiments/parallax.h"
#include "cvtocc/experiments/results_report.h"
#include "cvtocc/experiments/runner.h"
#include "cvtocc/experiments/run_record.h"

namespace fs = std::filesystem;
using namespace cvtocc;
using namespace cvtocc::experiments;

namespace {

RunRecord record(const std::string& cell, uint64_t seed, double miou, double near = NAN, double far = NAN) {
  RunRecord r;
  r.grid = "g";
  r.tier = "full";
  r.cell = cell;
  r.seed = seed;
  r.metrics["miou"] = miou;
  if (!std::isnan(near)) r.metrics["near_miou"] = near;
  if (!std::isnan(far)) r.metrics["far_miou"] = far;
  r.commit = "abc";
  r.machine = {{"cpu", "test cpu"}, {"cores", 2}, {"memory", "1 GiB"}};
  r.train.wall_seconds = 10.0;
  r.train.peak_rss_mib = 100.0;
  r.train.log = {{"seconds_per_step", 0.5}};
  r.eval.wall_seconds = 2.0;
  r.eval.peak_rss_mib = 50.0;
  r.headline_classes = {"ROAD"};
  r.metrics["class:ROAD"] = miou + 1;
  return r;
}

ClaimSpec claim(const std::vector<ClaimTerm>& terms) {
  ClaimSpec c;
  c.text = "t";
  c.terms = terms;
  return c;
}

void write(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p) << text;
}

}  // namespace

TEST(Aggregate, MeanAndSampleStandardDeviation) {
  const Stats s = stats_of({1.0, 2.0, 3.0, 6.0});
  EXPECT_EQ(s.n, 4);
  EXPECT_DOUBLE_EQ(s.mean, 3.0);
  EXPECT_NEAR(s.std, std::sqrt(14.0 / 3.0), 1e-12);  // Σ (x − 3)² = 4 + 1 + 0 + 9, over n − 1 = 3
  const Stats one = stats_of({5.0, NAN});
  EXPECT_EQ(one.n, 1);
  EXPECT_DOUBLE_EQ(one.mean, 5.0);
  EXPECT_TRUE(std::isnan(one.std));
  EXPECT_TRUE(std::isnan(stats_of({}).mean));
}

TEST(Aggregate, PooledStandardDeviationWeighsByDegreesOfFreedom) {
  const Stats a = stats_of({1, 2, 3});       // s² = 1, 2 dof
  const Stats b = stats_of({0, 4});          // s² = 8, 1 dof
  EXPECT_NEAR(pooled_std({a, b}), std::sqrt((2 * 1.0 + 1 * 8.0) / 3.0), 1e-12);
  EXPECT_TRUE(std::isnan(pooled_std({a, stats_of({1})})));
}

TEST(Aggregate, CellStatsKeepSeedOrderAndSkipOtherCells) {
  const std::vector<RunRecord> recs = {record("a", 0, 10), record("b", 0, 50), record("a", 1, 12), record("a", 2, 14)};
  const Stats s = cell_stats(recs, "a", "miou");
  EXPECT_EQ(s.n, 3);
  EXPECT_DOUBLE_EQ(s.mean, 12.0);
  EXPECT_DOUBLE_EQ(s.std, 2.0);
  EXPECT_EQ(s.seeds, (std::vector<uint64_t>{0, 1, 2}));
  EXPECT_EQ(cell_stats(recs, "a", "near_miou").n, 0);
}

TEST(Aggregate, TwoSigmaRuleGivesEachVerdict) {
  // a: 10, 12, 14 (s = 2); b: 4, 6, 8 (s = 2); σ_p = 2.
  std::vector<RunRecord> recs;
  for (uint64_t k = 0; k < 3; ++k) {
    recs.push_back(record("a", k, 10 + 2.0 * k));
    recs.push_back(record("b", k, 4 + 2.0 * k));
    recs.push_back(record("c", k, 7 + 2.0 * k));
  }
  const auto ab = evaluate_claim(claim({{1, "a", "miou"}, {-1, "b", "miou"}}), recs);
  EXPECT_DOUBLE_EQ(ab.value, 6.0);
  EXPECT_DOUBLE_EQ(ab.pooled_std, 2.0);
  EXPECT_EQ(ab.verdict, Verdict::Reproduced);  // 6 > 4
  EXPECT_EQ(evaluate_claim(claim({{1, "a", "miou"}, {-1, "c", "miou"}}), recs).verdict,
            Verdict::NotSignificant);  // 3 < 4
  EXPECT_EQ(evaluate_claim(claim({{1, "b", "miou"}, {-1, "a", "miou"}}), recs).verdict, Verdict::Reversed);
  // Exactly 2σ is not enough.
  recs.push_back(record("d", 0, 8));
  recs.push_back(record("d", 1, 10));
  recs.push_back(record("d", 2, 12));
  EXPECT_EQ(evaluate_claim(claim({{1, "d", "miou"}, {-1, "b", "miou"}}), recs).verdict, Verdict::NotSignificant);
  // One run in a cell: no σ, no verdict.
  recs.push_back(record("e", 0, 100));
  const auto one = evaluate_claim(claim({{1, "e", "miou"}, {-1, "b", "miou"}}), recs);
  EXPECT_EQ(one.verdict, Verdict::Undetermined);
  EXPECT_EQ(one.min_runs, 1);
  EXPECT_EQ(evaluate_claim(claim({{1, "missing", "miou"}}), recs).verdict, Verdict::Undetermined);
}

TEST(Aggregate, DifferenceOfDifferencesPoolsAllFourGroups) {
  // Gain near = (20 − 10) = 10, gain far = (12 − 10) = 2: 8 points; every group has s = 1.
  std::vector<RunRecord> recs;
  for (uint64_t k = 0; k < 3; ++k) {
    const double d = static_cast<double>(k) - 1.0;
    recs.push_back(record("cvt", k, 0, 20 + d, 12 + d));
    recs.push_back(record("bev", k, 0, 10 + d, 10 + d));
  }
  const auto r = evaluate_claim(
      claim({{1, "cvt", "near_miou"}, {-1, "bev", "near_miou"}, {-1, "cvt", "far_miou"}, {1, "bev", "far_miou"}}), recs);
  EXPECT_DOUBLE_EQ(r.value, 8.0);
  EXPECT_DOUBLE_EQ(r.pooled_std, 1.0);
  EXPECT_EQ(r.verdict, Verdict::Reproduced);
}

TEST(GridSpec, ReadsCellsTablesClaimsAndRejectsBadKeys) {
  const auto dir = test::temp_dir();
  write(dir / "c.yaml", "train:\n  epochs: 1\n");
  write(dir / "g.yaml", R"(name: g
dataset: {preset: tiny, seed: 3, scenes: 3}
tiers:
  full: {seeds: [0, 1]}
  quick: {seeds: [5], set: [train.max_iters=2], dataset: {frames: 9}}
cells:
  a: {label: A, config: c.yaml, attrs: {span_s: 0.6}}
  b: {config: c.yaml, set: [loss.top_weight=0]}
tables:
  t1: {kind: classes, cells: [a, b], paper: {a: {miou: 27.37}}}
  f4: {kind: curve, x: span_s, series: {A: [a]}}
claims:
  - {text: a beats b, table: t1, terms: [[1, a, miou], [-1, b, miou]]}
)");
  const GridSpec g = load_grid_spec(dir / "g.yaml");
  EXPECT_EQ(g.name, "g");
  ASSERT_EQ(g.cells.size(), 2u);
  EXPECT_EQ(g.cell("a").label, "A");
  EXPECT_EQ(g.cell("b").label, "b");
  EXPECT_EQ(g.cell("b").set, (std::vector<std::string>{"loss.top_weight=0"}));
  EXPECT_EQ(g.tier("quick").dataset.key(), "tiny-w3-3x9-vp");
  EXPECT_EQ(g.tier("full").dataset.key(), "tiny-w3-3xp-vp");
  EXPECT_EQ(g.tier("quick").seeds, (std::vector<uint64_t>{5}));
  EXPECT_DOUBLE_EQ(g.table("t1").paper.at("a").at("miou"), 27.37);
  EXPECT_EQ(g.table("f4").kind, TableKind::Curve);
  EXPECT_EQ(g.cells_of({"f4"}), (std::vector<std::string>{"a"}));
  EXPECT_EQ(g.cells_of({}), (std::vector<std::string>{"a", "b"}));
  ASSERT_EQ(g.claims.size(), 1u);
  EXPECT_EQ(g.claims[0].terms[1].coef, -1.0);

  write(dir / "bad1.yaml", "name: x\ntiers: {full: {seeds: [0]}}\ncells: {a: {config: c.yaml, colour: red}}\n");
  auto msg = test::error_message([&] { load_grid_spec(dir / "bad1.yaml"); });
  EXPECT_NE(msg.find("bad1.yaml"), std::string::npos) << msg;
  EXPECT_NE(msg.find("cells.a.colour"), std::string::npos) << msg;
  write(dir / "bad2.yaml", "name: x\ntiers: {full: {seeds: [0]}}\ncells: {a: {config: c.yaml}}\n"
                           "tables: {t: {kind: summary, cells: [a, zz]}}\n");
  msg = test::error_message([&] { load_grid_spec(dir / "bad2.yaml"); });
  EXPECT_NE(msg.find("no cell 'zz'"), std::string::npos) << msg;
  write(dir / "bad3.yaml", "name: x\ntiers: {full: {seeds: [0]}}\ncells: {a: {config: nothere.yaml}}\n");
  msg = test::error_message([&] { load_grid_spec(dir / "bad3.yaml"); });
  EXPECT_NE(msg.find("no such file"), std::string::npos) << msg;
  write(dir / "bad4.yaml", "name: x\ntiers: {full: {seeds: [0]}}\ncells: {a: {config: c.yaml}}\n"
                           "claims: [{text: t, terms: [[1, a, accuracy]]}]\n");
  msg = test::error_message([&] { load_grid_spec(dir / "bad4.yaml"); });
  EXPECT_NE(msg.find("unknown metric 'accuracy'"), std::string::npos) << msg;
  msg = test::error_message([&] { g.tier("huge"); });
  EXPECT_NE(msg.find("tiers: full, quick"), std::string::npos) << msg;
}

TEST(ResultsReport, TablesShowMeanSpreadPaperAndVerdicts) {
  const auto dir = test::temp_dir();
  write(dir / "c.yaml", "train:\n  epochs: 1\n");
  write(dir / "g.yaml", R"(name: g
tiers: {full: {seeds: [0, 1, 2]}}
cells:
  a: {label: Method A, config: c.yaml, attrs: {frames: 7, span_s: 3.0}}
  b: {label: Method B, config: c.yaml, attrs: {frames: 3, span_s: 0.6}}
tables:
  t1: {title: Table 1, kind: classes, cells: [a, b], paper: {a: {miou: 27.37}}}
  t2: {title: Table 2, kind: summary, columns: [frames], cells: [a, b]}
  t3: {title: Table 3, kind: splits, cells: [a, b]}
  f4: {title: Fig 4, kind: curve, x: span_s, x_label: span (s), series: {A and B: [b, a]}}
claims:
  - {text: A beats B, table: t1, terms: [[1, a, miou], [-1, b, miou]]}
)");
  const GridSpec g = load_grid_spec(dir / "g.yaml");
  std::vector<RunRecord> recs;
  for (uint64_t k = 0; k < 3; ++k) {
    recs.push_back(record("a", k, 9 + k));   // 10 ± 1
    recs.push_back(record("b", k, 4 + k));   // 5 ± 1
  }
  RunRecord other = record("a", 9, 99);
  other.tier = "quick";  // another tier's record is ignored
  recs.push_back(other);
  ReportOptions ro;
  ro.charts_dir = dir / "charts";
  ro.charts_link_prefix = "charts/";
  const std::string md = results_markdown(g, recs, ro);
  EXPECT_NE(md.find("| Method A | 3 | 10.00 ± 1.00 | 11.00 ± 1.00 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| *Method A, paper (Occ3D-Waymo)* | – | 27.37 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| Method | frames | runs | mIoU |"), std::string::npos) << md;
  EXPECT_NE(md.find("| Method B | 3 | 3 | 5.00 ± 1.00 |"), std::string::npos) << md;
  EXPECT_NE(md.find("9.00 (seed 0), 10.00 (seed 1), 11.00 (seed 2)"), std::string::npos) << md;
  EXPECT_NE(md.find("| A and B | 5.00 ± 1.00 | 10.00 ± 1.00 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| A beats B | t1 | 5.00 | 2.00 | 3 | **reproduced** |"), std::string::npos) << md;
  EXPECT_NE(md.find("Runs: 6 records"), std::string::npos) << md;
  for (const char* t : {"t1", "t2", "t3", "f4"}) {
    EXPECT_TRUE(fs::exists(dir / "charts" / (std::string("g_full_") + t + ".png"))) << t;
  }
  EXPECT_NE(md.find("](charts/g_full_t1.png)"), std::string::npos);
}

// A grid "g" of tier full with seeds 0, 1, 2 in `dir`, its cells' config c.yaml: `rest` holds its cells,
// tables and claims.
static GridSpec three_seed_grid(const fs::path& dir, const std::string& rest) {
  write(dir / "c.yaml", "train:\n  epochs: 1\n");
  write(dir / "g.yaml", "name: g\ntiers: {full: {seeds: [0, 1, 2]}}\n" + rest);
  return load_grid_spec(dir / "g.yaml");
}

// The summary block: the first table of methods with the paper's column, and the claims grouped by verdict with
// value and 2 σ_p, so that prose quotes generated figures; a claim on a cell without runs has no verdict.
TEST(ResultsReport, SummaryGivesTheMethodsAndTheClaimsByVerdict) {
  const auto dir = test::temp_dir();
  const GridSpec g = three_seed_grid(dir, R"(cells:
  a: {label: Method A, config: c.yaml}
  b: {label: Method B, config: c.yaml}
  c: {label: Method C, config: c.yaml}
tables:
  t3: {title: Table 3, kind: splits, cells: [a, b]}
  t1: {title: Table 1, kind: classes, cells: [a, b, c], paper: {a: {miou: 27.37}}}
claims:
  - {text: A beats B, table: t1, terms: [[1, a, miou], [-1, b, miou]]}
  - {text: B beats A, table: t1, terms: [[1, b, miou], [-1, a, miou]]}
  - {text: A beats A, table: t1, terms: [[1, a, miou], [-1, a, miou]]}
  - {text: "A beats A in a claim whose text is long enough to need a second line in the generated summary block",
     table: t1, terms: [[1, a, miou], [-1, a, miou]]}
  - {text: C beats A, table: t1, terms: [[1, c, miou], [-1, a, miou]]}
)");
  std::vector<RunRecord> recs;
  for (uint64_t k = 0; k < 3; ++k) {
    recs.push_back(record("a", k, 9 + k));  // 10 ± 1
    recs.push_back(record("b", k, 4 + k));  // 5 ± 1
  }
  const std::string md = results_summary_markdown(g, recs, ReportOptions{});
  EXPECT_NE(md.find("| method (Table 1) | runs | mIoU, mean ± sd | paper mIoU (Occ3D-Waymo) |"), std::string::npos)
      << md;
  EXPECT_NE(md.find("| Method A | 3 | 10.00 ± 1.00 | 27.37 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| Method C | 0 | – |  |"), std::string::npos) << md;
  EXPECT_NE(md.find("**5 claims** (value against 2 σ_p, percentage points):\n\n- 1 reproduced: A beats B (+5.00 "
                    "against 2.00).\n- 1 reversed: B beats A (-5.00 against 2.00).\n- 2 not significant: A beats A "
                    "(+0.00 against 2.00); A beats A in a claim whose text is long enough to need a second\n"
                    "  line in the generated summary block (+0.00 against 2.00).\n- 1 undetermined (too few runs): C beats "
                    "A.\n"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("the 6 run records of grid `g`, tier `full`"), std::string::npos) << md;
  // Written into its own block of a file that holds other text, which stays.
  write(dir / "README.md", "# x\n\n<!-- BEGIN GENERATED: g full summary -->\nold\n<!-- END GENERATED: g full summary -->\ntail\n");
  update_generated_block(dir / "README.md", "g full summary", md);
  const std::string readme = read_text_file(dir / "README.md");
  EXPECT_EQ(readme.find("old"), std::string::npos);
  EXPECT_EQ(readme.rfind("tail\n"), readme.size() - 5);
  EXPECT_NE(readme.find("1 reproduced: A beats B"), std::string::npos);
}

// Every "<grid> <tier> summary" block of the README and of docs/results.md is what the committed run records give
// today, so that the figures prose quotes cannot go stale: a new record means regenerating the blocks.
TEST(ResultsReport, TheDocsSummaryBlocksAreWhatTheRecordsGive) {
  const fs::path src = CVTOCC_SOURCE_DIR;
  const std::regex begin("<!-- BEGIN GENERATED: ([a-z0-9_]+) ([a-z0-9_]+) summary -->\n");
  int blocks = 0;
  for (const char* file : {"README.md", "docs/results.md"}) {
    const std::string text = read_text_file(src / file);
    for (std::sregex_iterator m(text.begin(), text.end(), begin), end; m != end; ++m) {
      const std::string grid = (*m)[1], tier = (*m)[2];
      const std::string close = "<!-- END GENERATED: " + grid + " " + tier + " summary -->";
      const size_t from = static_cast<size_t>(m->position() + m->length()), to = text.find(close, from);
      ASSERT_NE(to, std::string::npos) << file << ": no " << close;
      const GridSpec g = load_grid_spec(src / "experiments" / (grid + ".yaml"));
      RunnerOptions o;
      o.tier = tier;
      ReportOptions ro;
      ro.tier = tier;
      EXPECT_EQ(text.substr(from, to - from), results_summary_markdown(g, records_for_report(g, o), ro))
          << file << "'s block '" << grid << " " << tier << " summary' is stale: run `cvtocc experiment report "
          << "experiments/" << grid << ".yaml --tier " << tier << " --summary " << file << "`";
      ++blocks;
    }
  }
  EXPECT_GE(blocks, 2) << "README.md's results at a glance should quote generated summary blocks";
}

namespace {

// A hand-made 3-class report: A, B and FREE (label 2); rows ground truth, columns prediction.
nlohmann::json three_class_report(const nlohmann::json& matrix) {
  const nlohmann::json split = {{"miou", 0.5}};
  return {{"miou", 0.5},
          {"miou_nonfree", 0.4},
          {"classes", {"A", "B", "FREE"}},
          {"free_label", 2},
          {"per_class_iou", {{"A", 0.5}, {"B", 0.25}, {"FREE", 0.75}}},
          {"splits",
           {{"binary", {{"occupied_iou", 0.6}, {"free_iou", 0.7}}},
            {"range", {{"near", split}, {"far", split}}},
            {"speed", {{"fast", split}, {"slow", split}}}}},
          {"confusion_matrix", matrix}};
}

}  // namespace

TEST(RunRecord, PredictionVolumeFromTheConfusionMatrix) {
  // Ground truth A = 5, B = 4, FREE = 13 voxels; predicted A = 7, B = 3, FREE = 12.
  const auto m = metrics_from_report(three_class_report({{4, 0, 1}, {1, 2, 1}, {2, 1, 10}}), "r.json");
  EXPECT_DOUBLE_EQ(m.at("miou"), 50.0);
  EXPECT_DOUBLE_EQ(m.at("class:B"), 25.0);
  EXPECT_NEAR(m.at("volume:A"), 100.0 * 7 / 5, 1e-12);
  EXPECT_NEAR(m.at("volume:B"), 100.0 * 3 / 4, 1e-12);
  EXPECT_EQ(m.count("volume:FREE"), 0u);
  EXPECT_NEAR(m.at("occupied_volume"), 100.0 * 10 / 9, 1e-12);
  EXPECT_NEAR(m.at("free_as_occupied"), 100.0 * 3 / 13, 1e-12);  // FREE row: 2 called A, 1 called B
  EXPECT_NEAR(m.at("occupied_as_free"), 100.0 * 2 / 9, 1e-12);   // one A and one B called FREE
  // A class absent from the ground truth has no volume (NaN), however much is predicted.
  const auto absent = metrics_from_report(three_class_report({{0, 0, 0}, {1, 2, 1}, {2, 1, 10}}), "r.json");
  EXPECT_TRUE(std::isnan(absent.at("volume:A")));
  // An older report without the matrix gives the IoU metrics only.
  auto old = three_class_report({});
  old.erase("confusion_matrix");
  EXPECT_EQ(metrics_from_report(old, "r.json").count("occupied_volume"), 0u);
  // A malformed matrix is an error naming the report.
  auto msg = test::error_message([] { metrics_from_report(three_class_report({{4, 0}, {1, 2}}), "r.json"); });
  EXPECT_NE(msg.find("r.json: confusion_matrix is not 3 x 3"), std::string::npos) << msg;
  msg = test::error_message([] { metrics_from_report(three_class_report({{4, 0, 1}, {1, -2, 1}, {2, 1, 10}}), "r.json"); });
  EXPECT_NE(msg.find("r.json: confusion_matrix[1][1] is not a count"), std::string::npos) << msg;
  EXPECT_TRUE(is_known_metric("occupied_volume"));
  EXPECT_TRUE(is_known_metric("volume:VEHICLE"));
  EXPECT_FALSE(is_known_metric("volume:"));
}

TEST(RunRecord, RayIouMetricsWhenTheReportHasThem) {
  auto r = three_class_report({{4, 0, 1}, {1, 2, 1}, {2, 1, 10}});
  EXPECT_EQ(metrics_from_report(r, "r.json").count("rayiou"), 0u);  // a report from before RayIoU
  r["ray_iou"] = {{"rayiou", 0.3}, {"at_threshold", {{"rayiou@1", 0.2}, {"rayiou@2", 0.3}, {"rayiou@4", 0.4}}}};
  const auto m = metrics_from_report(r, "r.json");
  EXPECT_DOUBLE_EQ(m.at("rayiou"), 30.0);
  EXPECT_DOUBLE_EQ(m.at("rayiou@1"), 20.0);
  EXPECT_DOUBLE_EQ(m.at("rayiou@4"), 40.0);
  EXPECT_DOUBLE_EQ(m.at("miou"), 50.0);
  EXPECT_TRUE(is_known_metric("rayiou"));
  EXPECT_TRUE(is_known_metric("rayiou@2"));
  EXPECT_FALSE(is_known_metric("rayiou@"));
}

TEST(ResultsReport, VolumeTableShowsPredictedClassesOnly) {
  const auto dir = test::temp_dir();
  write(dir / "c.yaml", "train:\n  epochs: 1\n");
  write(dir / "g.yaml", R"(name: g
tiers: {full: {seeds: [0, 1]}}
cells:
  a: {label: Method A, config: c.yaml}
  b: {label: Method B, config: c.yaml}
tables:
  v: {title: Volume, kind: volume, cells: [a, b]}
)");
  const GridSpec g = load_grid_spec(dir / "g.yaml");
  EXPECT_EQ(g.table("v").kind, TableKind::Volume);
  std::vector<RunRecord> recs;
  for (uint64_t k = 0; k < 2; ++k) {
    RunRecord r = record("a", k, 10);
    r.headline_classes = {"ROAD", "POLE"};
    r.metrics["occupied_volume"] = 190 + 20.0 * k;  // 200 ± 14.14
    r.metrics["free_as_occupied"] = 25;
    r.metrics["occupied_as_free"] = 20;
    r.metrics["volume:ROAD"] = 100;
    r.metrics["volume:POLE"] = 0;  // never predicted: no column
    recs.push_back(r);
  }
  recs.push_back(record("b", 0, 10));  // an older record without the volume: no runs in the table
  const std::string md = results_markdown(g, recs, ReportOptions{});
  EXPECT_NE(md.find("| Method | runs | occupied volume (% of true) | free called occupied (%) | occupied called free "
                    "(%) | ROAD volume (%) |\n"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("| Method A | 2 | 200.00 ± 14.14 | 25.00 ± 0.00 | 20.00 ± 0.00 | 100.00 ± 0.00 |"),
            std::string::npos)
      << md;
  EXPECT_NE(md.find("| Method B | 0 | – | – | – | – |"), std::string::npos) << md;
  EXPECT_EQ(md.find("POLE volume"), std::string::npos) << md;
}

// A record's history_ablations become metrics on reading: each ablation's own (history:<a>:<m>) and the drop
// run by run (reliance:<a>:<m> = the protocol's metric minus the ablation's); a skipped ablation gives none.
TEST(RunRecord, HistoryAblationsGiveTheirMetricsAndTheDropsRunByRun) {
  const auto dir = test::temp_dir();
  nlohmann::json rec = {{"schema", kRunRecordSchema}, {"grid", "g"}, {"tier", "full"}, {"cell", "a"}, {"seed", 1},
                        {"fingerprint", "f"}, {"metrics", {{"miou", 20.0}, {"occupied_iou", 40.0}}},
                        {"history_ablations",
                         {{"copies", {{"metrics", {{"miou", 18.5}, {"occupied_iou", 41.0}}}}},
                          {"shuffled", {{"skipped", "the evaluation split has 1 scene"}}},
                          {"none", {{"metrics", {{"miou", nullptr}, {"occupied_iou", 30.0}}}}}}}};
  write(dir / "r.json", rec.dump());
  const RunRecord r = read_run_record(dir / "r.json");
  EXPECT_DOUBLE_EQ(r.metrics.at("history:copies:miou"), 18.5);
  EXPECT_DOUBLE_EQ(r.metrics.at("reliance:copies:miou"), 1.5);
  EXPECT_DOUBLE_EQ(r.metrics.at("reliance:copies:occupied_iou"), -1.0);
  EXPECT_DOUBLE_EQ(r.metrics.at("reliance:none:occupied_iou"), 10.0);
  EXPECT_TRUE(std::isnan(r.metrics.at("reliance:none:miou")));
  EXPECT_EQ(r.metrics.count("history:shuffled:miou"), 0u);
  EXPECT_TRUE(is_known_metric("reliance:copies:miou"));
  EXPECT_TRUE(is_known_metric("history:shuffled:rayiou@2"));
  EXPECT_TRUE(is_known_metric("reliance:none:class:ROAD"));
  EXPECT_FALSE(is_known_metric("reliance:mirror:miou"));
  EXPECT_FALSE(is_known_metric("reliance:copies:accuracy"));
  EXPECT_FALSE(is_known_metric("reliance:copies:reliance:copies:miou"));
  EXPECT_FALSE(is_known_metric("history:copies"));
}

// A learning curve: the record's checkpoints give step:<N>:<metric>, and the final weights the same at the run's
// steps; the table has a column per step and the chart a line per cell.
TEST(ResultsReport, LearningCurveFromTheCheckpointsAndTheFinalWeights) {
  const auto dir = test::temp_dir();
  nlohmann::json rec = {{"schema", kRunRecordSchema}, {"grid", "g"}, {"tier", "full"}, {"cell", "a"}, {"seed", 0},
                        {"fingerprint", "f"}, {"metrics", {{"miou", 30.0}}},
                        {"train", {{"log", {{"steps", 40}}}}}, {"eval", nlohmann::json::object()},
                        {"cvtocc", {{"commit", "abc"}}}, {"machine", {{"cpu", "test cpu"}, {"cores", 2}}},
                        {"checkpoints", {{"10", {{"epoch", 1}, {"metrics", {{"miou", 10.0}}}}},
                                         {"20", {{"epoch", 2}, {"metrics", {{"miou", 20.0}}}}}}}};
  write(dir / "r.json", rec.dump());
  const RunRecord r = read_run_record(dir / "r.json");
  EXPECT_DOUBLE_EQ(r.metrics.at("step:10:miou"), 10.0);
  EXPECT_DOUBLE_EQ(r.metrics.at("step:40:miou"), 30.0);
  EXPECT_TRUE(is_known_metric("step:510:occupied_iou"));
  EXPECT_FALSE(is_known_metric("step::miou"));
  EXPECT_FALSE(is_known_metric("step:5x:miou"));
  EXPECT_FALSE(is_known_metric("step:10:reliance:copies:miou"));
  EXPECT_FALSE(is_known_metric("reliance:copies:step:10:miou"));
  write(dir / "c.yaml", "train:\n  epochs: 1\n");
  write(dir / "g.yaml", R"(name: g
tiers: {full: {seeds: [0, 1], checkpoint_epochs: [1, 2]}}
cells: {a: {label: Method A, config: c.yaml}}
tables:
  lc: {title: Curve, kind: learning_curve, cells: [a]}
)");
  const GridSpec g = load_grid_spec(dir / "g.yaml");
  EXPECT_EQ(g.tier("full").checkpoint_epochs, (std::vector<int64_t>{1, 2}));
  std::vector<RunRecord> recs{r};
  RunRecord second = r;
  second.seed = 1;
  for (auto& [k, v] : second.metrics) v += 2;  // 12, 22, 32
  recs.push_back(second);
  ReportOptions o;
  o.tier = "full";
  o.charts_dir = dir / "charts";
  const std::string md = results_markdown(g, recs, o);
  EXPECT_NE(md.find("| Method | metric | runs | 10 steps | 20 steps | 40 steps |"), std::string::npos) << md;
  EXPECT_NE(md.find("| Method A | miou | 2 | 11.00 ± 1.41 | 21.00 ± 1.41 | 31.00 ± 1.41 |"), std::string::npos) << md;
  EXPECT_TRUE(fs::exists(dir / "charts" / "g_full_lc.png"));
  write(dir / "bad.yaml", "name: g\ntiers: {full: {seeds: [0], checkpoint_epochs: [2, 1]}}\ncells: {a: {config: c.yaml}}\n");
  const auto msg = test::error_message([&] { load_grid_spec(dir / "bad.yaml"); });
  EXPECT_NE(msg.find("increasing epochs"), std::string::npos) << msg;
}

// Grids that name each other in their claims are refused, not loaded forever.
TEST(GridSpec, GridsNamingEachOtherAreRefused) {
  const auto dir = test::temp_dir();
  write(dir / "c.yaml", "train:\n  epochs: 1\n");
  write(dir / "a.yaml", "name: a\ntiers: {full: {seeds: [0]}}\ncells: {x: {config: c.yaml}}\n"
                        "claims: [{text: t, terms: [[1, x, miou], [-1, x, miou, b.yaml]]}]\n");
  write(dir / "b.yaml", "name: b\ntiers: {full: {seeds: [0]}}\ncells: {x: {config: c.yaml}}\n"
                        "claims: [{text: t, terms: [[1, x, miou], [-1, x, miou, a.yaml]]}]\n");
  const auto msg = test::error_message([&] { load_grid_spec(dir / "a.yaml"); });
  EXPECT_NE(msg.find("name each other"), std::string::npos) << msg;
}

// The reliance table: the metric with the protocol's history, under each ablation, and the paired drops with
// their spread over seeds; a claim on a drop takes the sd of the per-run drops (not the two cells' spreads).
TEST(ResultsReport, RelianceTableShowsTheDropsWithTheirSpread) {
  const auto dir = test::temp_dir();
  const GridSpec g = three_seed_grid(dir, R"(cells:
  a: {label: Method A, config: c.yaml}
tables:
  r: {title: Reliance, kind: reliance, cells: [a]}
claims:
  - {text: a leans on its history, table: r, terms: [[1, a, "reliance:copies:miou"]]}
)");
  EXPECT_EQ(g.table("r").kind, TableKind::Reliance);
  std::vector<RunRecord> recs;
  for (uint64_t k = 0; k < 3; ++k) {
    RunRecord r = record("a", k, 20 + 2.0 * k);            // 20, 22, 24: sd 2
    r.metrics["history:copies:miou"] = 19 + 2.0 * k;       // the drop is 1 in every run: sd 0
    r.metrics["reliance:copies:miou"] = 1.0 + 0.1 * k;     // 1.0, 1.1, 1.2: mean 1.1, sd 0.1
    recs.push_back(r);
  }
  ReportOptions o;
  o.tier = "full";
  o.charts_dir = dir / "charts";
  const std::string md = results_markdown(g, recs, o);
  EXPECT_NE(md.find("| Method | runs | mIoU | mIoU, copies | mIoU, shuffled | mIoU, none | mIoU − copies |"),
            std::string::npos) << md;
  EXPECT_NE(md.find("| Method A | 3 | 22.00 ± 2.00 | 21.00 ± 2.00 | – | – | 1.10 ± 0.10 |"), std::string::npos) << md;
  EXPECT_NE(md.find("| a leans on its history | r | 1.10 | 0.20 | 3 | **reproduced** |"), std::string::npos) << md;
  EXPECT_TRUE(fs::exists(dir / "charts" / "g_full_r.png"));
}

// A claim across worlds: a term's fourth element names another grid file, whose records (the same tier) count
// for that term only, by that grid's name.
TEST(Aggregate, ClaimAcrossGridsTakesEachTermFromItsGrid) {
  const auto dir = test::temp_dir();
  write(dir / "c.yaml", "train:\n  epochs: 1\n");
  write(dir / "other.yaml", "name: other\ntiers: {full: {seeds: [0, 1]}}\ncells: {a: {config: c.yaml}, b: {config: c.yaml}}\n");
  write(dir / "g.yaml", R"(name: g
tiers: {full: {seeds: [0, 1]}}
cells: {a: {config: c.yaml}, b: {config: c.yaml}}
claims:
  - {text: "a's gain is larger here", terms: [[1, a, miou], [-1, b, miou], [-1, a, miou, other.yaml], [1, b, miou, other.yaml]]}
)");
  const GridSpec g = load_grid_spec(dir / "g.yaml");
  ASSERT_EQ(g.claims[0].terms.size(), 4u);
  EXPECT_EQ(g.claims[0].terms[2].grid, "other");
  std::vector<RunRecord> recs;
  for (uint64_t k = 0; k < 2; ++k) {
    recs.push_back(record("a", k, 30 + k));  // here: a − b = 10
    recs.push_back(record("b", k, 20 + k));
    RunRecord oa = record("a", k, 22 + k), ob = record("b", k, 20 + k);  // there: a − b = 2
    oa.grid = ob.grid = "other";
    recs.push_back(oa);
    recs.push_back(ob);
  }
  const ClaimResult r = evaluate_claim(g.claims[0], recs, "g");
  EXPECT_DOUBLE_EQ(r.value, 8.0);
  EXPECT_NEAR(r.pooled_std, std::sqrt(0.5), 1e-12);  // four groups of two runs, each sd sqrt(0.5)
  EXPECT_EQ(r.verdict, Verdict::Reproduced);
  write(dir / "bad.yaml", "name: g\ntiers: {full: {seeds: [0]}}\ncells: {a: {config: c.yaml}}\n"
                          "claims: [{text: t, terms: [[1, zz, miou, other.yaml]]}]\n");
  const auto msg = test::error_message([&] { load_grid_spec(dir / "bad.yaml"); });
  EXPECT_NE(msg.find("has no cell 'zz'"), std::string::npos) << msg;
}

TEST(ResultsReport, GeneratedBlockIsReplacedOrAppended) {
  const auto dir = test::temp_dir();
  const auto f = dir / "results.md";
  write(f, "# Results\n\nprose\n");
  update_generated_block(f, "g full", "one\n");
  update_generated_block(f, "g quick", "q\n");
  update_generated_block(f, "g full", "two\n");
  const std::string doc = read_text_file(f);
  EXPECT_EQ(doc, "# Results\n\nprose\n\n<!-- BEGIN GENERATED: g full -->\ntwo\n<!-- END GENERATED: g full -->\n\n"
                 "<!-- BEGIN GENERATED: g quick -->\nq\n<!-- END GENERATED: g quick -->\n");
}

TEST(Parallax, MatchesAWorkedPinholeCase) {
  // The experiment preset's SIDE_LEFT camera: 160 px wide, 50.4° field of view, at (1.1, 0.3, 2.1), looking
  // along +y. The voxel (0, r, 1) is at (d + 0, s r, s) in the oldest frame for the sweep s; the camera sees it at
  // u = cx − f (x − 1.1) / (y − 0.3), v = cy + f (2.1 − z) / (y − 0.3).
  ExperimentConfig cfg = load_experiment_config(fs::path(CVTOCC_SOURCE_DIR) / "configs/tiny/cvtocc.yaml");
  cfg.data.temporal.test_offsets = {30, 0};  // 3 s back at 10 Hz
  const double r = 20, v = 1.0, d = v * 3.0;
  const auto rows = parallax_budget(cfg, "experiment", {r}, {v});
  ASSERT_EQ(rows.size(), 1u);
  EXPECT_EQ(rows[0].camera, "SIDE_LEFT");
  EXPECT_DOUBLE_EQ(rows[0].span_s, 3.0);
  const double f = 80.0 / std::tan(25.2 * M_PI / 180.0);
  double len = 0, pu = 0, pv = 0;
  for (int i = 0; i <= 4000; ++i) {
    const double s = 0.8 + 0.4 * i / 4000.0, y = s * r - 0.3;
    const double u = -f * (d - 1.1) / y, w = f * (2.1 - s) / y;
    if (i > 0) len += std::hypot(u - pu, w - pv);
    pu = u;
    pv = w;
  }
  EXPECT_NEAR(rows[0].pixels, len, 1e-3 * len);
  EXPECT_NEAR(rows[0].feature_cells, rows[0].pixels / 8.0, 1e-12);  // ResNet out_indices (1, 2, 3): stride 8
  EXPECT_NEAR(rows[0].voxels_swept, 0.4 * r / 1.6, 1e-12);
  // A longer span sweeps more cells.
  cfg.data.temporal.test_offsets = {6, 0};
  EXPECT_LT(parallax_budget(cfg, "experiment", {r}, {v})[0].feature_cells, rows[0].feature_cells);
}

