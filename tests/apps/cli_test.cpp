// The cvtocc binary as a user meets it: help, version, usage errors (exit 2), input errors (exit 1, one line).
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <fstream>
#include <sstream>

#include <gtest/gtest.h>

#include "../test_util.h"

namespace {

struct Result {
  int code = -1;
  std::string out, err;
};

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

Result run(const std::string& args) {
  static int call = 0;
  const auto dir = std::filesystem::path(CVTOCC_TEST_TMP) / ("cli-run-" + std::to_string(::getpid()) + "-" +
                                                             std::to_string(call++));
  std::filesystem::create_directories(dir);
  const std::string cmd = std::string(CVTOCC_BINARY) + " " + args + " >" + (dir / "out").string() + " 2>" +
                          (dir / "err").string() + " </dev/null";
  const int status = std::system(cmd.c_str());
  Result r;
  r.code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  r.out = slurp(dir / "out");
  r.err = slurp(dir / "err");
  std::filesystem::remove_all(dir);
  return r;
}

int count_lines(const std::string& s) {
  int n = 0;
  for (char c : s) n += c == '\n';
  return n;
}

TEST(Cli, HelpListsGlobalFlagsWithDefaults) {
  const Result r = run("--help");
  EXPECT_EQ(r.code, 0) << r.err;
  for (const char* s : {"--threads", "--log-level", "--seed", "--version", "config", "=info", "--threads INT:INT in [0, 1024]=0", "--seed UINT=0"}) {
    EXPECT_NE(r.out.find(s), std::string::npos) << s << "\n" << r.out;
  }
}

// Every numeric option is bounded where it is parsed: a value out of range is a usage error (exit 2) in one line
// naming the option and the range, and nothing is written (issue 36: values that crashed inside a library,
// forked without bound or did nothing and exited 0).
TEST(Cli, NumericOptionsOutOfRangeAreOneLineNamingTheRange) {
  const std::string tmp = std::string(CVTOCC_TEST_TMP) + "/cli-ranges";
  const std::string tiny = std::string(CVTOCC_SOURCE_DIR) + "/configs/tiny/cvtocc.yaml";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"--threads 100000 config", "--threads: must be in [0, 1024], got 100000"},
      {"train --config " + tiny + " --data " + tmp + " --work-dir " + tmp + "/w --nproc 0", "--nproc: must be in [1, 256], got 0"},
      {"train --config " + tiny + " --data " + tmp + " --work-dir " + tmp + "/w --nproc 100000", "--nproc: must be in [1, 256]"},
      {"train --config " + tiny + " --data " + tmp + " --work-dir " + tmp + "/w --dist-timeout 1e300", "--dist-timeout: must be in"},
      {"train --config " + tiny + " --data " + tmp + " --work-dir " + tmp + "/w --abort-after-step -1", "--abort-after-step: must be >= 0"},
      {"eval --config " + tiny + " --data " + tmp + " --ckpt x --out " + tmp + "/e --decision-sweep 0,nan", "--decision-sweep: expected a number, got 'nan'"},
      {"eval --config " + tiny + " --data " + tmp + " --ckpt x --out " + tmp + "/e --decision-sweep 0,1e9", "--decision-sweep: must be in [-100, 100]"},
      {"bench synth --preset tiny --frames 0", "--frames: must be in [1, 100000], got 0"},
      {"bench cost-volume --preset tiny --repeat -2", "--repeat: must be in [1, 1000], got -2"},
      {"render --data " + tmp + " --out " + tmp + "/r --frame -4", "--frame: must be >= 0, got -4"},
      {"render --data " + tmp + " --out " + tmp + "/r --scale 100000", "--scale: must be in [0, 64], got 100000"},
      {"experiment parallax --config " + tiny + " --ranges 0", "--ranges: must be in [0.1, 1000], got 0"},
      {"experiment parallax --config " + tiny + " --speeds -1", "--speeds: must be in [0, 100], got -1"},
      {"--cpu-block-cache -1 config", "--cpu-block-cache"},
  };
  for (const auto& [args, want] : cases) {
    const Result r = run(args);
    EXPECT_EQ(r.code, 2) << args << "\n" << r.err;
    EXPECT_EQ(count_lines(r.err), 1) << args << "\n" << r.err;
    EXPECT_NE(r.err.find("cvtocc: error: " + want), std::string::npos) << args << "\n" << r.err;
  }
  EXPECT_FALSE(std::filesystem::exists(tmp)) << "a refused command wrote its output";
}

