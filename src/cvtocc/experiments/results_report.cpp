#include "cvtocc/experiments/results_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <set>
#include <sstream>

#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/eval/ray_iou.h"
#include "cvtocc/experiments/aggregate.h"
#include "cvtocc/viz/charts.h"
#include "cvtocc/viz/renders.h"

namespace cvtocc::experiments {

namespace fs = std::filesystem;

namespace {

std::string num(double v, int digits = 2) {
  if (std::isnan(v)) return "–";
  char buf[32];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

std::string mean_std(const Stats& s) {
  if (s.n == 0) return "–";
  if (s.n == 1) return num(s.mean);
  return num(s.mean) + " ± " + num(s.std);
}

std::string paper_value(const TableSpec& t, const std::string& cell, const std::string& metric) {
  const auto c = t.paper.find(cell);
  if (c == t.paper.end()) return "";
  const auto m = c->second.find(metric);
  return m == c->second.end() ? "" : num(m->second);
}

bool has_paper(const TableSpec& t) { return !t.paper.empty(); }

// `text` broken at spaces into lines of at most `width` bytes (a longer word stands alone), every line after the
// first indented by `indent` (a Markdown list item's continuation), each ending in a newline.
std::string wrap_text(const std::string& text, size_t width, const std::string& indent) {
  std::string out, line;
  std::istringstream words(text);
  std::string w;
  while (words >> w) {
    if (!line.empty() && line.size() + 1 + w.size() > width) {
      out += line + "\n";
      line = indent;
    }
    line += (line.empty() || line == indent ? "" : " ") + w;
  }
  return out + line + "\n";
}

struct Column {
  std::string header, metric;
};

// Whether some record of `cells` has `metric` (RayIoU columns appear only where some run measured it).
bool any_has(const std::vector<RunRecord>& recs, const std::vector<std::string>& cells, const std::string& metric) {
  for (const auto& c : cells) {
    if (cell_stats(recs, c, metric).n > 0) return true;
  }
  return false;
}

std::vector<Column> split_columns(bool ray_iou) {
  std::vector<Column> cols = {{"mIoU", "miou"},          {"Non-Free", "occupied_iou"}, {"Free", "free_iou"},
                              {"[0, 20] m", "near_miou"}, {"[20, 40] m", "far_miou"},   {"Fast", "fast_miou"},
                              {"Slow", "slow_miou"}};
  if (ray_iou) {  // the default thresholds' columns (1, 2, 4 m)
    cols.push_back({"RayIoU", "rayiou"});
    for (double t : RayIouConfig{}.thresholds) cols.push_back({"RayIoU" + ray_iou_key(t).substr(6), ray_iou_key(t)});
  }
  return cols;
}

// The header and one row per cell of a table of metric columns: the runs of `runs_metric` and the mean ± std
// of each column; returns each cell's chart series over the columns `charted` keeps.
std::vector<ChartSeries> metric_rows(std::ostringstream& md, const GridSpec& g, const std::vector<RunRecord>& recs,
                                     const std::vector<std::string>& cells, const std::vector<Column>& cols,
                                     const std::string& runs_metric,
                                     const std::function<bool(const Column&)>& charted) {
  md << "| Method | runs |";
  for (const auto& c : cols) md << " " << c.header << " |";
  md << "\n|---|---|";
  for (size_t i = 0; i < cols.size(); ++i) md << "---|";
  md << "\n";
  std::vector<ChartSeries> series;
  for (const auto& c : cells) {
    md << "| " << g.cell(c).label << " | " << cell_stats(recs, c, runs_metric).n << " |";
    ChartSeries s{g.cell(c).label, {}, {}, {}};
    for (const auto& col : cols) {
      const Stats st = cell_stats(recs, c, col.metric);
      md << " " << mean_std(st) << " |";
      if (charted(col)) {
        s.value.push_back(st.mean);
        s.error.push_back(st.std);
      }
    }
    md << "\n";
    series.push_back(s);
  }
  return series;
}

std::string per_seed_line(const GridSpec& g, const std::vector<RunRecord>& recs, const std::vector<std::string>& cells,
                          const std::string& metric) {
  std::ostringstream o;
  o << "Per seed (" << metric << "): ";
  bool first = true;
  for (const auto& c : cells) {
    const Stats s = cell_stats(recs, c, metric);
    if (s.n == 0) continue;
    o << (first ? "" : "; ") << g.cell(c).label << " ";
    for (size_t i = 0; i < s.values.size(); ++i) {
      o << (i ? ", " : "") << num(s.values[i]) << " (seed " << s.seeds[i] << ")";
    }
    first = false;
  }
  return first ? "" : o.str() + ".\n\n";
}

void write_chart(const ReportOptions& opts, const std::string& name, const cv::Mat& img, std::ostringstream& md,
                 const std::string& alt) {
  if (opts.charts_dir.empty()) return;
  fs::create_directories(opts.charts_dir);
  write_png(opts.charts_dir / name, img);
  md << "![" << alt << "](" << opts.charts_link_prefix << name << ")\n\n";
}

// "interval_s" -> "interval (s)", "cvt_supervision" -> "cvt supervision".
std::string attr_header(std::string a) {
  if (a.size() > 2 && a.compare(a.size() - 2, 2, "_s") == 0) a = a.substr(0, a.size() - 2) + " (s)";
  for (auto& ch : a) ch = ch == '_' ? ' ' : ch;
  return a;
}

double numeric_attr(const CellSpec& c, const std::string& key, const std::string& origin) {
  const auto it = c.attrs.find(key);
  if (it == c.attrs.end()) throw input_error(origin, ": cell '", c.name, "' has no attr '", key, "' for the curve");
  try {
    return std::stod(it->second);
  } catch (const std::exception&) {
    throw input_error(origin, ": cell '", c.name, "' attr '", key, "' is not a number ('", it->second, "')");
  }
}

}  // namespace

std::string results_markdown(const GridSpec& g, const std::vector<RunRecord>& all, const ReportOptions& opts) {
  std::vector<RunRecord> recs;
  for (const auto& r : all) {
    if (r.grid == g.name && r.tier == opts.tier) recs.push_back(r);
  }
  std::vector<std::string> headline;
  for (const auto& r : recs) {
    if (!r.headline_classes.empty()) {
      headline = r.headline_classes;
      break;
    }
  }
  std::ostringstream md;
  const std::string stem = g.name + "_" + opts.tier + "_";
  for (const auto& t : g.tables) {
    md << "### " << t.title << "\n\n";
    const bool rays = any_has(recs, t.cells, "rayiou");
    if (t.kind == TableKind::Classes) {
      md << "| Method | runs | mIoU |" << (rays ? " RayIoU |" : "");
      for (const auto& c : headline) md << " " << c << " |";
      md << "\n|---|---|---|" << (rays ? "---|" : "");
      for (size_t i = 0; i < headline.size(); ++i) md << "---|";
      md << "\n";
      for (const auto& c : t.cells) {
        const Stats m = cell_stats(recs, c, "miou");
        md << "| " << g.cell(c).label << " | " << m.n << " | " << mean_std(m) << " |";
        if (rays) md << " " << mean_std(cell_stats(recs, c, "rayiou")) << " |";
        for (const auto& h : headline) md << " " << mean_std(cell_stats(recs, c, "class:" + h)) << " |";
        md << "\n";
      }
      if (has_paper(t)) {
        for (const auto& c : t.cells) {
          if (!t.paper.count(c)) continue;
          md << "| *" << g.cell(c).label << ", paper (Occ3D-Waymo)* | – | " << paper_value(t, c, "miou") << " |"
             << (rays ? " |" : "");
          for (const auto& h : headline) md << " " << paper_value(t, c, "class:" + h) << " |";
          md << "\n";
        }
      }
      md << "\n" << per_seed_line(g, recs, t.cells, "miou");
      ChartSeries s{"mIoU, mean and standard deviation over seeds", {}, {}, {}};
      std::vector<std::string> groups;
      for (const auto& c : t.cells) {
        const Stats m = cell_stats(recs, c, "miou");
        groups.push_back(g.cell(c).label);
        s.value.push_back(m.mean);
        s.error.push_back(m.std);
      }
      write_chart(opts, stem + t.name + ".png", render_bar_chart(t.title, "mIoU (%)", groups, {s}, 760, 380), md, t.title);
    } else if (t.kind == TableKind::Summary) {
      md << "| Method |";
      for (const auto& c : t.columns) md << " " << attr_header(c) << " |";
      md << " runs | mIoU |" << (has_paper(t) ? " paper mIoU (Occ3D-Waymo) |" : "") << "\n|---|";
      for (size_t i = 0; i < t.columns.size(); ++i) md << "---|";
      md << "---|---|" << (has_paper(t) ? "---|" : "") << "\n";
      ChartSeries s{"mIoU, mean and standard deviation over seeds", {}, {}, {}};
      std::vector<std::string> groups;
      for (const auto& c : t.cells) {
        const CellSpec& cell = g.cell(c);
        const Stats m = cell_stats(recs, c, "miou");
        md << "| " << cell.label << " |";
        for (const auto& col : t.columns) {
          const auto it = cell.attrs.find(col);
          md << " " << (it == cell.attrs.end() ? "" : it->second) << " |";
        }
        md << " " << m.n << " | " << mean_std(m) << " |";
        if (has_paper(t)) md << " " << paper_value(t, c, "miou") << " |";
        md << "\n";
        groups.push_back(cell.label);
        s.value.push_back(m.mean);
        s.error.push_back(m.std);
      }
      md << "\n" << per_seed_line(g, recs, t.cells, "miou");
      write_chart(opts, stem + t.name + ".png", render_bar_chart(t.title, "mIoU (%)", groups, {s}, 760, 380), md, t.title);
    } else if (t.kind == TableKind::Splits) {
      const auto cols = split_columns(rays);
      const auto series = metric_rows(md, g, recs, t.cells, cols, "miou", [](const Column&) { return true; });
      for (const auto& c : t.cells) {
        if (!t.paper.count(c)) continue;
        md << "| *" << g.cell(c).label << ", paper (Occ3D-Waymo)* | – |";
        for (const auto& col : cols) md << " " << paper_value(t, c, col.metric) << " |";
        md << "\n";
      }
      md << "\n";
      std::vector<std::string> groups;
      for (const auto& col : cols) groups.push_back(col.header);
      write_chart(opts, stem + t.name + ".png", render_bar_chart(t.title, "IoU (%)", groups, series, 900, 400), md,
                  t.title);
    } else if (t.kind == TableKind::Volume) {
      // The binary error rates, then the volume of every headline class that some cell predicts at all.
      std::vector<Column> cols = {{"occupied volume (% of true)", "occupied_volume"},
                                  {"free called occupied (%)", "free_as_occupied"},
                                  {"occupied called free (%)", "occupied_as_free"}};
      for (const auto& h : headline) {
        bool predicted = false;
        for (const auto& c : t.cells) {
          const Stats st = cell_stats(recs, c, "volume:" + h);
          predicted = predicted || (st.n > 0 && st.mean > 0);
        }
        if (predicted) cols.push_back({h + " volume (%)", "volume:" + h});
      }
      const auto is_volume = [](const Column& c) {
        return c.metric == "occupied_volume" || c.metric.rfind("volume:", 0) == 0;
      };
      const auto series = metric_rows(md, g, recs, t.cells, cols, "occupied_volume", is_volume);
      md << "\n" << per_seed_line(g, recs, t.cells, "occupied_volume");
      std::vector<std::string> groups;
      for (const auto& col : cols) {
        if (is_volume(col)) groups.push_back(col.metric == "occupied_volume" ? "occupied" : col.metric.substr(7));
      }
      write_chart(opts, stem + t.name + ".png",
                  render_bar_chart(t.title, "predicted / true voxels (%)", groups, series, 900, 400), md, t.title);
    } else if (t.kind == TableKind::Reliance) {
      // Each metric with the protocol's history, under each ablation, and the drop run by run (mean ± sd of the
      // paired differences over seeds): how much of the score the history's content and motion carry.
      std::vector<Column> cols = {{"mIoU", "miou"},
                                  {"mIoU, copies", "history:copies:miou"},
                                  {"mIoU, shuffled", "history:shuffled:miou"},
                                  {"mIoU, none", "history:none:miou"},
                                  {"mIoU − copies", "reliance:copies:miou"},
                                  {"mIoU − shuffled", "reliance:shuffled:miou"},
                                  {"mIoU − none", "reliance:none:miou"},
                                  {"Non-Free − copies", "reliance:copies:occupied_iou"},
                                  {"Non-Free − shuffled", "reliance:shuffled:occupied_iou"}};
      if (rays) {
        cols.push_back({"RayIoU − copies", "reliance:copies:rayiou"});
        cols.push_back({"RayIoU − shuffled", "reliance:shuffled:rayiou"});
      }
      const auto is_drop = [](const Column& c) {
        return c.metric == "reliance:copies:miou" || c.metric == "reliance:shuffled:miou" ||
               c.metric == "reliance:none:miou";
      };
      const auto series = metric_rows(md, g, recs, t.cells, cols, "miou", is_drop);
      md << "\n" << per_seed_line(g, recs, t.cells, "reliance:copies:miou")
         << per_seed_line(g, recs, t.cells, "reliance:shuffled:miou");
      std::vector<ChartSeries> by_ablation;
      const std::vector<std::string> names = {"copies", "shuffled", "none"};
      for (size_t k = 0; k < names.size(); ++k) {
        ChartSeries a{"mIoU(frames) − mIoU(" + names[k] + ")", {}, {}, {}};
        for (const auto& cs : series) {
          a.value.push_back(cs.value[k]);
          a.error.push_back(cs.error[k]);
        }
        by_ablation.push_back(a);
      }
      std::vector<std::string> groups;
      for (const auto& c : t.cells) groups.push_back(g.cell(c).label);
      write_chart(opts, stem + t.name + ".png",
                  render_bar_chart(t.title, "mIoU drop (points)", groups, by_ablation, 900, 400), md, t.title);
    } else if (t.kind == TableKind::LearningCurve) {
      // Each metric (the table's columns; default mIoU) at every step some run was evaluated at: its epoch
      // checkpoints (the tier's checkpoint_epochs) and its final weights.
      const std::vector<std::string> metrics = t.columns.empty() ? std::vector<std::string>{"miou"} : t.columns;
      std::set<int64_t> steps;
      for (const auto& r : recs) {
        if (std::find(t.cells.begin(), t.cells.end(), r.cell) == t.cells.end()) continue;
        for (const auto& [k, v] : r.metrics) {
          if (k.rfind("step:", 0) == 0 && k.size() > metrics[0].size() &&
              k.compare(k.size() - metrics[0].size() - 1, std::string::npos, ":" + metrics[0]) == 0) {
            steps.insert(std::stoll(k.substr(5, k.find(':', 5) - 5)));
          }
        }
      }
      md << "| Method | metric | runs |";
      for (int64_t x : steps) md << " " << x << " steps |";
      md << "\n|---|---|---|";
      for (size_t i = 0; i < steps.size(); ++i) md << "---|";
      md << "\n";
      std::vector<ChartSeries> series;
      for (const auto& m : metrics) {
        for (const auto& c : t.cells) {
          md << "| " << g.cell(c).label << " | " << m << " | " << cell_stats(recs, c, m).n << " |";
          ChartSeries line{g.cell(c).label, {}, {}, {}};
          for (int64_t x : steps) {
            const Stats st = cell_stats(recs, c, "step:" + std::to_string(x) + ":" + m);
            md << " " << mean_std(st) << " |";
            if (m == metrics[0] && st.n > 0) {
              line.x.push_back(static_cast<double>(x));
              line.value.push_back(st.mean);
              line.error.push_back(st.std);
            }
          }
          md << "\n";
          if (m == metrics[0]) series.push_back(line);
        }
      }
      md << "\n";
      write_chart(opts, stem + t.name + ".png",
                  render_line_chart(t.title, "training steps", metrics[0] == "miou" ? "mIoU (%)" : metrics[0], series,
                                    760, 400),
                  md, t.title);
    } else {  // Curve
      std::set<double> xs_set;
      for (const auto& c : t.cells) xs_set.insert(numeric_attr(g.cell(c), t.x, g.file.string()));
      const std::vector<double> xs(xs_set.begin(), xs_set.end());
      md << "| " << t.x_label << " |";
      for (double x : xs) md << " " << num(x, 1) << " |";
      md << "\n|---|";
      for (size_t i = 0; i < xs.size(); ++i) md << "---|";
      md << "\n";
      std::vector<ChartSeries> series;
      for (const auto& [label, cells] : t.series) {
        ChartSeries s{label, {}, {}, {}};
        std::map<double, std::string> by_x;
        for (const auto& c : cells) {
          const double x = numeric_attr(g.cell(c), t.x, g.file.string());
          const Stats m = cell_stats(recs, c, "miou");
          by_x[x] = mean_std(m);
          s.x.push_back(x);
          s.value.push_back(m.mean);
          s.error.push_back(m.std);
        }
        md << "| " << label << " |";
        for (double x : xs) md << " " << (by_x.count(x) ? by_x[x] : "") << " |";
        md << "\n";
        series.push_back(s);
      }
      md << "\n" << per_seed_line(g, recs, t.cells, "miou");
      write_chart(opts, stem + t.name + ".png",
                  render_line_chart(t.title, t.x_label, "mIoU (%)", series, 760, 400), md, t.title);
    }
    if (!t.note.empty()) md << t.note << "\n\n";
  }

  if (!g.claims.empty()) {
    md << "### The paper's claims\n\n";
    md << "A claim is a signed sum of cell means (percentage points); it reproduces when it exceeds twice the "
          "pooled standard deviation σ_p of its cells' seeds, is reversed below −2 σ_p, and is otherwise not "
          "significant; with one run per cell there is no σ_p and no verdict.\n\n";
    md << "| claim | table | value | 2 σ_p | fewest runs | verdict |\n|---|---|---|---|---|---|\n";
    for (const auto& c : g.claims) {
      std::vector<RunRecord> of_tier;  // this grid's and any other grid's a term names (the caller's records)
      for (const auto& x : all) {
        if (x.tier == opts.tier) of_tier.push_back(x);
      }
      const ClaimResult r = evaluate_claim(c, of_tier, g.name);
      md << "| " << c.text << " | " << c.table << " | " << num(r.value) << " | " << num(2 * r.pooled_std) << " | "
         << r.min_runs << " | **" << verdict_name(r.verdict) << "** |\n";
    }
    md << "\n";
  }

  // Provenance.
  std::set<std::string> commits, machines;
  double train_s = 0, eval_s = 0, peak = 0, sps = 0;
  for (const auto& r : recs) {
    commits.insert(r.commit.empty() ? "?" : r.commit);
    const auto& m = r.machine;
    machines.insert(m.value("cpu", "?") + ", " + std::to_string(m.value("cores", 0)) + " cores, " +
                    m.value("memory", "?"));
    train_s += r.train.wall_seconds;
    eval_s += r.eval.wall_seconds;
    peak = std::max({peak, r.train.peak_rss_mib, r.eval.peak_rss_mib});
    sps += r.train.log.value("seconds_per_step", 0.0);
  }
  md << "Runs: " << recs.size() << " records of tier `" << opts.tier << "`";
  if (!recs.empty()) {
    md << "; training " << num(train_s / 3600.0, 2) << " h and evaluation " << num(eval_s / 3600.0, 2)
       << " h of wall time in all (" << num(sps / recs.size(), 3) << " s per training step on average); peak memory "
       << num(peak, 0) << " MiB. Commits:";
    for (const auto& c : commits) md << " `" << c << "`";
    md << ". Machines:";
    for (const auto& m : machines) md << " " << m << ";";
  }
  md << "\n";
  return md.str();
}

std::string results_summary_markdown(const GridSpec& g, const std::vector<RunRecord>& all,
                                     const ReportOptions& opts) {
  std::vector<RunRecord> recs, of_tier;  // the grid's own records; every grid's of the tier (claims across worlds)
  for (const auto& r : all) {
    if (r.tier != opts.tier) continue;
    of_tier.push_back(r);
    if (r.grid == g.name) recs.push_back(r);
  }
  std::ostringstream md;
  const auto methods = std::find_if(g.tables.begin(), g.tables.end(), [](const TableSpec& t) {
    return t.kind == TableKind::Classes || t.kind == TableKind::Summary;
  });
  if (methods != g.tables.end()) {
    const bool paper = has_paper(*methods);
    md << "| method (" << methods->title << ") | runs | mIoU, mean ± sd |"
       << (paper ? " paper mIoU (Occ3D-Waymo) |" : "") << "\n|---|---|---|" << (paper ? "---|" : "") << "\n";
    for (const auto& c : methods->cells) {
      const Stats m = cell_stats(recs, c, "miou");
      md << "| " << g.cell(c).label << " | " << m.n << " | " << mean_std(m) << " |";
      if (paper) md << " " << paper_value(*methods, c, "miou") << " |";
      md << "\n";
    }
    md << "\n";
  }
  if (!g.claims.empty()) {
    // Verdicts in the order a reader wants them: what reproduces, what is reversed, what cannot be told.
    const std::vector<Verdict> order = {Verdict::Reproduced, Verdict::Reversed, Verdict::NotSignificant,
                                        Verdict::Undetermined};
    std::map<Verdict, std::vector<std::string>> by_verdict;
    for (const auto& c : g.claims) {
      const ClaimResult r = evaluate_claim(c, of_tier, g.name);
      std::string item = c.text;
      if (r.verdict != Verdict::Undetermined) {
        item += " (" + std::string(r.value >= 0 ? "+" : "") + num(r.value) + " against " + num(2 * r.pooled_std) + ")";
      } else if (!std::isnan(r.value)) {
        item += " (" + std::string(r.value >= 0 ? "+" : "") + num(r.value) + ", " + std::to_string(r.min_runs) +
                " run" + (r.min_runs == 1 ? "" : "s") + " in a cell)";
      }
      by_verdict[r.verdict].push_back(item);
    }
    md << "**" << g.claims.size() << " claim" << (g.claims.size() == 1 ? "" : "s")
       << "** (value against 2 σ_p, percentage points):\n\n";
    for (const Verdict v : order) {
      const auto it = by_verdict.find(v);
      if (it == by_verdict.end()) continue;
      std::string line = "- " + std::to_string(it->second.size()) + " " + verdict_name(v) +
                         (v == Verdict::Undetermined ? " (too few runs)" : "") + ": ";
      for (size_t i = 0; i < it->second.size(); ++i) line += (i ? "; " : "") + it->second[i];
      md << wrap_text(line + ".", 116, "  ");
    }
  }
  md << "\n*Generated by `cvtocc experiment report` from the " << recs.size() << " run records of grid `" << g.name
     << "`, tier `" << opts.tier << "`.*\n";
  return md.str();
}

void update_generated_block(const fs::path& file, const std::string& key, const std::string& text) {
  const std::string begin = "<!-- BEGIN GENERATED: " + key + " -->", end = "<!-- END GENERATED: " + key + " -->";
  std::string doc = fs::exists(file) ? read_text_file(file) : std::string();
  const std::string block = begin + "\n" + text + end;
  const auto b = doc.find(begin);
  if (b == std::string::npos) {
    if (!doc.empty() && doc.back() != '\n') doc += "\n";
    doc += "\n" + block + "\n";
  } else {
    const auto e = doc.find(end, b);
    if (e == std::string::npos) throw input_error(file.string(), ": '", begin, "' has no matching '", end, "'");
    doc.replace(b, e + end.size() - b, block);
  }
  write_text_atomically(file, doc);
}

}  // namespace cvtocc::experiments
