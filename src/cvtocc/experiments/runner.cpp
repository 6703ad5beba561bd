#include "cvtocc/experiments/runner.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "cvtocc/config/experiment_config.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/core/subprocess.h"
#include "cvtocc/core/folder_lock.h"
#include "cvtocc/core/stop_request.h"
#include "cvtocc/data/manifest.h"
#include "cvtocc/data/safetensors.h"
#include "cvtocc/experiments/run_record.h"

namespace cvtocc::experiments {

namespace fs = std::filesystem;

std::string fingerprint_of(const std::string& text) {
  uint64_t h = 1469598103934665603ULL;
  for (unsigned char c : text) {
    h ^= c;
    h *= 1099511628211ULL;
  }
  char buf[17];
  std::snprintf(buf, sizeof(buf), "%016llx", static_cast<unsigned long long>(h));
  return buf;
}

fs::path world_dir(const GridSpec& grid, const RunnerOptions& opts) {
  return opts.data_dir / grid.tier(opts.tier).dataset.key();
}

fs::path records_dir(const GridSpec& grid, const RunnerOptions& opts) {
  if (!opts.records_dir.empty()) return opts.records_dir;
  const fs::path dir = grid.file.has_parent_path() ? grid.file.parent_path() : fs::path(".");
  return dir / "records" / grid.name;
}

std::vector<RunRecord> records_for_report(const GridSpec& grid, const RunnerOptions& opts) {
  auto records = read_run_records(records_dir(grid, opts) / opts.tier);
  // A claim across worlds reads the other grid's records of the same tier from that grid's own folder.
  std::set<std::string> others;
  for (const auto& c : grid.claims) {
    for (const auto& t : c.terms) {
      if (t.grid_file.empty() || !others.insert(t.grid_file.string()).second) continue;
      const auto more = read_run_records(records_dir(load_grid_spec(t.grid_file), RunnerOptions{}) / opts.tier);
      records.insert(records.end(), more.begin(), more.end());
    }
  }
  return records;
}

namespace {

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof(buf), "%Y-%m-%dT%H:%M:%SZ", std::gmtime(&t));
  return buf;
}

std::string seed_dir(uint64_t seed) { return "seed_" + std::to_string(seed); }

// Steps, the training compute time (Σ step_seconds of the kept log lines, so a resumed run counts each step
// once) and the peak memory the trainer logged.
nlohmann::json training_stats(const fs::path& log) {
  std::istringstream in(read_text_file(log));
  int64_t steps = 0, skipped = 0;
  double seconds = 0, peak = 0, last_loss = 0;
  for (std::string line; std::getline(in, line);) {
    if (line.empty()) continue;
    try {
      const auto j = nlohmann::json::parse(line);
      steps = std::max<int64_t>(steps, j.at("step").get<int64_t>());
      seconds += j.value("step_seconds", 0.0);
      peak = std::max(peak, j.value("peak_rss_mib", 0.0));
      skipped += j.value("skipped", false) ? 1 : 0;
      last_loss = j.value("loss", last_loss);
    } catch (const nlohmann::json::exception&) {
      throw input_error(log.string(), ": a line is not a training log entry");
    }
  }
  return {{"steps", steps},
          {"skipped_steps", skipped},
          {"step_seconds_total", seconds},
          {"seconds_per_step", steps > 0 ? seconds / steps : 0.0},
          {"peak_rss_mib", peak},
          {"last_loss", last_loss}};
}

void say(const RunnerOptions& opts, const std::string& line) {
  if (opts.log) {
    opts.log(line);
  } else {
    std::cout << line << std::endl;
  }
}

// An evaluation's report.json (an input Error naming the file if it is not JSON).
nlohmann::json read_eval_report(const fs::path& file) {
  try {
    return nlohmann::json::parse(read_text_file(file));
  } catch (const nlohmann::json::exception& e) {
    throw input_error(file.string(), ": not JSON (", e.what(), ")");
  }
}

// NaN metrics are written as null.
void null_nan_metrics(nlohmann::json& rec) {
  for (auto& [k, v] : rec["metrics"].items()) {
    if (v.is_number() && std::isnan(v.get<double>())) v = nullptr;
  }
}

std::vector<std::string> common_args(const RunnerOptions& opts, uint64_t seed) {
  return {opts.cvtocc.string(), "--threads", std::to_string(opts.threads), "--seed", std::to_string(seed),
          "--device", opts.device, "--log-level", "warn"};
}

std::string run_fingerprint(const std::string& canonical, uint64_t seed, const std::string& world_key) {
  return fingerprint_of(canonical + "\nrun.seed: " + std::to_string(seed) + "\nrun.world: " + world_key + "\n");
}