// At the default log level an input error is the last line, after a short summary (not the resolved config).
TEST(Cli, ATrainingInputErrorIsTheLastLineAtTheDefaultLogLevel) {
  const std::string work = std::string(CVTOCC_TEST_TMP) + "/cli-train-bad-data";
  const Result r = run("train --config " + std::string(CVTOCC_SOURCE_DIR) +
                       "/configs/tiny/cvtocc.yaml --data /nonexistent/data --work-dir " + work);
  EXPECT_EQ(r.code, 1);
  EXPECT_LE(count_lines(r.err), 3) << r.err;
  const auto last = r.err.rfind("cvtocc: error: ");
  ASSERT_NE(last, std::string::npos) << r.err;
  EXPECT_EQ(count_lines(r.err.substr(last)), 1) << r.err;
  EXPECT_NE(r.err.find("/nonexistent/data"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(work));
}

// "(2 here)": the core count of the machine that printed it.
std::string without_core_count(std::string s) {
  const std::string key = "all cores (";
  const auto at = s.find(key);
  if (at == std::string::npos) return s;
  const auto end = s.find(" here)", at);
  if (end != std::string::npos) s.replace(at + key.size(), end - at - key.size(), "N");
  return s;
}

// The README's `--help` block is what the binary prints (the core count aside), so the front page cannot go stale.
TEST(Cli, TheReadmesHelpBlockIsTheBinarysHelp) {
  const std::string readme = slurp(std::filesystem::path(CVTOCC_SOURCE_DIR) / "README.md");
  const std::string start = "```text\n$ ./build/cvtocc --help\n";
  const auto at = readme.find(start);
  ASSERT_NE(at, std::string::npos) << "README.md has no block starting with " << start;
  const auto end = readme.find("```", at + start.size());
  ASSERT_NE(end, std::string::npos);
  auto trim = [](std::string t) {
    while (!t.empty() && (t.back() == '\n' || t.back() == ' ')) t.pop_back();
    return t;
  };
  const Result r = run("--help");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(without_core_count(trim(readme.substr(at + start.size(), end - at - start.size()))),
            without_core_count(trim(r.out)))
      << "README.md's --help block differs from `cvtocc --help`: paste the binary's output into it";
}

TEST(Cli, VersionReportsTheBuild) {
  const Result r = run("--threads 1 --version");
  EXPECT_EQ(r.code, 0) << r.err;
  for (const char* s : {"cvtocc 0.", "commit", "LibTorch: ", "CUDA available: ", "threads: 1 of", "BLAS: "}) {
    EXPECT_NE(r.out.find(s), std::string::npos) << s << "\n" << r.out;
  }
}

TEST(Cli, UsageErrorsExitWithTwo) {
  for (const char* args : {"", "no-such-command", "--threads -1 config", "--threads x config", "config --bogus",
                           "--log-level loud config", "config --set novalue", "config --set grid.voxel_size="}) {
    const Result r = run(args);
    EXPECT_EQ(r.code, 2) << "args: '" << args << "'\n" << r.err;
    EXPECT_NE(r.err.find("cvtocc: error:"), std::string::npos) << args << "\n" << r.err;
  }
}

TEST(Cli, InputErrorsAreOneLineAndExitOne) {
  Result r = run("config --set grid.nope=1");
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(count_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("--set: unknown key 'grid.nope'"), std::string::npos) << r.err;
  r = run("config --config /nonexistent/cfg.yaml");
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(r.err, "cvtocc: error: /nonexistent/cfg.yaml: config file not found\n");
}

// Found by hand (issue 18's bad inputs): CLI11's range checks printed their open upper bound as a 309-digit
// number; a negative scene count ran with the preset's; std::filesystem's messages came through raw.
TEST(Cli, NumericAndFilesystemErrorsAreOurOneLine) {
  Result r = run("--threads -5 config");
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(r.err, "cvtocc: error: --threads: must be in [0, 1024], got -5 (see cvtocc --help)\n");
  r = run("synth --preset tiny --scenes -3 --out " + std::string(CVTOCC_TEST_TMP) + "/never");
  EXPECT_EQ(r.code, 2);
  EXPECT_EQ(r.err, "cvtocc: error: --scenes: must be >= 0, got -3 (see cvtocc --help)\n");
  EXPECT_FALSE(std::filesystem::exists(std::string(CVTOCC_TEST_TMP) + "/never"));
  r = run("bench train --config " + std::string(CVTOCC_SOURCE_DIR) + "/configs/tiny/cvtocc.yaml --steps 0");
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("--steps: must be >= 1, got 0"), std::string::npos) << r.err;
  r = run("synth --preset tiny --scenes 1 --frames 2 --out /proc/cvtocc-cannot-be-here");
  EXPECT_EQ(r.code, 1);
  // (the progress bar's first line may come before it)
  const auto line = r.err.find("cvtocc: error:");
  ASSERT_NE(line, std::string::npos) << r.err;
  EXPECT_EQ(count_lines(r.err.substr(line)), 1) << r.err;
  EXPECT_EQ(r.err.find("filesystem error"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("cvtocc: error: /proc/"), std::string::npos) << r.err;
  // The writer's lock beside the folder is the first thing it creates.
  EXPECT_NE(r.err.find("cvtocc: error: /proc/cvtocc-cannot-be-here: cannot create the lock file "), std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find(" (No such file or directory)"), std::string::npos) << r.err;
}

TEST(Cli, ConfigPrintsAndWritesTheResolvedConfig) {
  const auto dir = cvtocc::test::temp_dir();
  const auto out = dir / "resolved.yaml";
  const Result r = run("config --set 'grid.voxel_size=[0.8, 0.8, 0.8]' --out " + out.string());
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("voxel_size: [0.8, 0.8, 0.8]"), std::string::npos) << r.out;
  EXPECT_EQ(slurp(out), r.out);
  const Result again = run("config --no-docs --config " + out.string());
  EXPECT_EQ(again.code, 0) << again.err;
  EXPECT_NE(again.out.find("voxel_size: [0.8, 0.8, 0.8]\n"), std::string::npos) << again.out;
  EXPECT_EQ(again.out.find('#'), std::string::npos);
}

