#include "cvtocc/data/occ_labels.h"

#include <gtest/gtest.h>

#include "cvtocc/core/error.h"
#include "cvtocc/data/npy.h"
#include "../test_util.h"

namespace cvtocc {
namespace {

TEST(OccLabels, WaymoFreeMappingAndMaskPolicies) {
  const auto dir = test::temp_dir();
  auto raw = torch::full({4, 3, 2}, 23, torch::kUInt8);  // free on disk
  raw[0][0][0] = 13;
  raw[1][2][1] = 0;
  raw[3][1][0] = 14;
  auto infov = torch::ones({4, 3, 2}, torch::kUInt8);
  infov[0].fill_(0);
  auto camera = torch::ones({4, 3, 2}, torch::kUInt8);
  camera[3].fill_(0);
  auto lidar = torch::zeros({4, 3, 2}, torch::kUInt8);
  lidar[1].fill_(7);  // any non-zero is true
  save_npz(dir / "000_04.npz", {{"voxel_label", raw}, {"infov", infov}, {"final_voxel_state", camera},
                               {"origin_voxel_state", lidar}});
  const auto l = read_occ_labels(dir / "000_04.npz", LabelFormat::Occ3dWaymo, {4, 3, 2}, 16, MaskPolicy{});
  EXPECT_EQ(l.semantics.scalar_type(), torch::kUInt8);
  EXPECT_EQ(l.semantics[0][0][0].item<int>(), 13);
  EXPECT_EQ(l.semantics[1][2][1].item<int>(), 0);
  EXPECT_EQ(l.semantics[2][2][1].item<int>(), 15);  // 23 -> 15
  EXPECT_EQ((l.semantics == 23).sum().item<int64_t>(), 0);
  // Default: infov & camera -> x index 1..2 valid.
  EXPECT_EQ(l.valid.sum().item<int64_t>(), 2 * 3 * 2);
  EXPECT_FALSE(l.valid[0][0][0].item<bool>());
  EXPECT_FALSE(l.valid[3][0][0].item<bool>());
  MaskPolicy lidar_only{false, true, false};
  const auto l2 = read_occ_labels(dir / "000_04.npz", LabelFormat::Occ3dWaymo, {4, 3, 2}, 16, lidar_only);
  EXPECT_TRUE(torch::equal(l2.valid, lidar != 0));
  EXPECT_EQ(MaskPolicy{}.describe(LabelFormat::Occ3dWaymo), "infov & final_voxel_state (camera)");
  EXPECT_EQ(lidar_only.describe(LabelFormat::Occ3dNuscenes), "mask_lidar");
}

TEST(OccLabels, NuscenesFormat) {
  const auto dir = test::temp_dir();
  auto sem = torch::full({2, 2, 2}, 17, torch::kUInt8);
  sem[0][0][0] = 4;
  auto cam = torch::zeros({2, 2, 2}, torch::kBool);
  cam[0].fill_(true);
  save_npz(dir / "labels.npz", {{"semantics", sem}, {"mask_lidar", cam}, {"mask_camera", cam}});
  const auto l = read_occ_labels(dir / "labels.npz", LabelFormat::Occ3dNuscenes, {2, 2, 2}, 18, MaskPolicy{});
  EXPECT_TRUE(torch::equal(l.semantics, sem));
  EXPECT_TRUE(torch::equal(l.valid, cam));  // infov does not apply to nuScenes
  EXPECT_TRUE(l.infov.all().item<bool>());
}

TEST(OccLabels, BadFilesNameTheFile) {
  const auto dir = test::temp_dir();
  auto raw = torch::full({2, 2, 2}, 23, torch::kUInt8);
  raw[1][1][1] = 17;
  const auto ones = torch::ones({2, 2, 2}, torch::kUInt8);
  save_npz(dir / "bad_04.npz", {{"voxel_label", raw}, {"infov", ones}, {"final_voxel_state", ones},
                               {"origin_voxel_state", ones}});
  EXPECT_NE(test::error_message([&] {
              read_occ_labels(dir / "bad_04.npz", LabelFormat::Occ3dWaymo, {2, 2, 2}, 16, MaskPolicy{});
            }).find("bad_04.npz: member voxel_label: value 17 outside 0..14 and 23 (free)"),
            std::string::npos);
  EXPECT_NE(test::error_message([&] {
              read_occ_labels(dir / "bad_04.npz", LabelFormat::Occ3dWaymo, {200, 200, 16}, 16, MaskPolicy{});
            }).find("expected shape (200, 200, 16), got (2, 2, 2)"),
            std::string::npos);
  save_npz(dir / "partial_04.npz", {{"voxel_label", ones}});
  EXPECT_NE(test::error_message([&] {
              read_occ_labels(dir / "partial_04.npz", LabelFormat::Occ3dWaymo, {2, 2, 2}, 16, MaskPolicy{});
            }).find("partial_04.npz: no array 'infov'"),
            std::string::npos);
}

TEST(OccLabels, WriterStoresFreeAs23) {
  const auto dir = test::temp_dir();
  auto sem = torch::full({2, 2, 1}, 15, torch::kUInt8);
  sem[0][0][0] = 2;
  const auto t = torch::ones({2, 2, 1}, torch::kBool);
  write_occ3d_waymo_labels(dir / "w_04.npz", sem, 15, t, t, t);
  const auto raw = NpzReader::open(dir / "w_04.npz").get("voxel_label");
  EXPECT_EQ(raw[0][0][0].item<int>(), 2);
  EXPECT_EQ(raw[1][1][0].item<int>(), 23);
  EXPECT_TRUE(torch::equal(read_occ_labels(dir / "w_04.npz", LabelFormat::Occ3dWaymo, {2, 2, 1}, 16, {}).semantics, sem));
}

}  // namespace
}  // namespace cvtocc