// The canonical text of a documented config as the runner writes it: each line less its "  # doc" comment.
std::string without_docs(const std::string& documented) {
  std::istringstream in(documented);
  std::string out;
  for (std::string line; std::getline(in, line);) {
    const auto hash = line.find("  # ");
    out += (hash == std::string::npos ? line : line.substr(0, hash)) + "\n";
  }
  return out;
}

// A record or run folder whose fingerprint differs may still be of the same run: one made before the config
// gained a key. It is when its stored documented config is exactly what its fingerprint was computed from
// (with this run's seed and world), and that config, read by this code (a key it lacks takes its default,
// which by the rule for new options keeps the old behaviour), gives the cell's canonical config.
bool same_run_under_current_schema(const std::string& documented, const std::string& stored_fingerprint,
                                   const std::string& canonical, uint64_t seed, const std::string& world_key,
                                   const std::string& origin) {
  if (run_fingerprint(without_docs(documented), seed, world_key) != stored_fingerprint) return false;
  try {
    return experiment_config_yaml(parse_experiment_config(documented, origin), false) == canonical;
  } catch (const std::exception&) {
    return false;  // a key this code no longer has, or a value it refuses: another config
  }
}

}  // namespace

std::vector<PlannedRun> plan_runs(const GridSpec& grid, const RunnerOptions& opts) {
  const TierSpec& tier = grid.tier(opts.tier);
  std::vector<std::string> cells = grid.cells_of(opts.tables);
  if (!opts.cells.empty()) {
    std::vector<std::string> kept;
    for (const auto& c : opts.cells) {
      grid.cell(c);  // unknown cells are errors
      for (const auto& have : cells) {
        if (have == c) kept.push_back(c);
      }
    }
    cells = kept;
  }
  const fs::path records = records_dir(grid, opts);
  // Seed-major order: every cell's first seed before any cell's second, so that a grid stopped part-way has
  // whole seeds of every method.
  std::vector<std::pair<std::string, std::string>> resolved;  // (cell, canonical config without docs)
  std::vector<std::string> documented;                        // the same configs with their documentation
  for (const auto& name : cells) {
    const CellSpec& cell = grid.cell(name);
    std::vector<std::string> overrides = tier.set;
    overrides.insert(overrides.end(), cell.set.begin(), cell.set.end());
    const ExperimentConfig cfg = load_experiment_config(cell.config, overrides);
    resolved.emplace_back(name, experiment_config_yaml(cfg, false));
    documented.push_back(experiment_config_yaml(cfg, true));
  }
  std::vector<PlannedRun> out;
  for (uint64_t seed : tier.seeds) {
    for (size_t i = 0; i < resolved.size(); ++i) {
      const std::string& name = resolved[i].first;
      const std::string& canonical = resolved[i].second;
      PlannedRun r;
      r.cell = name;
      r.seed = seed;
      r.fingerprint = run_fingerprint(canonical, seed, tier.dataset.key());
      r.config_yaml = documented[i];
      r.run_dir = opts.runs_dir / grid.name / tier.name / name / seed_dir(seed);
      r.record = records / tier.name / name / (seed_dir(seed) + ".json");
      if (fs::exists(r.record)) {
        const RunRecord rec = read_run_record(r.record);
        const bool same = rec.fingerprint == r.fingerprint ||
                          (rec.seed == seed && !rec.config_yaml.empty() &&
                           same_run_under_current_schema(rec.config_yaml, rec.fingerprint, canonical, seed,
                                                         tier.dataset.key(), r.record.string()));
        r.state = same ? PlannedRun::State::Done : PlannedRun::State::Changed;
        if (same) r.existing_fingerprint = rec.fingerprint;
      } else if (fs::exists(r.run_dir / "fingerprint") &&
                 fs::exists(r.run_dir / "train" / "checkpoints" / "latest.safetensors")) {
        const std::string found = read_text_file(r.run_dir / "fingerprint");
        if (found == r.fingerprint ||
            (fs::exists(r.run_dir / "config.yaml") &&
             same_run_under_current_schema(read_text_file(r.run_dir / "config.yaml"), found, canonical, seed,
                                           tier.dataset.key(), (r.run_dir / "config.yaml").string()))) {
          r.state = PlannedRun::State::Resumable;
          r.existing_fingerprint = found;
        }
      }
      out.push_back(std::move(r));
    }
  }
  return out;
}

