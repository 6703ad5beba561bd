#include <cmath>

#include <gtest/gtest.h>
#include <torch/torch.h>

#include "../test_util.h"
#include "cvtocc/core/atomic_file.h"
#include "cvtocc/core/error.h"
#include "cvtocc/data/npy.h"
#include "cvtocc/data/occ_labels.h"
#include "cvtocc/geometry/voxel_grid.h"
#include "cvtocc/eval/class_prior.h"
#include "cvtocc/eval/confusion_matrix.h"
#include "cvtocc/eval/evaluate.h"
#include "cvtocc/eval/occupancy_evaluator.h"
#include "cvtocc/eval/occupancy_metrics.h"
#include "cvtocc/infer/prediction_files.h"

namespace cvtocc {
namespace {

TEST(ConfusionMatrix, CountsMaskedVoxelsRowsGtColumnsPrediction) {
  ConfusionMatrix m(3);
  const auto gt = torch::tensor({0, 0, 1, 2, 2, 2});
  const auto pred = torch::tensor({0, 1, 1, 2, 0, 1});
  const auto mask = torch::tensor({true, true, true, true, true, false});
  m.add(gt, pred, mask);
  const auto expected = torch::tensor({1, 1, 0, 0, 1, 0, 1, 0, 1}, torch::kLong).view({3, 3});
  EXPECT_TRUE(torch::equal(m.counts(), expected));
  EXPECT_EQ(m.total(), 5);
  // IoU_0 = 1 / (2 + 2 − 1), IoU_1 = 1 / (1 + 2 − 1), IoU_2 = 1 / (2 + 1 − 1).
  EXPECT_DOUBLE_EQ(m.iou(0), 1.0 / 3.0);
  EXPECT_DOUBLE_EQ(m.iou(1), 0.5);
  EXPECT_DOUBLE_EQ(m.iou(2), 0.5);
  ConfusionMatrix twice(3);
  twice.merge(m);
  twice.merge(m);
  EXPECT_EQ(twice.total(), 10);
  EXPECT_DOUBLE_EQ(twice.iou(0), m.iou(0));  // a global matrix: ratios of sums
  ConfusionMatrix absent(4);
  absent.add(gt, pred);
  EXPECT_TRUE(std::isnan(absent.iou(3)));
  EXPECT_THROW(absent.add(torch::tensor({5}), torch::tensor({0})), Error);
}

TEST(OccupancyMetrics, WaymoHeadlineLeavesOutFreeAndMotorcycle) {
  const auto waymo = headline_classes(LabelFormat::Occ3dWaymo, 16, 15);
  EXPECT_EQ(waymo.size(), 14u);
  EXPECT_EQ(std::count(waymo.begin(), waymo.end(), 9), 0);
  EXPECT_EQ(std::count(waymo.begin(), waymo.end(), 15), 0);
  EXPECT_EQ(headline_classes(LabelFormat::Occ3dNuscenes, 18, 17).size(), 17u);
  // A diagonal matrix except that motorcycle is always wrong: the headline is 1, the non-free mIoU is not.
  auto counts = torch::eye(16, torch::kLong) * 10;
  counts[9][9] = 0;
  counts[9][0] = 10;
  const auto s = score(ConfusionMatrix::from_counts(counts), LabelFormat::Occ3dWaymo, 15);
  EXPECT_NEAR(s.iou[0], 10.0 / 20.0, 1e-12);
  EXPECT_NEAR(s.miou, (13 + 0.5) / 14.0, 1e-12);
  EXPECT_NEAR(s.miou_nonfree, (13 + 0.5 + 0) / 15.0, 1e-12);
}

TEST(OccupancyMetrics, BinaryMergesEveryNonFreeClass) {
  // 3 classes, free = 2. GT occupied predicted as the other occupied class still counts as occupied.
  const auto counts = torch::tensor({5, 3, 2, 1, 4, 0, 1, 2, 10}, torch::kLong).view({3, 3});
  const auto s = score(ConfusionMatrix::from_counts(counts), LabelFormat::Occ3dNuscenes, 2);
  // occupied: TP 13, GT occupied 15, predicted occupied 16 -> 13 / 18; free: TP 10, 13, 12 -> 10 / 15.
  EXPECT_NEAR(s.occupied_iou, 13.0 / 18.0, 1e-12);
  EXPECT_NEAR(s.free_iou, 10.0 / 15.0, 1e-12);
}

// A small Occ3D-Waymo-style dataset on disk: grid 4 x 2 x 2 over x in [-4, 4], one val scene of 2 frames.
Manifest tiny_manifest(const std::filesystem::path& root) {
  Manifest m;
  m.dataset = "eval-test";
  m.grid.point_cloud_range = {-4, -2, -1, 4, 2, 1};
  m.grid.voxel_size = {2, 2, 1};
  m.classes = occ3d_waymo_classes();
  m.free_label = 15;
  m.root = root;
  m.cameras = {"FRONT"};
  for (const char* name : {"fast", "slow"}) {
    Scene s;
    s.name = name;
    s.split = "val";
    for (int f = 0; f < 2; ++f) {
      Frame fr;
      fr.index = f;
      fr.ego2global = RigidTransform::translation({std::string(name) == "fast" ? 3.0 * f : 0.1 * f, 0, 0});
      fr.label = std::string("labels/") + name + "_" + std::to_string(f) + "_04.npz";
      CameraFrame cam;
      cam.image = "images/unused.png";  // the prediction-file path never reads images
      cam.width = 16;
      cam.height = 8;
      fr.cameras.push_back(cam);
      s.frames.push_back(fr);
    }
    m.scenes.push_back(s);
  }
  return m;
}

torch::Tensor frame_labels() {
  // x index 0..3 (centres −3, −1, 1, 3); road (13) on z = 0, free above, a vehicle (1) at the near front.
  auto sem = torch::full({4, 2, 2}, 15, torch::kUInt8);
  sem.select(2, 0).fill_(13);
  sem[2][0][1] = 1;
  return sem;
}

class EvalOnDisk : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = test::temp_dir();
    manifest = tiny_manifest(dir);
    const auto ones = torch::ones({4, 2, 2}, torch::kBool);
    for (const auto& s : manifest.scenes) {
      for (const auto& f : s.frames) write_occ3d_waymo_labels(manifest.resolve(f.label), frame_labels(), 15, ones, ones, ones);
    }
    save_manifest(manifest, dir);
    cfg.eval.fast_speed_threshold = 1.0;
  }
  std::filesystem::path dir;
  Manifest manifest;
  ExperimentConfig cfg;
};