TEST(Cli, InspectDataReportsAndChecks) {
  Result r = run("inspect-data");
  EXPECT_EQ(r.code, 2) << r.err;  // --data is required
  r = run("inspect-data --data /nonexistent/ds");
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(r.err, "cvtocc: error: /nonexistent/ds: no such dataset folder or manifest file\n");
  r = run("inspect-data --data /tmp");
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(r.err, "cvtocc: error: /tmp/manifest.json: no dataset manifest here\n");
}

TEST(Cli, SynthWritesADatasetThatInspectDataAccepts) {
  const auto dir = cvtocc::test::temp_dir();
  Result r = run("synth --preset kitti --out " + (dir / "x").string());
  EXPECT_EQ(r.code, 2) << r.err;
  r = run("--seed 3 synth --preset tiny --scenes 2 --frames 2 --out " + (dir / "ds").string());
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("2 scenes x 2 frames"), std::string::npos) << r.out;
  r = run("inspect-data --check --data " + (dir / "ds").string());
  EXPECT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("dataset: synthetic-tiny"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("split val: 1 scenes, 2 frames"), std::string::npos) << r.out;
  // Refuses to overwrite without --force.
  r = run("synth --preset tiny --scenes 1 --frames 1 --out " + (dir / "ds").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("pass --force"), std::string::npos) << r.err;
  // A damaged label file is found by --check, named, and exits 1.
  std::ofstream(dir / "ds/labels/000/001_04.npz") << "garbage";
  r = run("inspect-data --check --no-labels --data " + (dir / "ds").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.out.find("001_04.npz: not a ZIP archive"), std::string::npos) << r.out;
  EXPECT_NE(r.err.find("1 problem(s) found by --check"), std::string::npos) << r.err;
}

TEST(Cli, ViewWritesAWholeFolderOrNothing) {
  const auto dir = cvtocc::test::temp_dir();
  const auto ds = (dir / "ds").string(), out = (dir / "viewer").string();
  ASSERT_EQ(run("synth --preset tiny --scenes 2 --frames 2 --out " + ds).code, 0);
  Result r = run("view --data " + ds + " --out " + out);
  if (r.code == 2 && r.err.find("no three.js") != std::string::npos) GTEST_SKIP() << r.err;
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("scene 001, 2 frames"), std::string::npos) << r.out;
  for (const char* f : {"index.html", "viewer.js", "viewer.css", "three.min.js", "LICENSE.three.txt", "data.js"}) {
    EXPECT_TRUE(std::filesystem::exists(dir / "viewer" / f)) << f;
  }
  for (const char* f : {"index.html", "viewer.js", "viewer.css"}) {  // the page as in the sources, byte for byte
    EXPECT_EQ(slurp(dir / "viewer" / f), slurp(std::filesystem::path(CVTOCC_SOURCE_DIR) / "src/cvtocc/viz/web" / f)) << f;
  }
  const std::string data = slurp(dir / "viewer" / "data.js");
  EXPECT_NE(data.find("\"format\":\"cvtocc-viewer\""), std::string::npos);
  EXPECT_NE(data.find("\"pred\":null"), std::string::npos);  // ground truth only
  EXPECT_TRUE(std::filesystem::exists(dir / "viewer" / "images" / "0_FRONT.png"));
  // An existing folder is kept unless --force.
  r = run("view --data " + ds + " --out " + out);
  EXPECT_EQ(r.code, 2);
  EXPECT_NE(r.err.find("exists (give --force"), std::string::npos) << r.err;
  // A missing prediction file: one line naming it, and no folder at all.
  std::filesystem::create_directories(dir / "pred");
  r = run("view --data " + ds + " --pred-dir " + (dir / "pred").string() + " --out " + (dir / "v2").string());
  EXPECT_EQ(r.code, 1);
  EXPECT_EQ(count_lines(r.err), 1) << r.err;
  EXPECT_NE(r.err.find((dir / "pred" / "001" / "000.npz").string()), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "v2"));
  // --force replaces the folder as a whole.
  r = run("view --data " + ds + " --frames 1 --no-images --force --out " + out);
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "viewer" / "images" / "0_FRONT.png"));
}

