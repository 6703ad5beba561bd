// The grid runner through the cvtocc binary on a micro grid: 2 methods x 1 seed x 4 steps on a 3-scene world;
// a crash mid-training, the resume, the skip of finished runs, the refresh of finished records from their run
// folders, and the refusal of a changed cell.
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <fstream>
#include <thread>

#include <gtest/gtest.h>

#include "../test_util.h"
#include "cvtocc/config/experiment_config.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/core/folder_lock.h"
#include "cvtocc/core/stop_request.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/data/safetensors.h"
#include "cvtocc/experiments/grid_spec.h"
#include "cvtocc/experiments/run_record.h"
#include "cvtocc/experiments/runner.h"

namespace fs = std::filesystem;
using namespace cvtocc;
using namespace cvtocc::experiments;

namespace {
void write(const fs::path& p, const std::string& text) {
  fs::create_directories(p.parent_path());
  std::ofstream(p) << text;
}

// A grid file dir/g.yaml of one summary table over `cells` ("name: {config: ...}" lines), and options that
// plan its tier `full` into dir/runs and dir/records.
GridSpec planning_grid(const fs::path& dir, const std::string& seeds, const std::vector<std::string>& cells) {
  std::string text = "name: g\ntiers: {full: {seeds: " + seeds + "}}\ncells:\n", names;
  for (const auto& c : cells) {
    text += "  " + c + "\n";
    names += (names.empty() ? "" : ", ") + c.substr(0, c.find(':'));
  }
  write(dir / "g.yaml", text + "tables: {t: {kind: summary, cells: [" + names + "]}}\n");
  return load_grid_spec(dir / "g.yaml");
}

RunnerOptions planning_options(const fs::path& dir) {
  RunnerOptions o;
  o.tier = "full";
  o.runs_dir = dir / "runs";
  o.records_dir = dir / "records";
  return o;
}
}  // namespace

// dir/micro.yaml: 2 methods × 1 seed × `steps` steps on a 3-scene world, and options that run its tier quick
// through the binary into dir.
GridSpec micro_grid(const fs::path& dir, int steps = 4) {
  const std::string configs = std::string(CVTOCC_SOURCE_DIR) + "/configs/tiny/";
  write(dir / "micro.yaml", "name: micro\n"
                            "dataset: {preset: tiny, seed: 7, scenes: 3, frames: 10, val_scenes: 1}\n"
                            "tiers:\n"
                            "  quick: {seeds: [0], set: [train.epochs=1, train.epoch_length=" + std::to_string(steps) +
                            ", train.schedule.warmup_iters=1, train.checkpoint_interval=1],\n"
                            "          checkpoint_epochs: [1]}\n"
                            "cells:\n"
                            "  single: {label: Single frame, config: " + configs + "bevformer_wotsa.yaml}\n"
                            "  warp: {label: WarpConcat, config: " + configs + "warp_concat.yaml}\n"
                            "tables:\n"
                            "  t: {kind: summary, cells: [single, warp]}\n");
  return load_grid_spec(dir / "micro.yaml");
}

RunnerOptions micro_options(const fs::path& dir) {
  RunnerOptions o;
  o.cvtocc = CVTOCC_BINARY;
  o.tier = "quick";
  o.runs_dir = dir / "runs";
  o.data_dir = dir / "data";
  o.records_dir = dir / "records";
  o.threads = 2;
  return o;
}