TEST_F(EvalOnDisk, PerfectPredictionsAndTheSplits) {
  const auto pred = dir / "pred";
  for (const auto& s : manifest.scenes) {
    for (const auto& f : s.frames) {
      auto p = frame_labels();
      if (s.name == "slow") p[0][0][0] = 15;  // one far (|x| = 3) road voxel missed in the slow scene
      write_prediction(prediction_path(pred, s.name, f.index), p);
    }
  }
  EvalOptions o;
  o.data = dir;
  o.out = dir / "report";
  o.pred_dir = pred;
  o.progress_bar = false;
  const auto r = evaluate(cfg, o);
  EXPECT_EQ(r["frames"].get<int64_t>(), 4);
  EXPECT_EQ(r["per_class_iou"]["VEHICLE"].get<double>(), 1.0);
  EXPECT_NEAR(r["per_class_iou"]["ROAD"].get<double>(), 30.0 / 32.0, 1e-12);
  EXPECT_TRUE(r["per_class_iou"]["PEDESTRIAN"].is_null());  // absent: skipped by nanmean
  EXPECT_NEAR(r["miou"].get<double>(), (1.0 + 30.0 / 32.0) / 2.0, 1e-12);
  const auto& sp = r["splits"];
  EXPECT_EQ(sp["range"]["near"]["miou"].get<double>(), 1.0);  // |x| = 1 voxels are all right
  EXPECT_NEAR(sp["range"]["far"]["metres"][1].get<double>(), 4.0, 1e-12);
  EXPECT_EQ(sp["speed"]["fast"]["scenes"].size(), 1u);        // 3 m over 2 frames = 1.5 m per frame
  EXPECT_EQ(sp["speed"]["fast"]["miou"].get<double>(), 1.0);
  EXPECT_LT(sp["speed"]["slow"]["miou"].get<double>(), 1.0);
  EXPECT_TRUE(std::filesystem::exists(dir / "report" / "report.json"));
  const auto md = read_text_file(dir / "report" / "report.md");
  EXPECT_NE(md.find("| mIoU | RayIoU | GENERAL_OBJECT | VEHICLE |"), std::string::npos);
  EXPECT_EQ(md.find("MOTORCYCLE |\n|---"), std::string::npos);  // not a Table 1 column
  EXPECT_NE(md.find("infov"), std::string::npos);                // the mask policy is stated
  // RayIoU beside mIoU: the vehicle is predicted exactly, so every ray that meets it agrees; the missed road
  // voxel costs road some rays.
  const auto& ray = r["ray_iou"];
  EXPECT_GT(ray["rays"].get<int64_t>(), 0);
  EXPECT_EQ(ray["frames"].get<int64_t>(), 4);
  EXPECT_DOUBLE_EQ(ray["per_class"]["VEHICLE"]["rayiou@1"].get<double>(), 1.0);
  EXPECT_LE(ray["per_class"]["ROAD"]["rayiou@1"].get<double>(), 1.0);
  EXPECT_GT(ray["rayiou"].get<double>(), 0.5);
  EXPECT_NE(md.find("| RayIoU | RayIoU@1 | RayIoU@2 | RayIoU@4 |"), std::string::npos);
  // Switched off, the report has the voxel metric only.
  ExperimentConfig off = cfg;
  off.eval.ray_iou.enabled = false;
  o.out = dir / "report_off";
  const auto r_off = evaluate(off, o);
  EXPECT_FALSE(r_off.contains("ray_iou"));
  EXPECT_EQ(r_off["miou"], r["miou"]);
  EXPECT_NE(read_text_file(dir / "report_off" / "report.md").find("| mIoU | GENERAL_OBJECT | VEHICLE |"),
            std::string::npos);
}

