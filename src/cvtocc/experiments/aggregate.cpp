#include "cvtocc/experiments/aggregate.h"

#include <tuple>

#include <cmath>
#include <limits>
#include <set>

namespace cvtocc::experiments {

namespace {
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
}

Stats stats_of(const std::vector<double>& values) {
  Stats s;
  double sum = 0;
  for (double v : values) {
    if (std::isnan(v)) continue;
    s.values.push_back(v);
    sum += v;
  }
  s.n = static_cast<int>(s.values.size());
  s.mean = s.n > 0 ? sum / s.n : kNaN;
  if (s.n >= 2) {
    double ss = 0;
    for (double v : s.values) ss += (v - s.mean) * (v - s.mean);
    s.std = std::sqrt(ss / (s.n - 1));
  } else {
    s.std = kNaN;
  }
  return s;
}

Stats cell_stats(const std::vector<RunRecord>& records, const std::string& cell, const std::string& metric) {
  std::vector<double> values;
  std::vector<uint64_t> seeds;
  for (const auto& r : records) {
    if (r.cell != cell) continue;
    const auto it = r.metrics.find(metric);
    const double v = it == r.metrics.end() ? kNaN : it->second;
    if (std::isnan(v)) continue;
    values.push_back(v);
    seeds.push_back(r.seed);
  }
  Stats s = stats_of(values);
  s.seeds = seeds;
  return s;
}

double pooled_std(const std::vector<Stats>& groups) {
  double num = 0, den = 0;
  for (const auto& g : groups) {
    if (g.n < 2) return kNaN;
    num += (g.n - 1) * g.std * g.std;
    den += g.n - 1;
  }
  return den > 0 ? std::sqrt(num / den) : kNaN;
}

const char* verdict_name(Verdict v) {
  switch (v) {
    case Verdict::Reproduced: return "reproduced";
    case Verdict::NotSignificant: return "not significant";
    case Verdict::Reversed: return "reversed";
    case Verdict::Undetermined: return "undetermined";
  }
  return "?";
}

ClaimResult evaluate_claim(const ClaimSpec& claim, const std::vector<RunRecord>& records, const std::string& own_grid) {
  ClaimResult out;
  std::set<std::tuple<std::string, std::string, std::string>> seen;
  std::vector<Stats> groups;
  out.value = 0;
  out.min_runs = std::numeric_limits<int>::max();
  for (const auto& t : claim.terms) {
    const std::string grid = t.grid.empty() ? own_grid : t.grid;
    std::vector<RunRecord> of_grid;
    for (const auto& r : records) {
      if (grid.empty() || r.grid == grid) of_grid.push_back(r);
    }
    const Stats s = cell_stats(of_grid, t.cell, t.metric);
    out.value += t.coef * s.mean;  // NaN propagates when a cell has no run
    out.min_runs = std::min(out.min_runs, s.n);
    if (seen.insert({grid, t.cell, t.metric}).second) groups.push_back(s);
  }
  out.pooled_std = pooled_std(groups);
  if (std::isnan(out.value) || std::isnan(out.pooled_std)) {
    out.verdict = Verdict::Undetermined;
  } else if (out.value > 2 * out.pooled_std) {
    out.verdict = Verdict::Reproduced;
  } else if (out.value < -2 * out.pooled_std) {
    out.verdict = Verdict::Reversed;
  } else {
    out.verdict = Verdict::NotSignificant;
  }
  return out;
}

}  // namespace cvtocc::experiments