// The runner through the binary on a micro grid: 2 methods × 1 seed × 4 steps on a 3-scene world.
TEST(Runner, MicroGridRunsSkipsAndResumes) {
  const auto dir = test::temp_dir();
  const GridSpec g = micro_grid(dir);
  RunnerOptions o = micro_options(dir);
  std::vector<std::string> lines;
  o.log = [&](const std::string& l) { lines.push_back(l); };

  // The second run's folder as a kill between an epoch checkpoint and latest.safetensors could leave it (weights,
  // nothing to resume): the runner must start it afresh (`train --force`), not be refused by it forever.
  {
    const auto pre = plan_runs(g, o);
    ASSERT_EQ(pre[1].cell, "warp");
    fs::create_directories(pre[1].run_dir / "train" / "checkpoints");
    write(pre[1].run_dir / "fingerprint", pre[1].fingerprint);
    write(pre[1].run_dir / "train" / "model.safetensors", "stale");
    write(pre[1].run_dir / "train" / "checkpoints" / "epoch_001.safetensors", "stale");
  }

  // First sitting: the first training is killed after step 2, as a crash would.
  o.abort_after_step = 2;
  const auto msg = test::error_message([&] { run_grid(g, o); });
  EXPECT_NE(msg.find("killed by signal 9"), std::string::npos) << msg;
  auto plan = plan_runs(g, o);
  ASSERT_EQ(plan.size(), 2u);
  EXPECT_EQ(plan[0].state, PlannedRun::State::Resumable);
  EXPECT_EQ(plan[1].state, PlannedRun::State::Pending);

  // Second sitting: resumes the first, runs the second.
  o.abort_after_step = 0;
  auto s = run_grid(g, o);
  EXPECT_EQ(s.planned, 2);
  EXPECT_EQ(s.ran, 2);
  EXPECT_EQ(s.resumed, 1);
  EXPECT_EQ(s.skipped, 0);
  const auto recs = read_run_records(dir / "records" / "quick");
  ASSERT_EQ(recs.size(), 2u);
  for (const auto& r : recs) {
    EXPECT_EQ(run_record_json(r)["train"]["log"]["steps"].get<int64_t>(), 4) << r.cell;
    EXPECT_TRUE(std::isfinite(r.metrics.at("miou"))) << r.cell;
    EXPECT_GT(run_record_json(r)["eval"]["frames"].get<int64_t>(), 0);
    EXPECT_FALSE(run_record_json(r)["cvtocc"]["commit"].get<std::string>().empty());
    EXPECT_EQ(run_record_json(r)["machine"]["cores"].get<int>() > 0, true);
  }
  const auto& first = recs[0].cell == "single" ? recs[0] : recs[1];
  EXPECT_EQ(run_record_json(first)["train"]["sessions"].size(), 2u);  // killed, then resumed
  // Once recorded, a run keeps its final weights and its learning curve's checkpoints (the tier's epoch 1) only.
  for (const auto& p : plan_runs(g, o)) {
    const fs::path ckpts = p.run_dir / "train" / "checkpoints";
    EXPECT_TRUE(fs::exists(p.run_dir / "train" / "model.safetensors")) << p.cell;
    EXPECT_TRUE(fs::exists(ckpts / "epoch_001.safetensors")) << p.cell;
    EXPECT_FALSE(fs::exists(ckpts / "latest.safetensors")) << p.cell;
  }
  EXPECT_NE(std::find_if(lines.begin(), lines.end(),
                         [](const std::string& l) { return l.find("MiB of checkpoints deleted") != std::string::npos; }),
            lines.end());
  // The temporal run was also evaluated with its history ablated (shuffled needs a second val scene, and says
  // so); the single-frame run has no history to ablate.
  const auto& temporal = recs[0].cell == "warp" ? recs[0] : recs[1];
  EXPECT_EQ(s.ablated, 1);
  EXPECT_FALSE(run_record_json(first).contains("history_ablations"));
  ASSERT_TRUE(run_record_json(temporal).contains("history_ablations"));
  const nlohmann::json ablations = *temporal.history_ablations;
  for (const char* a : {"copies", "none"}) {
    ASSERT_TRUE(ablations.contains(a)) << a;
    EXPECT_EQ(ablations[a]["history"]["ablation"], a);
    EXPECT_TRUE(std::isfinite(temporal.metrics.at(std::string("reliance:") + a + ":miou"))) << a;
    EXPECT_DOUBLE_EQ(temporal.metrics.at(std::string("reliance:") + a + ":miou"),
                     temporal.metrics.at("miou") - temporal.metrics.at(std::string("history:") + a + ":miou"));
    EXPECT_TRUE(fs::exists(run_record_json(temporal)["run_dir"].get<std::string>() + "/eval_" + a + "/report.json")) << a;
  }
  EXPECT_EQ(ablations["shuffled"]["skipped"], "the evaluation split has 1 scene");
  // The learning curve: epoch 1's checkpoint ends at step 4, the final step, so it scores as the final weights.
  for (const auto& r : recs) {
    ASSERT_TRUE(run_record_json(r).contains("checkpoints")) << r.cell;
    EXPECT_EQ(run_record_json(r)["checkpoints"]["4"]["epoch"], 1) << r.cell;
    EXPECT_DOUBLE_EQ(r.metrics.at("step:4:miou"), r.metrics.at("miou")) << r.cell;
  }
  // The resumed log holds each step once.
  EXPECT_EQ(run_record_json(first)["train"]["log"]["skipped_steps"].get<int64_t>(), 0);

  // Third sitting: nothing left to do; a dry run counts the finished runs too.
  o.dry_run = true;
  s = run_grid(g, o);
  EXPECT_EQ(s.skipped, 2);
  EXPECT_EQ(s.ran, 0);
  o.dry_run = false;
  s = run_grid(g, o);
  EXPECT_EQ(s.skipped, 2);
  EXPECT_EQ(s.ran, 0);
  EXPECT_EQ(s.ablated, 0);

  // A finished record from before the ablations takes them from its run's final weights (the same numbers);
  // one whose run kept no weights is counted and left as it is.
  {
    nlohmann::json bare = run_record_json(temporal);
    bare.erase("history_ablations");
    write(temporal.file, bare.dump(2));
    s = run_grid(g, o);
    EXPECT_EQ(s.ran, 0);
    EXPECT_EQ(s.ablated, 1);
    const auto redone = run_record_json(read_run_record(temporal.file))["history_ablations"];
    for (const char* a : {"copies", "none"}) EXPECT_EQ(redone[a]["metrics"], ablations[a]["metrics"]) << a;
    write(temporal.file, bare.dump(2));
    const fs::path weights = fs::path(run_record_json(temporal)["run_dir"].get<std::string>()) / "train" / "model.safetensors";
    fs::rename(weights, weights.string() + ".away");
    s = run_grid(g, o);
    EXPECT_EQ(s.ablated, 0);
    EXPECT_EQ(s.no_weights, 1);
    EXPECT_EQ(run_record_json(read_run_record(temporal.file)), bare);
    fs::rename(weights.string() + ".away", weights);
    write(temporal.file, run_record_json(temporal).dump(2));
  }

  // Records carry the confusion matrix and the prediction volume derived from it.
  for (const auto& r : recs) {
    const nlohmann::json cm = r.eval.confusion_matrix.value_or(nlohmann::json());
    ASSERT_EQ(cm.size(), run_record_json(r)["eval"]["classes"].size()) << r.cell;
    EXPECT_TRUE(std::isfinite(r.metrics.at("occupied_volume"))) << r.cell;
    EXPECT_TRUE(r.metrics.count("volume:VEHICLE")) << r.cell;
  }

  // Refresh: a record made before the volume existed gets it from its run's report; nothing else changes.
  const fs::path rec_file = recs[0].file, other_file = recs[1].file;
  const nlohmann::json full = run_record_json(recs[0]);
  nlohmann::json older = full;
  older["eval"].erase("classes");
  older["eval"].erase("confusion_matrix");
  for (auto it = full["metrics"].begin(); it != full["metrics"].end(); ++it) {
    if (it.key().rfind("class:", 0) != 0 && it.key().find("_iou") == std::string::npos &&
        it.key().find("miou") == std::string::npos) {
      older["metrics"].erase(it.key());  // the volume metrics: occupied_volume, volume:<CLASS>, ...
    }
  }
  ASSERT_FALSE(older["metrics"].contains("volume:VEHICLE"));
  ASSERT_TRUE(older["metrics"].contains("near_miou"));
  write(rec_file, older.dump(2));
  auto rs = refresh_records(g, o);
  EXPECT_EQ(rs.refreshed, 1);
  EXPECT_EQ(rs.unchanged, 1);
  EXPECT_EQ(rs.no_run, 0);
  EXPECT_TRUE(rs.refused.empty());
  EXPECT_EQ(run_record_json(read_run_record(rec_file)), full);
  // A record whose metrics its run's report does not give is left as it is, and named.
  nlohmann::json tampered = full;
  tampered["metrics"]["miou"] = full["metrics"]["miou"].get<double>() + 1.0;
  write(rec_file, tampered.dump(2));
  rs = refresh_records(g, o);
  ASSERT_EQ(rs.refused.size(), 1u);
  EXPECT_EQ(rs.refused[0].rfind(rec_file.string() + ": left as it is: the report gives another miou", 0), 0u)
      << rs.refused[0];
  EXPECT_EQ(run_record_json(read_run_record(rec_file)), tampered);
  // An unreadable report is refused too, and the other records are still looked at.
  const fs::path other_report = dir / "runs" / "micro" / "quick" / recs[1].cell / "seed_0" / "eval" / "report.json";
  ASSERT_TRUE(fs::exists(other_report));
  const std::string report_text = read_text_file(other_report);
  write(other_report, "{\"miou\": ");
  write(rec_file, older.dump(2));
  rs = refresh_records(g, o);
  EXPECT_EQ(rs.refreshed, 1);
  ASSERT_EQ(rs.refused.size(), 1u);
  EXPECT_NE(rs.refused[0].find(other_file.string() + ": left as it is: " + other_report.string() + ": not JSON"),
            std::string::npos)
      << rs.refused[0];
  EXPECT_EQ(run_record_json(read_run_record(rec_file)), full);
  write(other_report, report_text);
  // A run folder that is gone (the run was made elsewhere) or holds another run leaves its record alone.
  const fs::path other_fingerprint = other_report.parent_path().parent_path() / "fingerprint";
  write(other_fingerprint, "0000000000000000");
  fs::rename(dir / "runs", dir / "runs-moved");
  rs = refresh_records(g, o);
  EXPECT_EQ(rs.no_run, 2);
  EXPECT_EQ(rs.refreshed + rs.unchanged, 0);
  fs::rename(dir / "runs-moved", dir / "runs");
  rs = refresh_records(g, o);
  EXPECT_EQ(rs.no_run, 1);
  EXPECT_EQ(rs.unchanged, 1);
  write(other_fingerprint, plan_runs(g, o)[recs[1].cell == "single" ? 0 : 1].fingerprint);

  // Re-evaluation: a record and report from before RayIoU gain it from the run's weights evaluated again, and
  // the new report becomes the run's evaluation; a record whose old metric moved is refused, its run's
  // evaluation kept and the new one left beside it.
  const fs::path run_dir = dir / "runs" / "micro" / "quick" / recs[0].cell / "seed_0";
  nlohmann::json no_rays = full, old_report = nlohmann::json::parse(read_text_file(run_dir / "eval" / "report.json"));
  for (const char* k : {"rayiou", "rayiou@1", "rayiou@2", "rayiou@4"}) {
    ASSERT_TRUE(no_rays["metrics"].contains(k)) << k;
    no_rays["metrics"].erase(k);
  }
  old_report.erase("ray_iou");
  write(rec_file, no_rays.dump(2));
  write(run_dir / "eval" / "report.json", old_report.dump(2));
  RunnerOptions again = o;
  again.reevaluate = true;
  rs = refresh_records(g, again);
  EXPECT_EQ(rs.refreshed, 1);
  EXPECT_EQ(rs.unchanged, 1);
  EXPECT_TRUE(rs.refused.empty());
  EXPECT_EQ(run_record_json(read_run_record(rec_file)), full);  // the same metrics to the last bit, RayIoU back
  EXPECT_TRUE(nlohmann::json::parse(read_text_file(run_dir / "eval" / "report.json")).contains("ray_iou"));
  EXPECT_FALSE(fs::exists(run_dir / "eval.new"));
  write(rec_file, tampered.dump(2));
  const std::string kept_report = read_text_file(run_dir / "eval" / "report.json");
  rs = refresh_records(g, again);
  ASSERT_EQ(rs.refused.size(), 1u);
  EXPECT_NE(rs.refused[0].find("the report gives another miou"), std::string::npos) << rs.refused[0];
  EXPECT_EQ(read_text_file(run_dir / "eval" / "report.json"), kept_report);
  EXPECT_TRUE(fs::exists(run_dir / "eval.new" / "report.json"));
  write(rec_file, full.dump(2));

  // A changed cell (another config) is refused unless asked to rerun.
  write(dir / "micro2.yaml", read_text_file(dir / "micro.yaml")
                                 .replace(read_text_file(dir / "micro.yaml").find("train.epoch_length=4"),
                                          std::string("train.epoch_length=4").size(), "train.epoch_length=3"));
  const GridSpec g2 = load_grid_spec(dir / "micro2.yaml");
  EXPECT_EQ(plan_runs(g2, o)[0].state, PlannedRun::State::Changed);
  const auto changed = test::error_message([&] { run_grid(g2, o); });
  EXPECT_NE(changed.find("--rerun-changed"), std::string::npos) << changed;
}