namespace {
// Whether run_dir is the folder of the run with this fingerprint (its "fingerprint" file says so).
bool folder_has_fingerprint(const fs::path& run_dir, const std::string& fingerprint) {
  return fs::exists(run_dir / "fingerprint") && read_text_file(run_dir / "fingerprint") == fingerprint;
}

// "epoch_NNN": the stem of the trainer's checkpoint of an epoch (checkpoints/epoch_NNN.safetensors).
std::string epoch_checkpoint_stem(int64_t epoch) {
  char name[32];
  std::snprintf(name, sizeof(name), "epoch_%03lld", static_cast<long long>(epoch));
  return name;
}

// The commits of cvtocc that trained a run folder so far: its recorded sessions' and the one that wrote its latest
// checkpoint (and its final weights, once written), so that a session the runner could not record (the runner
// killed outright, its child checkpointing on the way out) still counts. "" stands for a session or file from
// before sessions and checkpoints named their commit (2026-12-24).
std::set<std::string> training_commits(const fs::path& run_dir) {
  std::set<std::string> commits;
  const fs::path sessions = run_dir / "train.sessions.json";
  if (fs::exists(sessions)) {
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(read_text_file(sessions));
    } catch (const nlohmann::json::exception& e) {
      throw input_error(sessions.string(), ": not valid JSON (", e.what(), ")");
    }
    if (!j.is_array()) throw input_error(sessions.string(), ": expected a JSON array of sessions");
    for (const auto& s : j) commits.insert(s.is_object() ? s.value("commit", std::string()) : std::string());
  }
  for (const fs::path& f : {run_dir / "train" / "checkpoints" / "latest.safetensors", run_dir / "train" / "model.safetensors"}) {
    if (!fs::exists(f)) continue;
    const auto meta = load_safetensors_metadata(f);
    const auto it = meta.find("cvtocc_commit");
    commits.insert(it == meta.end() ? std::string() : it->second);
  }
  return commits;
}

// Deletes a finished run's checkpoints that nothing reads any more: latest.safetensors (weights with the optimizer
// state, for resuming a training that is over) and the epoch checkpoints outside the tier's checkpoint_epochs (the
// learning curve's). The final weights and the curve's checkpoints stay. Returns the bytes freed.
uint64_t prune_finished_checkpoints(const fs::path& run_dir, const TierSpec& tier) {
  const fs::path dir = run_dir / "train" / "checkpoints";
  if (!fs::exists(run_dir / "train.done.json") || !fs::is_directory(dir)) return 0;
  std::set<std::string> kept;
  for (int64_t e : tier.checkpoint_epochs) kept.insert(epoch_checkpoint_stem(e) + ".safetensors");
  uint64_t freed = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    const std::string name = entry.path().filename().string();
    const bool epoch = name.rfind("epoch_", 0) == 0 && name.size() > 12 &&
                       name.compare(name.size() - 12, 12, ".safetensors") == 0;
    if (!entry.is_regular_file() || kept.count(name) || (name != "latest.safetensors" && !epoch)) continue;
    freed += entry.file_size();
    fs::remove(entry.path());
  }
  return freed;
}

// The evaluation of a run's final weights, as the runner runs it.
// A stop asked of the runner (passed on to its child by run_process) or a child that stopped on a signal: the grid
// stops here, writing no record for the run; the next `experiment run` resumes it from its checkpoint (a training)
// or runs it again (an evaluation).
void stop_if_asked(const ProcessResult& res, const std::string& what) {
  const int sig = stop_requested();
  if (sig == 0 && !res.stopped()) return;
  throw stopped_error(what, ": stopped by ", sig != 0 ? signal_name(sig) : std::string("a signal"),
                      "; `experiment run` with the same grid and tier continues where it stopped");
}

std::vector<std::string> eval_args(const RunnerOptions& opts, const PlannedRun& r, const CellSpec& cell,
                                   const fs::path& world, const fs::path& out) {
  std::vector<std::string> argv = common_args(opts, r.seed);
  argv.insert(argv.end(), {"eval", "--config", (r.run_dir / "config.yaml").string(), "--data", world.string(),
                           "--ckpt", (r.run_dir / "train" / "model.safetensors").string(), "--out", out.string(),
                           "--method", cell.label});
  return argv;
}
}  // namespace