// A split sharded by scene over ranks: each rank's evaluator sees its scenes; the sum of their counts, restored
// into one evaluator, gives the report of one evaluator over every scene (what `eval --nproc` relies on).
TEST_F(EvalOnDisk, ShardedCountsSummedGiveTheWholeReport) {
  const VoxelGrid grid(manifest.grid);
  OccupancyEvaluator whole(manifest, cfg.eval, cfg.data.masks), first(manifest, cfg.eval, cfg.data.masks),
      second(manifest, cfg.eval, cfg.data.masks), merged(manifest, cfg.eval, cfg.data.masks);
  for (const auto& s : manifest.scenes) {
    for (const auto& f : s.frames) {
      const auto labels = read_occ_labels(manifest.resolve(f.label), manifest.label_format, grid.dims(), 16, cfg.data.masks);
      auto pred = frame_labels();
      if (s.name == "slow") pred[0][0][0] = 15;
      if (f.index == 1) pred[3][1][0] = 1;  // a second kind of error, in both scenes
      whole.add(s.name, f.index, labels.semantics, labels.valid, pred, labels.infov);
      (s.name == "fast" ? first : second).add(s.name, f.index, labels.semantics, labels.valid, pred, labels.infov);
    }
  }
  auto sum = first.counts_state();
  const auto other = second.counts_state();
  ASSERT_EQ(sum.size(), other.size());
  ASSERT_EQ(sum.size(), whole.counts_state().size());
  for (size_t i = 0; i < sum.size(); ++i) sum[i] += other[i];
  EXPECT_EQ(sum, whole.counts_state());
  merged.restore_counts_state(sum);
  const EvalProvenance from;
  EXPECT_EQ(merged.report(from).dump(), whole.report(from).dump());
  EXPECT_EQ(merged.frames(), 4);
  EXPECT_NE(first.report(from)["miou"], whole.report(from)["miou"]);  // the shards alone differ
  EXPECT_THROW(merged.restore_counts_state(std::vector<int64_t>(3, 0)), Error);
}

TEST_F(EvalOnDisk, BadPredictionFilesNameTheFile) {
  const auto pred = dir / "pred";
  for (const auto& s : manifest.scenes) {
    for (const auto& f : s.frames) write_prediction(prediction_path(pred, s.name, f.index), frame_labels());
  }
  EvalOptions o;
  o.data = dir;
  o.out = dir / "report";
  o.pred_dir = pred;
  o.progress_bar = false;
  const auto bad = prediction_path(pred, "slow", 1);
  save_npz(bad, {{"semantics", torch::zeros({4, 2, 3}, torch::kUInt8)}});  // wrong shape
  EXPECT_NE(test::error_message([&] { evaluate(cfg, o); }).find(bad.string()), std::string::npos);
  save_npz(bad, {{"semantics", torch::full({4, 2, 2}, 40, torch::kUInt8)}});  // label out of range
  EXPECT_NE(test::error_message([&] { evaluate(cfg, o); }).find("outside 0..15"), std::string::npos);
  save_npz(bad, {{"labels", torch::zeros({4, 2, 2}, torch::kUInt8)}});  // wrong key
  EXPECT_NE(test::error_message([&] { evaluate(cfg, o); }).find("no 'semantics'"), std::string::npos);
  write_text_atomically(bad, "not a zip");  // corrupt
  EXPECT_NE(test::error_message([&] { evaluate(cfg, o); }).find(bad.string()), std::string::npos);
  std::filesystem::remove(bad);
  EXPECT_NE(test::error_message([&] { evaluate(cfg, o); }).find("missing prediction file"), std::string::npos);
  EXPECT_FALSE(std::filesystem::exists(dir / "report" / "report.json"));  // nothing half-written
}

TEST_F(EvalOnDisk, ClassPriorPicksTheMostFrequentClassPerLevel) {
  for (auto& s : manifest.scenes) s.split = "train";
  save_manifest(manifest, dir);
  const auto prior = fit_class_prior(manifest, "train", cfg.data.masks);
  EXPECT_EQ(prior, (std::vector<int64_t>{13, 15}));
  EXPECT_EQ(write_class_prior_predictions(manifest, "train", prior, dir / "prior"), 4);
  const auto p = read_prediction(prediction_path(dir / "prior", "fast", 1), {4, 2, 2}, 16);
  EXPECT_EQ(p[3][1][0].item<int>(), 13);
  EXPECT_EQ(p[3][1][1].item<int>(), 15);
}

}  // namespace
}  // namespace cvtocc