TEST(Cli, BenchRayIouReportsFramesPerSecond) {
  const auto dir = cvtocc::test::temp_dir();
  const auto ds = (dir / "ds").string();
  ASSERT_EQ(run("synth --preset tiny --scenes 2 --frames 3 --out " + ds).code, 0);
  const auto json = dir / "bench.json";
  Result r = run("bench rayiou --data " + ds + " --json " + json.string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("bench rayiou: 3 frames of val (grid 50 x 50 x 8)"), std::string::npos) << r.out;
  EXPECT_NE(slurp(json).find("\"frames_per_second\""), std::string::npos);
}

TEST(Cli, SynthValScenesDefaultToThePresetsOwnWithItsSceneCountAndAThirdOtherwise) {
  const auto dir = cvtocc::test::temp_dir();
  // The tiny preset (the demo's data): 32 scenes, the last 8 val.
  Result r = run("synth --preset tiny --frames 1 --out " + (dir / "preset").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("32 scenes x 1 frames"), std::string::npos) << r.out;
  r = run("inspect-data --data " + (dir / "preset").string());
  EXPECT_NE(r.out.find("split train: 24 scenes, 24 frames"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("split val: 8 scenes, 8 frames"), std::string::npos) << r.out;
  // Another scene count: a third are val (the preset's 8 would not fit in 6).
  r = run("synth --preset tiny --scenes 6 --frames 1 --out " + (dir / "six").string());
  ASSERT_EQ(r.code, 0) << r.err;
  r = run("inspect-data --data " + (dir / "six").string());
  EXPECT_NE(r.out.find("split train: 4 scenes, 4 frames"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("split val: 2 scenes, 2 frames"), std::string::npos) << r.out;
  // --val-scenes wins over both.
  r = run("synth --preset tiny --scenes 6 --val-scenes 3 --frames 1 --out " + (dir / "three").string());
  ASSERT_EQ(r.code, 0) << r.err;
  r = run("inspect-data --data " + (dir / "three").string());
  EXPECT_NE(r.out.find("split val: 3 scenes, 3 frames"), std::string::npos) << r.out;
}

TEST(Cli, BenchModelTimesEveryStageOfTheForwardPass) {
  const auto dir = cvtocc::test::temp_dir();
  const Result r = run("bench model --config " + std::string(CVTOCC_SOURCE_DIR) +
                       "/configs/tiny/bevformer.yaml --iters 1 --json " + (dir / "m.json").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("fusion temporal_self_attention"), std::string::npos) << r.out;
  // Every stage measured (not the 1e300 that stands for "not seen").
  for (const char* name : {"backbone+neck", "encoder", "temporal_fusion", "decoder", "total"}) {
    const auto at = r.out.find(std::string("  ") + name + " ");
    ASSERT_NE(at, std::string::npos) << name << "\n" << r.out;
    const double s = std::stod(r.out.substr(at + 2 + std::string(name).size()));
    EXPECT_GE(s, 0.0) << name;
    EXPECT_LT(s, 1e6) << name;
  }
  EXPECT_NE(slurp(dir / "m.json").find("\"temporal_fusion\""), std::string::npos);
}

// SOLOFusion (spec §3.12): the paper config builds with its parameter count (docs/solofusion.md: 85,013,866 before
// the stereo neck's final_conv and 4 x 64 deblocks, +7,492,224, and the BEV neck's four inputs, −30,720), and bench model
// times its own stages with a full streaming history.
TEST(Cli, SoloFusionPaperConfigBuildsWithItsParameterCount) {
  const Result r = run("inspect-model --config " + std::string(CVTOCC_SOURCE_DIR) + "/configs/solofusion_waymo.yaml");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("parameters: 92475370 (92147626 trainable)"), std::string::npos) << r.out;
  for (const char* stage : {"view_transformer", "stereo", "temporal_fusion", "bev_encoder", "decoder"}) {
    EXPECT_NE(r.out.find(std::string("\n") + stage + " "), std::string::npos) << stage;
  }
}

TEST(Cli, BenchModelTimesSoloFusionsStages) {
  const Result r = run("bench model --config " + std::string(CVTOCC_SOURCE_DIR) + "/configs/tiny/solofusion.yaml --iters 1");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("solofusion, 30 history frames (6 fused)"), std::string::npos) << r.out;
  for (const char* name : {"backbone+neck", "depth+stereo", "view_transformer", "temporal_fusion", "bev_encoder",
                           "decoder", "total"}) {
    EXPECT_NE(r.out.find(std::string("  ") + name + " "), std::string::npos) << name << "\n" << r.out;
  }
}