namespace {
// Whether a run's config fuses a history (every method but the single-frame model).
bool is_temporal(const PlannedRun& r) {
  return parse_experiment_config(r.config_yaml, r.run_dir.string() + "/config.yaml").model.temporal();
}

// The scenes of the evaluation split of the world (`shuffled` takes a second one).
int64_t eval_scenes(const fs::path& world, const std::string& config_yaml, const std::string& origin) {
  const auto cfg = parse_experiment_config(config_yaml, origin);
  const Manifest m = load_manifest(world);
  int64_t n = 0;
  for (const auto& s : m.scenes) n += s.split == cfg.eval.split ? 1 : 0;
  return n;
}

// Evaluates a run's final weights under each history ablation of opts (RUN/eval_<ablation>/), for the record's
// history_ablations block: each ablation's metrics, wall time, peak memory and report.json's history entry, or
// why it was skipped. A failing evaluation is an input Error naming its log.
nlohmann::json history_ablations(const RunnerOptions& opts, const PlannedRun& r, const CellSpec& cell,
                                 const fs::path& world, const std::string& tag,
                                 nlohmann::json out = nlohmann::json::object()) {
  const int64_t scenes = eval_scenes(world, r.config_yaml, r.run_dir.string() + "/config.yaml");
  for (const auto& ablation : opts.ablations) {
    if (out.contains(ablation)) continue;  // a finished record keeps the ablations it has
    if (ablation == "shuffled" && scenes < 2) {
      out[ablation] = {{"skipped", "the evaluation split has " + std::to_string(scenes) + " scene"}};
      continue;
    }
    say(opts, tag + ": evaluating with history " + ablation);
    const fs::path dir = r.run_dir / ("eval_" + ablation), log = r.run_dir / ("eval_" + ablation + ".log");
    auto argv = eval_args(opts, r, cell, world, dir);
    argv.insert(argv.end(), {"--history", ablation});
    const auto ev = run_process(argv, log);
    stop_if_asked(ev, tag + ": evaluating with history " + ablation);
    if (!ev.ok()) throw input_error(log.string(), ": evaluating with history ", ablation, " failed (", ev.describe(), ")");
    const auto report = read_eval_report(dir / "report.json");
    nlohmann::json block = {{"metrics", metrics_from_report(report, (dir / "report.json").string())},
                            {"wall_seconds", ev.wall_seconds},
                            {"peak_rss_mib", ev.peak_rss_mib},
                            {"history", report.value("history", nlohmann::json())},
                            {"commit", build_info().commit}};  // a finished record's may be a later binary's
    null_nan_metrics(block);
    out[ablation] = block;
  }
  return out;
}

// Evaluates a run's epoch checkpoints of the tier's checkpoint_epochs (RUN/eval_epoch_<NNN>/), for the record's
// checkpoints block keyed by the steps each epoch ends at: its epoch, metrics, wall time and peak memory.
nlohmann::json checkpoint_evaluations(const RunnerOptions& opts, const TierSpec& tier, const PlannedRun& r,
                                      const CellSpec& cell, const fs::path& world, const std::string& tag) {
  const auto cfg = parse_experiment_config(r.config_yaml, r.run_dir.string() + "/config.yaml");
  // The step each epoch ended at, from the training log (the trainer's own budget: epoch length, split size,
  // samples per step and max_iters all counted).
  std::map<int64_t, int64_t> last_step;
  {
    const fs::path log = r.run_dir / "train" / "train.jsonl";
    std::istringstream in(read_text_file(log));
    for (std::string line; std::getline(in, line);) {
      if (line.empty()) continue;
      try {
        const auto j = nlohmann::json::parse(line);
        auto& s = last_step[j.at("epoch").get<int64_t>()];
        s = std::max(s, j.at("step").get<int64_t>());
      } catch (const nlohmann::json::exception& e) {
        throw input_error(log.string(), ": not a training log (", e.what(), ")");
      }
    }
  }
  nlohmann::json out = nlohmann::json::object();
  for (int64_t epoch : tier.checkpoint_epochs) {
    const std::string name = epoch_checkpoint_stem(epoch);
    const fs::path ckpt = r.run_dir / "train" / "checkpoints" / (std::string(name) + ".safetensors");
    if (!fs::exists(ckpt)) {
      throw input_error(ckpt.string(), ": no checkpoint of epoch ", epoch, " for the learning curve (the run trains ",
                        cfg.train.epochs, " epochs)");
    }
    say(opts, tag + ": evaluating the checkpoint of epoch " + std::to_string(epoch));
    const fs::path dir = r.run_dir / ("eval_" + std::string(name)), log = r.run_dir / ("eval_" + std::string(name) + ".log");
    auto argv = eval_args(opts, r, cell, world, dir);
    for (size_t i = 0; i + 1 < argv.size(); ++i) {
      if (argv[i] == "--ckpt") argv[i + 1] = ckpt.string();
    }
    const auto ev = run_process(argv, log);
    stop_if_asked(ev, tag + ": evaluating the checkpoint of epoch " + std::to_string(epoch));
    if (!ev.ok()) throw input_error(log.string(), ": evaluating ", ckpt.string(), " failed (", ev.describe(), ")");
    const auto report = read_eval_report(dir / "report.json");
    nlohmann::json block = {{"epoch", epoch},
                            {"checkpoint", ckpt.string()},
                            {"metrics", metrics_from_report(report, (dir / "report.json").string())},
                            {"wall_seconds", ev.wall_seconds},
                            {"peak_rss_mib", ev.peak_rss_mib},
                            {"commit", build_info().commit}};  // a finished record's may be a later binary's
    null_nan_metrics(block);
    if (!last_step.count(epoch)) {
      throw input_error((r.run_dir / "train" / "train.jsonl").string(), ": no step of epoch ", epoch);
    }
    out[std::to_string(last_step.at(epoch))] = block;
  }
  return out;
}

// Whether a finished record lacks one of opts' ablations that it could take.
bool lacks_ablations(const RunRecord& rec, const RunnerOptions& opts) {
  for (const auto& a : opts.ablations) {
    if (!rec.history_ablations || !rec.history_ablations->contains(a)) return true;
  }
  return false;
}
}  // namespace