// A run folder that another commit trained is not finished unasked (its record would name this commit alone):
// the refusal names the folder and the commits; a dry run says so; --allow-mixed-commits finishes it and the
// record lists each session's commit.
TEST(Runner, ARunFolderTrainedByAnotherCommitIsNotContinuedUnasked) {
  const auto dir = test::temp_dir();
  const GridSpec g = micro_grid(dir);
  RunnerOptions o = micro_options(dir);
  o.cells = {"single"};
  o.ablations.clear();
  std::vector<std::string> lines;
  o.log = [&](const std::string& l) { lines.push_back(l); };
  o.abort_after_step = 2;
  EXPECT_NE(test::error_message([&] { run_grid(g, o); }).find("killed by signal 9"), std::string::npos);
  o.abort_after_step = 0;
  const auto plan = plan_runs(g, o);
  ASSERT_EQ(plan.size(), 1u);
  ASSERT_EQ(plan[0].state, PlannedRun::State::Resumable);
  const fs::path sessions_file = plan[0].run_dir / "train.sessions.json";
  auto sessions = nlohmann::json::parse(read_text_file(sessions_file));
  ASSERT_EQ(sessions.size(), 1u);
  const std::string mine = build_info().commit;
  EXPECT_EQ(sessions[0]["commit"], mine);  // the session says which commit ran it
  // As if an older binary had run that session.
  sessions[0]["commit"] = "v0.0-0-gdeadbee";
  write_text_atomically(sessions_file, sessions.dump(2));
  const auto msg = test::error_message([&] { run_grid(g, o); });
  EXPECT_EQ(msg.rfind(plan[0].run_dir.string() + ": trained by v0.0-0-gdeadbee, and this is " + mine, 0), 0u) << msg;
  EXPECT_NE(msg.find("--allow-mixed-commits"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(plan[0].record));
  o.dry_run = true;
  lines.clear();
  run_grid(g, o);
  ASSERT_FALSE(lines.empty());
  EXPECT_NE(lines.back().find("resumable, trained by v0.0-0-gdeadbee (refused without --allow-mixed-commits)"),
            std::string::npos) << lines.back();
  o.dry_run = false;
  // A session from before sessions named their commit counts as another commit too.
  sessions[0].erase("commit");
  write_text_atomically(sessions_file, sessions.dump(2));
  EXPECT_NE(test::error_message([&] { run_grid(g, o); }).find("a cvtocc that did not record its commit"),
            std::string::npos);
  // The checkpoint names its commit too: a session the runner could not record (the runner killed outright, its
  // child checkpointing on the way out) still counts, and so does a checkpoint that names none.
  sessions[0]["commit"] = mine;
  write_text_atomically(sessions_file, sessions.dump(2));
  const fs::path latest = plan[0].run_dir / "train" / "checkpoints" / "latest.safetensors";
  auto file = load_safetensors(latest);
  ASSERT_EQ(file.metadata.at("cvtocc_commit"), mine);
  file.metadata["cvtocc_commit"] = "v0.0-0-gcafe000";
  save_safetensors(latest, file.tensors, file.metadata);
  EXPECT_NE(test::error_message([&] { run_grid(g, o); }).find(": trained by v0.0-0-gcafe000, and this is " + mine),
            std::string::npos);
  file.metadata.erase("cvtocc_commit");
  save_safetensors(latest, file.tensors, file.metadata);
  EXPECT_NE(test::error_message([&] { run_grid(g, o); }).find("a cvtocc that did not record its commit"),
            std::string::npos);
  sessions[0]["commit"] = "v0.0-0-gdeadbee";
  write_text_atomically(sessions_file, sessions.dump(2));
  o.allow_mixed_commits = true;
  const auto s = run_grid(g, o);
  EXPECT_EQ(s.resumed, 1);
  const auto rec = read_run_record(plan[0].record);
  ASSERT_EQ(rec.train.sessions.size(), 2u);
  EXPECT_EQ(rec.train.sessions[0].commit, "v0.0-0-gdeadbee");
  EXPECT_EQ(rec.train.sessions[1].commit, mine);
  EXPECT_EQ(rec.commit, mine);
  // The weights and the checkpoints name the commit that wrote them.
  EXPECT_EQ(load_safetensors_metadata(plan[0].run_dir / "train" / "model.safetensors").at("cvtocc_commit"), mine);
  EXPECT_EQ(load_safetensors_metadata(plan[0].run_dir / "train" / "checkpoints" / "epoch_001.safetensors")
                .at("cvtocc_commit"),
            mine);
  // A finished folder whose record is gone is evaluated again from its weights: the same refusal without the flag.
  fs::remove(plan[0].record);
  ASSERT_EQ(plan_runs(g, o)[0].state, PlannedRun::State::Pending);
  o.allow_mixed_commits = false;
  EXPECT_NE(test::error_message([&] { run_grid(g, o); }).find(": trained by v0.0-0-gdeadbee, and this is " + mine),
            std::string::npos);
  EXPECT_FALSE(fs::exists(plan[0].record));
}

// Seed-major order: a grid stopped part-way has whole seeds of every method.
// SIGTERM to the runner (as Slurm sends it) reaches its training child, which saves a checkpoint after its step
// and exits with 75; the grid stops with a Stopped error and no record, and the next sitting resumes the run.
TEST(Runner, ASignalStopsTheGridAfterTheChildSavesItsCheckpointAndTheNextSittingResumes) {
  const auto dir = test::temp_dir();
  const GridSpec g = micro_grid(dir, 20);
  RunnerOptions o = micro_options(dir);
  o.ablations.clear();
  const auto plan = plan_runs(g, o);
  const fs::path log = plan[0].run_dir / "train" / "train.jsonl";
  {
    const StopOnSignals scope;
    std::atomic<bool> done{false};
    std::thread asker([&] {
      // Once the first training has taken a few steps.
      while (!done) {
        std::ifstream in(log);
        std::string line;
        int n = 0;
        while (std::getline(in, line)) n += !line.empty();
        if (n >= 3) break;
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
      if (!done) ::kill(::getpid(), SIGTERM);
    });
    ErrorKind kind = ErrorKind::Internal;
    std::string msg;
    try {
      run_grid(g, o);
    } catch (const Error& e) {
      kind = e.kind();
      msg = e.what();
    }
    done = true;
    asker.join();
    EXPECT_EQ(kind, ErrorKind::Stopped) << msg;
    EXPECT_NE(msg.find("training single seed 0: stopped by SIGTERM"), std::string::npos) << msg;
    EXPECT_EQ(Error(kind, "").exit_code(), 75);
  }
  auto after = plan_runs(g, o);
  EXPECT_EQ(after[0].state, PlannedRun::State::Resumable);
  EXPECT_FALSE(fs::exists(after[0].record));
  const auto sessions = nlohmann::json::parse(read_text_file(plan[0].run_dir / "train.sessions.json"));
  ASSERT_EQ(sessions.size(), 1u);
  EXPECT_EQ(sessions[0]["result"], "exit 75");
  // The next sitting resumes from the checkpoint the child wrote: every step logged once, in order.
  o.keep_checkpoints = true;  // and, asked to, keeps every checkpoint of the finished runs
  const auto s = run_grid(g, o);
  EXPECT_EQ(s.resumed, 1);
  EXPECT_EQ(s.ran, 2);
  for (const auto& p : plan_runs(g, o)) {
    EXPECT_TRUE(fs::exists(p.run_dir / "train" / "checkpoints" / "latest.safetensors")) << p.cell;
  }
  std::ifstream in(log);
  int64_t expect = 1;
  for (std::string line; std::getline(in, line);) {
    if (line.empty()) continue;
    EXPECT_EQ(nlohmann::json::parse(line)["step"].get<int64_t>(), expect++);
  }
  int64_t steps = 0;
  for (const auto& r : read_run_records(dir / "records" / "quick")) {
    if (r.cell == "single") steps = run_record_json(r)["train"]["log"]["steps"].get<int64_t>();
  }
  EXPECT_GT(steps, 3);
  EXPECT_EQ(expect - 1, steps);
}

// Two runners on one tier: the second is refused in one line naming the first.
TEST(Runner, ASecondRunnerOfTheSameTierIsRefused) {
  const auto dir = test::temp_dir();
  const GridSpec g = micro_grid(dir);
  RunnerOptions o = micro_options(dir);
  const FolderLock held(o.runs_dir / "micro" / "quick", "experiment run micro --tier quick");
  const auto msg = test::error_message([&] { run_grid(g, o); });
  EXPECT_NE(msg.find("another process is writing this folder (host "), std::string::npos) << msg;
  EXPECT_NE(msg.find("experiment run micro --tier quick"), std::string::npos) << msg;
  EXPECT_FALSE(fs::exists(dir / "data"));  // refused before the world is generated
}

TEST(Runner, PlansEveryCellsSeedBeforeTheNextSeed) {
  const auto dir = test::temp_dir();
  const std::string configs = std::string(CVTOCC_SOURCE_DIR) + "/configs/tiny/";
  const auto grid = planning_grid(dir, "[0, 1]", {"a: {config: " + configs + "bevformer_wotsa.yaml}",
                                                   "b: {config: " + configs + "warp_concat.yaml}"});
  const auto plan = plan_runs(grid, planning_options(dir));
  ASSERT_EQ(plan.size(), 4u);
  const std::vector<std::pair<std::string, uint64_t>> order = {{"a", 0}, {"b", 0}, {"a", 1}, {"b", 1}};
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_EQ(plan[i].cell, order[i].first) << i;
    EXPECT_EQ(plan[i].seed, order[i].second) << i;
    EXPECT_EQ(plan[i].state, PlannedRun::State::Pending);
  }
  EXPECT_NE(plan[0].fingerprint, plan[2].fingerprint);  // the seed is part of the fingerprint
  EXPECT_NE(plan[0].fingerprint, plan[1].fingerprint);
}

// A record made before the config gained a key (its resolved config lacks the key, its fingerprint differs)
// is the same run when its stored config is what its fingerprint was computed from and the current code reads
// it to the cell's config; another value, seed or world is not, nor a record whose text and fingerprint disagree.
TEST(Runner, RecordsFromBeforeANewConfigKeyStayDone) {
  const auto dir = test::temp_dir();
  const std::string config = std::string(CVTOCC_SOURCE_DIR) + "/configs/tiny/bevformer_wotsa.yaml";
  const auto grid = planning_grid(dir, "[0]", {"a: {config: " + config + "}"});
  const RunnerOptions o = planning_options(dir);
  const auto planned = plan_runs(grid, o);
  ASSERT_EQ(planned.size(), 1u);
  const PlannedRun& p = planned[0];
  // The config as the code before eval.logit_adjustment wrote it: the line gone from both forms.
  const auto drop_key = [](std::string text) {
    const auto at = text.find("  logit_adjustment:");
    EXPECT_NE(at, std::string::npos) << text;
    text.erase(at, text.find('\n', at) + 1 - at);
    return text;
  };
  const std::string older = drop_key(p.config_yaml);
  const std::string older_canonical = drop_key(experiment_config_yaml(load_experiment_config(config), false));
  const std::string world = grid.tier("full").dataset.key();
  const auto fp = [&](const std::string& canonical, uint64_t seed, const std::string& w) {
    return fingerprint_of(canonical + "\nrun.seed: " + std::to_string(seed) + "\nrun.world: " + w + "\n");
  };
  EXPECT_EQ(fp(experiment_config_yaml(load_experiment_config(config), false), 0, world), p.fingerprint);
  const auto write_record = [&](const std::string& config_yaml, uint64_t seed, const std::string& fingerprint) {
    const nlohmann::json rec = {{"schema", kRunRecordSchema}, {"grid", "g"}, {"tier", "full"}, {"cell", "a"},
                                {"seed", seed}, {"fingerprint", fingerprint}, {"metrics", {{"miou", 10.0}}},
                                {"config_yaml", config_yaml}, {"world", {{"key", world}}}};
    write(p.record, rec.dump(2));
  };
  const std::string old_fp = fp(older_canonical, 0, world);
  write_record(older, 0, old_fp);
  auto now = plan_runs(grid, o)[0];
  EXPECT_EQ(now.state, PlannedRun::State::Done);
  EXPECT_EQ(now.existing_fingerprint, old_fp);
  EXPECT_NE(now.fingerprint, old_fp);
  // A fingerprint that is not of the stored text (edited text, another world) is another run.
  write_record(older, 0, "00000000deadbeef");
  EXPECT_EQ(plan_runs(grid, o)[0].state, PlannedRun::State::Changed);
  write_record(older, 0, fp(older_canonical, 0, "another-world"));
  EXPECT_EQ(plan_runs(grid, o)[0].state, PlannedRun::State::Changed);
  write_record(older, 1, fp(older_canonical, 1, world));  // the record of seed 1 in seed 0's place
  EXPECT_EQ(plan_runs(grid, o)[0].state, PlannedRun::State::Changed);
  // Another value of a key, fingerprinted consistently, is another config.
  std::string other = older, other_canonical = older_canonical;
  for (std::string* t : {&other, &other_canonical}) {
    const auto rs = t->find("range_split: 0.5");
    ASSERT_NE(rs, std::string::npos);
    t->replace(rs, 16, "range_split: 0.4");
  }
  write_record(other, 0, fp(other_canonical, 0, world));
  EXPECT_EQ(plan_runs(grid, o)[0].state, PlannedRun::State::Changed);
  // So is a config with a key the current code does not have.
  write_record(older + "removed_section:\n  x: 1\n", 0, fp(older_canonical + "removed_section:\n  x: 1\n", 0, world));
  EXPECT_EQ(plan_runs(grid, o)[0].state, PlannedRun::State::Changed);

  // An interrupted run folder from before the key resumes instead of being wiped.
  fs::remove(p.record);
  write(p.run_dir / "fingerprint", old_fp);
  write(p.run_dir / "config.yaml", older);
  write(p.run_dir / "train" / "checkpoints" / "latest.safetensors", "stand-in");
  now = plan_runs(grid, o)[0];
  EXPECT_EQ(now.state, PlannedRun::State::Resumable);
  EXPECT_EQ(now.existing_fingerprint, old_fp);
  write(p.run_dir / "fingerprint", "00000000deadbeef");
  EXPECT_EQ(plan_runs(grid, o)[0].state, PlannedRun::State::Pending);
}

// The records committed to the repository are of the grid as it is now: none counts as changed, so that a
// change of the code that alters a cell's config (or a new config key that the check above misses) shows here.
// Every shipped grid file loads (its cells' configs, tables and claims, claims across grids included), and every
// committed record of it is of the grid as it is now (no cell's config changed under its records).
// One typed record, written and read by the same code: every committed record reads into it and writes back
// to the same JSON, key for key and value for value.
TEST(RunRecord, EveryCommittedRecordRoundTrips) {
  const fs::path root = fs::path(CVTOCC_SOURCE_DIR) / "experiments" / "records";
  int n = 0;
  for (const auto& e : fs::recursive_directory_iterator(root)) {
    if (!e.is_regular_file() || e.path().extension() != ".json") continue;
    ++n;
    const auto file = nlohmann::json::parse(read_text_file(e.path()));
    const RunRecord rec = read_run_record(e.path());
    EXPECT_EQ(run_record_json(rec), file) << e.path();
    // And the derived metrics come back from a record written by write_run_record.
    RunRecord copy = rec;
    copy.file = test::temp_dir() / "copy.json";
    write_run_record(copy);
    EXPECT_EQ(read_run_record(copy.file).metrics.size(), rec.metrics.size()) << e.path();
  }
  EXPECT_GT(n, 80);
}

TEST(Runner, CommittedRecordsMatchTheShippedGrids) {
  const fs::path root = CVTOCC_SOURCE_DIR;
  int grids = 0;
  for (const auto& entry : fs::directory_iterator(root / "experiments")) {
    if (entry.path().extension() != ".yaml") continue;
    ++grids;
    const auto grid = load_grid_spec(entry.path());
    for (const auto& t : grid.tiers) {
      RunnerOptions o;
      o.tier = t.name;
      o.runs_dir = test::temp_dir() / "runs";
      o.records_dir = root / "experiments" / "records" / grid.name;
      int done = 0;
      for (const auto& r : plan_runs(grid, o)) {
        EXPECT_NE(r.state, PlannedRun::State::Changed) << r.record;
        done += r.state == PlannedRun::State::Done;
      }
      if (fs::exists(o.records_dir / t.name)) EXPECT_GT(done, 0) << grid.name << " " << t.name;
    }
  }
  EXPECT_GE(grids, 4);  // paper, demo, parallax, long
}
