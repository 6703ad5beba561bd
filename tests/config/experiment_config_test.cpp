#include "cvtocc/config/experiment_config.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include "cvtocc/core/error.h"
#include "cvtocc/models/occupancy_network.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

TEST(ExperimentConfig, DefaultsAreTheOcc3dGrid) {
  const auto cfg = load_experiment_config("");
  const VoxelGrid grid(cfg.grid);
  EXPECT_EQ(grid.dims(), (std::array<int64_t, 3>{200, 200, 16}));
}

TEST(ExperimentConfig, FileAndOverrides) {
  const auto dir = test::temp_dir();
  std::ofstream(dir / "coarse.yaml") << "grid:\n  voxel_size: [1.6, 1.6, 0.8]\n";
  const auto cfg = load_experiment_config(dir / "coarse.yaml", {"grid.point_cloud_range=[-40,-40,-1,40,40,5.4]"});
  EXPECT_EQ(VoxelGrid(cfg.grid).dims(), (std::array<int64_t, 3>{50, 50, 8}));
  const std::string yaml = experiment_config_yaml(cfg);
  EXPECT_NE(yaml.find("voxel_size: [1.6, 1.6, 0.8]"), std::string::npos) << yaml;
  std::ofstream(dir / "resolved.yaml") << yaml;
  const auto back = load_experiment_config(dir / "resolved.yaml");
  EXPECT_EQ(experiment_config_yaml(back), yaml);
}

TEST(ExperimentConfig, GridThatDoesNotDivideNamesTheKey) {
  const auto dir = test::temp_dir();
  std::ofstream(dir / "bad.yaml") << "grid:\n  voxel_size: [0.3, 0.4, 0.4]\n";
  const std::string msg = test::error_message([&] { load_experiment_config(dir / "bad.yaml"); });
  EXPECT_NE(msg.find("bad.yaml: grid.voxel_size: each voxel size must divide"), std::string::npos) << msg;
}

// The rules that join sections are the config's own, checked where it is loaded (not first by the trainer).
TEST(ExperimentConfig, StreamingGoesWithSoloFusionOnly) {
  const std::string root = std::string(CVTOCC_SOURCE_DIR) + "/configs/tiny/";
  std::string msg = test::error_message([&] {
    load_experiment_config(root + "solofusion.yaml", {"data.temporal.policy=normal"});
  });
  EXPECT_NE(msg.find("solofusion.yaml: data.temporal.policy: streaming goes with model.type solofusion"),
            std::string::npos) << msg;
  msg = test::error_message([&] { load_experiment_config(root + "cvtocc.yaml", {"data.temporal.policy=streaming"}); });
  EXPECT_NE(msg.find("data.temporal.policy: streaming goes with"), std::string::npos) << msg;
  msg = test::error_message([&] { load_experiment_config(root + "solofusion.yaml", {"train.samples_per_step=2"}); });
  EXPECT_NE(msg.find("train.samples_per_step: 2 must divide data.temporal.streams (1)"), std::string::npos) << msg;
  // With streams, a step may take one frame of each of several (a divisor of the streams).
  EXPECT_EQ(load_experiment_config(root + "solofusion.yaml", {"data.temporal.streams=4", "train.samples_per_step=2"})
                .train.samples_per_step,
            2);
}

// A resolved config as runs save it parses back to the same config; text that lacks a key gives its default.
TEST(ExperimentConfig, ParsesResolvedTextAndDefaultsMissingKeys) {
  auto cfg = load_experiment_config("", {"eval.range_split=0.25"});
  const std::string yaml = experiment_config_yaml(cfg);
  EXPECT_EQ(experiment_config_yaml(parse_experiment_config(yaml, "resolved")), yaml);
  const auto at = yaml.find("  logit_adjustment:");
  ASSERT_NE(at, std::string::npos) << yaml;
  std::string older = yaml;
  older.erase(at, yaml.find('\n', at) + 1 - at);
  const auto back = parse_experiment_config(older, "older");
  EXPECT_EQ(back.eval.logit_adjustment, 0.0);
  EXPECT_EQ(back.eval.range_split, 0.25);
  const auto msg = test::error_message([&] { parse_experiment_config("eval:\n  no_such_key: 1\n", "rec.json"); });
  EXPECT_NE(msg.find("rec.json"), std::string::npos) << msg;
  EXPECT_NE(msg.find("no_such_key"), std::string::npos) << msg;
}