RunnerSummary run_grid(const GridSpec& grid, const RunnerOptions& opts) {
  const TierSpec& tier = grid.tier(opts.tier);
  // One runner per tier: its run folders and its records have one writer, taken before the plan is read.
  std::optional<FolderLock> runs_lock, records_lock;
  if (!opts.dry_run) {
    const std::string holder = "experiment run " + grid.name + " --tier " + tier.name;
    const fs::path runs = opts.runs_dir / grid.name / tier.name, records = records_dir(grid, opts) / tier.name;
    runs_lock.emplace(runs, holder);
    if (FolderLock::lock_path(records) != FolderLock::lock_path(runs)) records_lock.emplace(records, holder);
  }
  const auto runs = plan_runs(grid, opts);
  RunnerSummary summary;
  summary.planned = static_cast<int>(runs.size());
  for (const auto& r : runs) {
    if (r.state == PlannedRun::State::Changed && !opts.rerun_changed) {
      throw input_error(r.record.string(), ": the record was made with another config, seed or world than the grid ",
                        "now gives (fingerprint ", read_run_record(r.record).fingerprint, ", now ", r.fingerprint,
                        "); pass --rerun-changed to replace it");
    }
  }
  // A run folder trained by another commit is not continued unasked: its record would name this commit alone.
  // (The runner's commit is its children's: it runs itself.)
  const std::string commit = build_info().commit;
  std::map<size_t, std::string> trained_elsewhere;  // run index -> the other commits, named
  for (size_t i = 0; i < runs.size(); ++i) {
    // What a sitting reuses of a folder: a training to resume, or a finished training's weights to evaluate.
    const PlannedRun& r = runs[i];
    const bool reused = r.state == PlannedRun::State::Resumable ||
                        (r.state == PlannedRun::State::Pending && fs::exists(r.run_dir / "train.done.json") &&
                         folder_has_fingerprint(r.run_dir, r.fingerprint));
    if (!reused) continue;
    std::set<std::string> others;
    try {
      others = training_commits(runs[i].run_dir);
    } catch (const Error& e) {
      if (!opts.dry_run) throw;
      trained_elsewhere[i] = std::string("an unreadable session or checkpoint (") + e.what() + ")";
      continue;
    }
    others.erase(commit);
    std::string names;
    for (const auto& c : others) {
      names += (names.empty() ? "" : ", ") + (c.empty() ? std::string("a cvtocc that did not record its commit") : c);
    }
    if (!names.empty()) trained_elsewhere[i] = names;
  }
  const bool dirty = commit == "unknown" || (commit.size() > 6 && commit.compare(commit.size() - 6, 6, "-dirty") == 0);
  if (!opts.dry_run && dirty) {
    // Two builds of different uncommitted trees name the same commit: their records and run folders cannot be told
    // apart, nor rebuilt from a commit.
    say(opts, "warning: this cvtocc was built from " +
                  (commit == "unknown" ? std::string("outside git") : "a tree with uncommitted changes (" + commit + ")") +
                  ": its records cannot be reproduced from a commit; commit and rebuild first");
  }
  if (!opts.dry_run && !opts.allow_mixed_commits && !trained_elsewhere.empty()) {
    const auto& [i, names] = *trained_elsewhere.begin();
    const size_t more = trained_elsewhere.size() - 1;
    throw input_error(runs[i].run_dir.string(), ": trained by ", names, ", and this is ", commit,
                      "; its record would name ", commit, " alone: move the folder away to train the run afresh, or "
                      "pass --allow-mixed-commits to finish it (the record lists each session's commit)",
                      more == 0 ? std::string() : " (and " + std::to_string(more) + " more run folders like it)");
  }
  const char* state_names[] = {"done", "pending", "resumable", "changed"};
  if (opts.dry_run) {
    for (const auto& r : runs) {
      if (r.state == PlannedRun::State::Done) ++summary.skipped;
      const auto elsewhere = trained_elsewhere.find(static_cast<size_t>(&r - runs.data()));
      say(opts, "  " + r.cell + " seed " + std::to_string(r.seed) + ": " + state_names[static_cast<int>(r.state)] +
                    (elsewhere == trained_elsewhere.end() ? std::string()
                                                          : ", trained by " + elsewhere->second +
                                                                (opts.allow_mixed_commits ? "" : " (refused without --allow-mixed-commits)")) +
                    " (" + r.run_dir.string() + ")");
    }
    return summary;
  }
  const fs::path world = world_dir(grid, opts);
  if (!fs::exists(world / "manifest.json")) {
    const auto& d = tier.dataset;
    say(opts, "world: generating " + world.string());
    std::vector<std::string> argv = common_args(opts, d.seed);
    for (const char* a : {"synth", "--preset"}) argv.emplace_back(a);
    argv.push_back(d.preset);
    argv.insert(argv.end(), {"--out", world.string(), "--force"});
    if (d.scenes > 0) argv.insert(argv.end(), {"--scenes", std::to_string(d.scenes)});
    if (d.frames > 0) argv.insert(argv.end(), {"--frames", std::to_string(d.frames)});
    if (d.val_scenes > 0) argv.insert(argv.end(), {"--val-scenes", std::to_string(d.val_scenes)});
    const fs::path log = opts.data_dir / (d.key() + ".log");
    const auto res = run_process(argv, log);
    stop_if_asked(res, "generating the world " + world.string());
    if (!res.ok()) throw input_error(log.string(), ": generating the world failed (", res.describe(), ")");
  }
  bool first_training = true;
  int index = 0;
  for (const auto& r : runs) {
    ++index;
    stop_if_asked(ProcessResult{}, "the grid");
    const std::string name = r.cell + " seed " + std::to_string(r.seed);
    const std::string tag = "[" + std::to_string(index) + "/" + std::to_string(runs.size()) + "] " + name;
    if (r.state == PlannedRun::State::Done) {
      ++summary.skipped;
      say(opts, tag + ": done (" + r.record.string() + ")");
      // A record made before the ablations (or with fewer), or before its tier's learning curve, takes them from
      // its run's weights, if the run folder kept them.
      RunRecord rec = read_run_record(r.record);
      const bool ablate = !opts.ablations.empty() && is_temporal(r) && lacks_ablations(rec, opts);
      const bool curve = !tier.checkpoint_epochs.empty() && !rec.checkpoints;
      const bool own_folder = folder_has_fingerprint(r.run_dir, r.existing_fingerprint);
      auto prune = [&] {
        if (opts.keep_checkpoints || !own_folder) return;
        if (const uint64_t freed = prune_finished_checkpoints(r.run_dir, tier)) {
          say(opts, tag + ": deleted the checkpoints nothing reads any more (" + std::to_string(freed >> 20) +
                        " MiB; --keep-checkpoints keeps them)");
        }
      };
      if (!ablate && !curve) {
        prune();
        continue;
      }
      const fs::path weights = r.run_dir / "train" / "model.safetensors";
      if (!fs::exists(weights) || !own_folder) {
        ++summary.no_weights;
        say(opts, tag + ": no " + (ablate ? "history ablations" : "learning curve") +
                      ": the run kept no final weights here (" + weights.string() + ")");
        continue;
      }
      if (ablate) {
        rec.history_ablations = history_ablations(opts, r, grid.cell(r.cell), world, tag,
                                                  rec.history_ablations.value_or(nlohmann::json::object()));
        write_run_record(rec);
        ++summary.ablated;
      }
      if (curve) {
        rec.checkpoints = checkpoint_evaluations(opts, tier, r, grid.cell(r.cell), world, tag);
        write_run_record(rec);
      }
      prune();
      continue;
    }
    const CellSpec& cell = grid.cell(r.cell);
    const auto started = utc_now();
    // A run folder left by another fingerprint is stale: start it afresh.
    if (fs::exists(r.run_dir) && r.state != PlannedRun::State::Resumable &&
        !folder_has_fingerprint(r.run_dir, r.fingerprint)) {
      fs::remove_all(r.run_dir);
    }
    fs::create_directories(r.run_dir);
    write_text_atomically(r.run_dir / "fingerprint", r.fingerprint);
    const fs::path config = r.run_dir / "config.yaml";
    write_text_atomically(config, r.config_yaml);
    const fs::path train_dir = r.run_dir / "train";
    const fs::path done_marker = r.run_dir / "train.done.json";
    nlohmann::json sessions = nlohmann::json::array();
    if (fs::exists(r.run_dir / "train.sessions.json")) {
      sessions = nlohmann::json::parse(read_text_file(r.run_dir / "train.sessions.json"));
    }
    if (!fs::exists(done_marker)) {
      const bool resume = fs::exists(train_dir / "checkpoints" / "latest.safetensors");
      say(opts, tag + (resume ? ": resuming training" : ": training"));
      std::vector<std::string> argv = common_args(opts, r.seed);
      argv.insert(argv.end(), {"train", "--config", config.string(), "--data", world.string(), "--work-dir",
                               train_dir.string()});
      // The runner owns train_dir: a run that cannot resume (e.g. killed before its first checkpoint reached
      // latest.safetensors) starts it afresh.
      argv.push_back(resume ? "--resume" : "--force");
      if (first_training && opts.abort_after_step > 0) {
        argv.insert(argv.end(), {"--abort-after-step", std::to_string(opts.abort_after_step)});
      }
      first_training = false;
      const auto res = run_process(argv, r.run_dir / "train.log");
      sessions.push_back({{"started", started}, {"resumed", resume}, {"wall_seconds", res.wall_seconds},
                          {"peak_rss_mib", res.peak_rss_mib}, {"result", res.describe()}, {"commit", commit}});
      write_text_atomically(r.run_dir / "train.sessions.json", sessions.dump(2));
      if (res.ok()) write_text_atomically(done_marker, sessions.back().dump(2));  // finished, whatever comes next
      stop_if_asked(res, "training " + name);
      if (!res.ok()) {
        throw input_error((r.run_dir / "train.log").string(), ": training ", name, " failed (", res.describe(),
                          "); run the grid again to resume it");
      }
      if (resume) ++summary.resumed;
    }
    say(opts, tag + ": evaluating");
    const auto ev = run_process(eval_args(opts, r, cell, world, r.run_dir / "eval"), r.run_dir / "eval.log");
    stop_if_asked(ev, "evaluating " + name);
    if (!ev.ok()) {
      throw input_error((r.run_dir / "eval.log").string(), ": evaluating ", name, " failed (", ev.describe(), ")");
    }
    const fs::path report_path = r.run_dir / "eval" / "report.json";
    const auto report = read_eval_report(report_path);
    double train_wall = 0, train_peak = 0;
    for (const auto& s : sessions) {
      train_wall += s.at("wall_seconds").get<double>();
      train_peak = std::max(train_peak, s.at("peak_rss_mib").get<double>());
    }
    const BuildInfo info = build_info();
    RunRecord rec;
    rec.file = r.record;
    rec.grid = grid.name;
    rec.grid_file = grid.file.string();
    rec.tier = tier.name;
    rec.cell = r.cell;
    rec.label = cell.label;
    rec.seed = r.seed;
    rec.fingerprint = r.fingerprint;
    rec.config_file = cell.config.string();
    rec.overrides = tier.set;
    rec.overrides.insert(rec.overrides.end(), cell.set.begin(), cell.set.end());
    rec.attrs = cell.attrs;
    rec.config_yaml = r.config_yaml;
    rec.world = {tier.dataset.key(), tier.dataset.preset, world.string(), tier.dataset.seed};
    rec.version = info.version;
    rec.commit = info.commit;
    rec.machine = machine_description();
    rec.threads = opts.threads;
    rec.device = opts.device;
    rec.finished = utc_now();
    for (const auto& s : sessions) {
      rec.train.sessions.push_back({s.at("started").get<std::string>(), s.at("resumed").get<bool>(),
                                    s.at("wall_seconds").get<double>(), s.at("peak_rss_mib").get<double>(),
                                    s.at("result").get<std::string>(), s.value("commit", std::string())});
    }
    rec.train.wall_seconds = train_wall;
    rec.train.peak_rss_mib = train_peak;
    rec.train.log = training_stats(train_dir / "train.jsonl");
    rec.eval.wall_seconds = ev.wall_seconds;
    rec.eval.peak_rss_mib = ev.peak_rss_mib;
    rec.eval.frames = report.value("frames", int64_t{0});
    rec.eval.streaming = report.value("streaming", nlohmann::json());
    rec.eval.speed_split = report.at("splits").at("speed");
    rec.eval.classes = report.value("classes", nlohmann::json::array());
    rec.eval.confusion_matrix = report.value("confusion_matrix", nlohmann::json::array());
    rec.headline_classes = report.value("headline_classes", std::vector<std::string>());
    rec.measured = metrics_from_report(report, report_path.string());
    rec.run_dir = r.run_dir.string();
    if (!opts.ablations.empty() && is_temporal(r)) {
      rec.history_ablations = history_ablations(opts, r, cell, world, tag);
      ++summary.ablated;
    }
    // The record first (the run is done), then again with the learning curve: a checkpoint that cannot be
    // evaluated stops the grid but loses nothing (the next sitting adds the curve to the finished record).
    write_run_record(rec);
    if (!tier.checkpoint_epochs.empty()) {
      rec.checkpoints = checkpoint_evaluations(opts, tier, r, cell, world, tag);
      write_run_record(rec);
    }
    const uint64_t freed = opts.keep_checkpoints ? 0 : prune_finished_checkpoints(r.run_dir, tier);
    ++summary.ran;
    char buf[160];
    std::snprintf(buf, sizeof(buf), ": mIoU %.2f (train %.0f s, eval %.0f s)", rec.measured.count("miou")
                  ? rec.measured.at("miou") : 0.0, train_wall, ev.wall_seconds);
    say(opts, tag + buf + (freed > 0 ? "; " + std::to_string(freed >> 20) + " MiB of checkpoints deleted" : std::string()));
  }
  return summary;
}