// --profile adds the per-layer table: every named range of the tiny CVT-Occ's forward, with its MACs.
TEST(Cli, BenchModelProfileListsEveryLayerWithItsArithmetic) {
  const Result r = run("bench model --config " + std::string(CVTOCC_SOURCE_DIR) +
                       "/configs/tiny/cvtocc.yaml --iters 1 --profile 3");
  ASSERT_EQ(r.code, 0) << r.err;
  const auto table = r.out.find("per layer");
  ASSERT_NE(table, std::string::npos) << r.out;
  size_t previous = table;
  for (const char* name : {"img_backbone.stem", "img_backbone.layer1", "img_backbone.layer4", "img_neck",
                           "encoder.layers.0", "encoder.layers.1", "temporal_net.conv_head", "temporal_net.layer1",
                           "temporal_net.layer3", "temporal_net.conv_back", "decoder"}) {
    const auto at = r.out.find(std::string("  ") + name + " ", table);
    ASSERT_NE(at, std::string::npos) << name << "\n" << r.out;
    EXPECT_GT(at, previous) << name << ": not in the forward's order";
    previous = at;
    // calls, total s, MMAC, GFLOP/s: one call, and a positive MAC count
    std::istringstream row(r.out.substr(at + 2 + std::string(name).size()));
    double calls = 0, seconds = 0, mmac = 0;
    row >> calls >> seconds >> mmac;
    EXPECT_EQ(calls, 1.0) << name;
    EXPECT_GE(seconds, 0.0) << name;
    EXPECT_GT(mmac, 0.0) << name;
  }
}

TEST(Cli, BenchTrainSplitsTheStepAndComparesThePlainPaths) {
  // A generated dataset of 3 short scenes; one profiled step per mode, the plain paths first.
  const auto dir = cvtocc::test::temp_dir();
  const Result r = run("bench train --config " + std::string(CVTOCC_SOURCE_DIR) +
                       "/configs/tiny/cvtocc.yaml --frames 4 --steps 2 --warmup 0 --compare --profile 5 --json " +
                       (dir / "t.json").string());
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("fusion cost_volume"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("all, plain paths"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("fast / plain step time"), std::string::npos) << r.out;
  // The profile names ATen ops and autograd nodes.
  EXPECT_NE(r.out.find("aten::"), std::string::npos) << r.out;
  const std::string json = slurp(dir / "t.json");
  for (const char* key : {"\"plain_paths\"", "\"history\"", "\"backward\"", "\"ops\"", "\"self_seconds\""}) {
    EXPECT_NE(json.find(key), std::string::npos) << key;
  }
  // A dataset whose grid does not match the config is refused with the manifest named.
  const Result bad = run("bench train --config " + std::string(CVTOCC_SOURCE_DIR) +
                         "/configs/cvtocc_waymo.yaml --frames 4 --steps 1");
  EXPECT_NE(bad.code, 0);
  EXPECT_NE(bad.err.find("manifest"), std::string::npos) << bad.err;
}

TEST(Cli, BenchSynthReportsFramesPerSecond) {
  const auto dir = cvtocc::test::temp_dir();
  const Result r = run("bench synth --preset tiny --frames 2 --json " + (dir / "b.json").string());
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("frames/s"), std::string::npos) << r.out;
  EXPECT_NE(slurp(dir / "b.json").find("\"frames_per_second\""), std::string::npos);
  EXPECT_EQ(run("bench").code, 2);
}

}  // namespace
