#include "cvtocc/config/experiment_config.h"

#include <fstream>

#include <gtest/gtest.h>

#include "cvtocc/core/error.h"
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

}  // namespace
}  // namespace cvtocc