namespace {

// Why a finished record may not take the metrics of its run's report (empty: it may): the report must be the
// one the record was made from, so it gives every metric the record has, unchanged, and the same frame count.
std::string refresh_refusal(const RunRecord& rec, const nlohmann::json& report,
                            const std::map<std::string, double>& metrics) {
  if (!rec.metrics.count("miou")) return "the record has no miou to check the report against";
  if (rec.eval.frames != report.value("frames", int64_t{-1})) {
    return "the report scored another number of frames";
  }
  for (const auto& [k, old] : rec.metrics) {
    // The ablations' and the checkpoints' own reports.
    if (k.rfind("history:", 0) == 0 || k.rfind("reliance:", 0) == 0 || k.rfind("step:", 0) == 0) continue;
    const auto it = metrics.find(k);
    if (it == metrics.end()) return "the report has no " + k;
    const double now = it->second;
    const bool same = std::isnan(old) || std::isnan(now)
                          ? std::isnan(old) && std::isnan(now)
                          : std::abs(old - now) <= 1e-9 * std::max(1.0, std::abs(old));
    if (!same) return "the report gives another " + k;
  }
  return {};
}

}  // namespace

RefreshSummary refresh_records(const GridSpec& grid, const RunnerOptions& opts) {
  RefreshSummary summary;
  const fs::path world = world_dir(grid, opts);
  for (const PlannedRun& r : plan_runs(grid, opts)) {
    if (r.state != PlannedRun::State::Done) continue;
    const fs::path report_path = r.run_dir / "eval" / "report.json";
    if (!fs::exists(report_path) || !folder_has_fingerprint(r.run_dir, r.existing_fingerprint)) {
      ++summary.no_run;
      continue;
    }
    const RunRecord rec = read_run_record(r.record);
    fs::path checked = report_path;
    const fs::path fresh = r.run_dir / "eval.new";
    if (opts.reevaluate) {
      const fs::path weights = r.run_dir / "train" / "model.safetensors";
      if (!fs::exists(weights) || !fs::exists(world / "manifest.json")) {
        summary.refused.push_back(r.record.string() + ": left as it is: cannot evaluate again: " +
                                  (fs::exists(weights) ? "no world " + (world / "manifest.json").string() +
                                                             " (--data-dir)"
                                                       : "the run kept no final weights " + weights.string()));
        continue;
      }
      say(opts, r.cell + " seed " + std::to_string(r.seed) + ": evaluating again");
      fs::remove_all(fresh);
      const auto ev = run_process(eval_args(opts, r, grid.cell(r.cell), world, fresh), r.run_dir / "eval.new.log");
      if (!ev.ok()) {
        summary.refused.push_back(r.record.string() + ": left as it is: evaluating again failed (" + ev.describe() +
                                  ", " + (r.run_dir / "eval.new.log").string() + ")");
        continue;
      }
      checked = fresh / "report.json";
    }
    nlohmann::json report;
    std::map<std::string, double> metrics;
    std::string refusal;
    try {
      report = read_eval_report(checked);
      metrics = metrics_from_report(report, checked.string());
      refusal = refresh_refusal(rec, report, metrics);
    } catch (const Error& e) {
      refusal = e.what();
    }
    if (!refusal.empty()) {
      summary.refused.push_back(r.record.string() + ": left as it is: " + refusal + " (" + checked.string() + ")");
      continue;
    }
    if (opts.reevaluate) {  // the new report passed: it becomes the run's evaluation, the old one kept until then
      try {
        const fs::path eval = r.run_dir / "eval", old = r.run_dir / "eval.old";
        fs::remove_all(old);
        if (fs::exists(eval)) fs::rename(eval, old);
        fs::rename(fresh, eval);
        fs::rename(r.run_dir / "eval.new.log", r.run_dir / "eval.log");
        fs::remove_all(old);
      } catch (const fs::filesystem_error& e) {
        summary.refused.push_back(r.record.string() + ": left as it is: cannot move " + fresh.string() +
                                  " into place (" + e.code().message() + ")");
        continue;
      }
    }
    RunRecord updated = rec;
    updated.measured = metrics;
    if (report.contains("classes")) updated.eval.classes = report["classes"];
    if (report.contains("confusion_matrix")) updated.eval.confusion_matrix = report["confusion_matrix"];
    if (run_record_json(updated) == run_record_json(rec)) {
      ++summary.unchanged;
      continue;
    }
    write_run_record(updated);
    ++summary.refreshed;
  }
  return summary;
}

}  // namespace cvtocc::experiments