// Configs written before model.type (every record of 2026-12-23 and earlier) read as the network they built: a
// whole written SOLOFusion config (model.fusion.kind solofusion beside both networks' keys) as model.type
// solofusion without the BEVFormer keys, a BEVFormer one without its `solofusion` section. Anything else is read
// strictly: the old spelling in a file of one's own is refused with the new one, a stray section as any unknown key.
TEST(ExperimentConfig, ConfigsWrittenBeforeTheModelTypeReadAsTheirNetwork) {
  const std::string root = std::string(CVTOCC_SOURCE_DIR);
  const auto record_config = [&](const std::string& record) {
    std::ifstream in(root + "/experiments/records/" + record);
    return nlohmann::json::parse(in).at("config_yaml").get<std::string>();
  };
  const std::string solo_written = record_config("paper/full/solofusion/seed_0.json");
  ASSERT_NE(solo_written.find("kind: solofusion"), std::string::npos);
  ASSERT_EQ(solo_written.find("type: solofusion"), std::string::npos);  // written before the key
  const auto solo = parse_experiment_config(solo_written, "solofusion record");
  EXPECT_EQ(solo.model.type, ModelType::SoloFusion);
  const auto now = load_experiment_config(root + "/configs/experiment/solofusion.yaml");
  EXPECT_EQ(experiment_config_yaml(solo, false), experiment_config_yaml(now, false));
  EXPECT_EQ(experiment_config_yaml(solo, false).find("neck:"), std::string::npos);

  // The same writer's BEVFormer form (a record made after SOLOFusion existed carries its section too).
  const std::string cvt_written = record_config("long/full/cvtocc/seed_0.json");
  ASSERT_NE(cvt_written.find("solofusion:"), std::string::npos);
  const auto cvt = parse_experiment_config(cvt_written, "cvtocc record");
  EXPECT_EQ(cvt.model.type, ModelType::BevFormer);
  EXPECT_EQ(experiment_config_yaml(cvt, false).find("solofusion:"), std::string::npos);

  const auto dir = test::temp_dir();
  std::ofstream(dir / "old.yaml") << "_base_: " << root << "/configs/experiment/bevformer_wotsa.yaml\n"
                                  << "model:\n  fusion:\n    kind: solofusion\n";
  std::string msg = test::error_message([&] { load_experiment_config(dir / "old.yaml"); });
  EXPECT_NE(msg.find("old.yaml: model.fusion.kind: solofusion is its own network now: model.type: solofusion"),
            std::string::npos) << msg;
  msg = test::error_message([&] {
    load_experiment_config(root + "/configs/tiny/cvtocc.yaml", {"model.solofusion.history_length=5"});
  });
  EXPECT_NE(msg.find("model.solofusion"), std::string::npos) << msg;
  msg = test::error_message([&] { load_experiment_config(root + "/configs/tiny/solofusion.yaml", {"model.neck.num_outs=3"}); });
  EXPECT_NE(msg.find("model.neck"), std::string::npos) << msg;
}

