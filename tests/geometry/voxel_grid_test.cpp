#include "cvtocc/geometry/voxel_grid.h"

#include <random>

#include <gtest/gtest.h>

#include "cvtocc/core/error.h"

namespace cvtocc {
namespace {

TEST(VoxelGrid, Occ3dDefaults) {
  const VoxelGrid g;
  EXPECT_EQ(g.size_x(), 200);
  EXPECT_EQ(g.size_y(), 200);
  EXPECT_EQ(g.size_z(), 16);
  EXPECT_EQ(g.num_voxels(), 640000);
  EXPECT_EQ(g.num_bev_cells(), 40000);
  const Vec3 c0 = g.voxel_centre({0, 0, 0});
  EXPECT_NEAR(c0.x, -39.8, 1e-12);
  EXPECT_NEAR(c0.y, -39.8, 1e-12);
  EXPECT_NEAR(c0.z, -0.8, 1e-12);
  const Vec3 c1 = g.voxel_centre({199, 199, 15});
  EXPECT_NEAR(c1.x, 39.8, 1e-12);
  EXPECT_NEAR(c1.z, 5.2, 1e-12);
  const Vec3 mid = g.range_centre(), half = g.half_extent();
  EXPECT_NEAR(mid.z, 2.2, 1e-12);
  EXPECT_NEAR(half.x, 40, 1e-12);
  EXPECT_NEAR(half.z, 3.2, 1e-12);
}

TEST(VoxelGrid, IndexCentreRoundTrip) {
  const VoxelGrid g;
  std::mt19937 rng(7);
  std::uniform_int_distribution<int64_t> ix(0, 199), iz(0, 15);
  for (int n = 0; n < 1000; ++n) {
    const Index3 idx{ix(rng), ix(rng), iz(rng)};
    const auto back = g.index_of(g.voxel_centre(idx));
    ASSERT_TRUE(back.has_value());
    EXPECT_EQ(*back, idx);
    EXPECT_EQ(g.from_linear_index(g.linear_index(idx)), idx);
  }
}

TEST(VoxelGrid, BoundsAreHalfOpen) {
  const VoxelGrid g;
  EXPECT_EQ(*g.index_of({-40.0, -40.0, -1.0}), (Index3{0, 0, 0}));
  EXPECT_FALSE(g.index_of({40.0, 0, 0}).has_value());
  EXPECT_FALSE(g.index_of({0, 0, 5.4}).has_value());
  EXPECT_FALSE(g.index_of({0, -40.0001, 0}).has_value());
  EXPECT_EQ(*g.index_of({39.9999, 0.0, 5.3999}), (Index3{199, 100, 15}));
  // 0.4 m cells: x = 0.39 is in cell 100, x = 0.41 in cell 101.
  EXPECT_EQ(g.index_of({0.39, 0, 0})->i, 100);
  EXPECT_EQ(g.index_of({0.41, 0, 0})->i, 101);
  EXPECT_TRUE(g.contains_strict({39.9, -39.9, 5.3}));
  EXPECT_FALSE(g.contains_strict({40.0, 0, 1}));
  EXPECT_FALSE(g.contains_strict({0, 0, -1.0}));
}

TEST(VoxelGrid, LinearAndBevIndexOrder) {
  const VoxelGrid g;
  EXPECT_EQ(g.linear_index({0, 0, 1}), 1);
  EXPECT_EQ(g.linear_index({0, 1, 0}), 16);
  EXPECT_EQ(g.linear_index({1, 0, 0}), 3200);
  // q = h * W + w with w the x index and h the y index.
  EXPECT_EQ(g.bev_query(3, 2), 403);
  EXPECT_EQ(g.bev_cell(403), (std::pair<int64_t, int64_t>{3, 2}));
}

TEST(VoxelGrid, CentresTensorAndNormalisation) {
  const VoxelGrid g;
  const auto c = g.centres();
  ASSERT_EQ(c.sizes(), (std::vector<int64_t>{200, 200, 16, 3}));
  EXPECT_EQ(c.scalar_type(), torch::kFloat64);
  EXPECT_NEAR(c[5][7][3][0].item<double>(), -40 + 0.4 * 5.5, 1e-12);
  EXPECT_NEAR(c[5][7][3][1].item<double>(), -40 + 0.4 * 7.5, 1e-12);
  EXPECT_NEAR(c[5][7][3][2].item<double>(), -1 + 0.4 * 3.5, 1e-12);
  // align_corners=false: voxel i's centre maps to -1 + (2i + 1) / n.
  const auto n = g.normalize(c);
  EXPECT_NEAR(n[5][7][3][0].item<double>(), -1 + 11.0 / 200, 1e-12);
  EXPECT_NEAR(n[5][7][3][1].item<double>(), -1 + 15.0 / 200, 1e-12);
  EXPECT_NEAR(n[5][7][3][2].item<double>(), -1 + 7.0 / 16, 1e-12);
}

TEST(VoxelGrid, AnisotropicAndInvalidSizes) {
  GridConfig cfg;
  cfg.voxel_size = {1.6, 1.6, 0.8};
  const VoxelGrid g(cfg);
  EXPECT_EQ(g.dims(), (std::array<int64_t, 3>{50, 50, 8}));
  cfg.voxel_size = {0.3, 0.4, 0.4};
  EXPECT_THROW(VoxelGrid{cfg}, Error);
  cfg.voxel_size = {0.4, 0.4, 0.4};
  cfg.point_cloud_range = {0, 0, 0, 0, 10, 10};
  EXPECT_THROW(VoxelGrid{cfg}, Error);
}

}  // namespace
}  // namespace cvtocc