// eval.logit_adjustment τ gives offsets τ · log w; τ = 0 or no weights gives none; bad values are refused.
TEST(ExperimentConfig, LogitAdjustmentOffsets) {
  const std::vector<double> w = {1.0, 2.0, 4.0};
  const auto off = logit_adjustment_offsets(w, 0.5, 3, "m.json");
  ASSERT_EQ(off.size(), 3u);
  EXPECT_DOUBLE_EQ(off[0], 0.0);
  EXPECT_DOUBLE_EQ(off[1], 0.5 * std::log(2.0));
  EXPECT_DOUBLE_EQ(off[2], 0.5 * std::log(4.0));
  EXPECT_TRUE(logit_adjustment_offsets(w, 0.0, 3, "m.json").empty());
  EXPECT_TRUE(logit_adjustment_offsets({}, 1.0, 3, "m.json").empty());
  auto msg = test::error_message([&] { logit_adjustment_offsets(w, 1.0, 4, "m.json"); });
  EXPECT_NE(msg.find("m.json: eval.logit_adjustment needs one class weight per class"), std::string::npos) << msg;
  msg = test::error_message([&] { logit_adjustment_offsets({1.0, 0.0, 2.0}, 1.0, 3, "m.json"); });
  EXPECT_NE(msg.find("positive finite"), std::string::npos) << msg;
  for (const char* bad : {"eval.logit_adjustment=-1", "eval.logit_adjustment=.nan", "eval.logit_adjustment=11"}) {
    msg = test::error_message([&] { load_experiment_config("", {bad}); });
    EXPECT_NE(msg.find("logit_adjustment"), std::string::npos) << bad << ": " << msg;
  }
}

// Loss options out of their range are refused where they are read, naming the key (they used to train on).
TEST(ExperimentConfig, LossOptionsOutOfRangeAreRefused) {
  const std::pair<const char*, const char*> cases[] = {
      {"loss.top_weight=-1", "--set: loss.top_weight: must be non-negative"},
      {"loss.focal_gamma=-2", "--set: loss.focal_gamma: must be non-negative"},
      {"loss.focal_alpha=1.5", "--set: loss.focal_alpha: must be in [0, 1]"},
      {"loss.class_weights=[1, -0.5, 1]", "--set: loss.class_weights: must be non-negative"},
      {"loss.refine_weight=.inf", "--set: loss.refine_weight: expected a finite number, got '.inf'"},
      {"train.optimizer.lr=.nan", "--set: train.optimizer.lr: expected a finite number, got '.nan'"},
  };
  for (const auto& c : cases) {
    const std::string set = c.first;  // a plain variable: C++17 lambdas cannot capture structured bindings
    EXPECT_EQ(test::error_message([&] { load_experiment_config("", {set}); }), c.second) << set;
  }
  EXPECT_NO_THROW(load_experiment_config("", {"loss.top_weight=0", "loss.focal_alpha=1", "loss.class_weights=[]"}));
}

// Every config the repository ships loads, validates, survives the round trip through its resolved text, and
// builds its network; the paper configs' fusion modules have the official parameter counts (spec §6).
TEST(ExperimentConfig, EveryShippedConfigLoadsAndBuildsItsNetwork) {
  namespace fs = std::filesystem;
  std::vector<fs::path> files;
  for (const auto& e : fs::recursive_directory_iterator(fs::path(CVTOCC_SOURCE_DIR) / "configs")) {
    if (e.path().extension() == ".yaml") files.push_back(e.path());
  }
  std::sort(files.begin(), files.end());
  ASSERT_GE(files.size(), 16u);
  // Parameters under the fusion module's prefix, by config (the official CostVolume and ConcatConv).
  const std::map<std::string, std::pair<std::string, int64_t>> official = {
      {"cvtocc_waymo.yaml", {"pts_bbox_head.transformer.costvolume.resnet.", 2545636}},
      {"warp_concat_waymo.yaml", {"pts_bbox_head.transformer.concatconv.resnet.", 10880}},
  };
  int checked = 0;
  for (const auto& f : files) {
    SCOPED_TRACE(f.string());
    ExperimentConfig cfg;
    ASSERT_NO_THROW(cfg = load_experiment_config(f));
    const std::string yaml = experiment_config_yaml(cfg);
    EXPECT_EQ(experiment_config_yaml(parse_experiment_config(yaml, f.string())), yaml);
    const OccupancyModel net = make_occupancy_model(cfg.model, cfg.grid);
    const auto it = official.find(f.filename().string());
    if (it == official.end()) continue;
    int64_t n = 0;
    for (const auto& p : net->named_parameters()) {
      if (p.key().rfind(it->second.first, 0) == 0) n += p.value().numel();
    }
    EXPECT_EQ(n, it->second.second);
    ++checked;
  }
  EXPECT_EQ(checked, 2);
}

}  // namespace
}  // namespace cvtocc
