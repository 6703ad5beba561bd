// The cost-volume op against its grid_sample reference at paper scale (label slow: ~1 min and ~6 GB for the
// reference): 7 frames of 16 channels on the Occ3D grid (200 x 200 x 16), the 7 official scales, poses of a
// drive at 10 m/s with a turn; float32 bit for bit, as the unit tests check at small sizes.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "cvtocc/geometry/line_of_sight.h"
#include "cvtocc/geometry/rigid_transform.h"
#include "cvtocc/ops/cost_volume_sampling.h"

namespace cvtocc::ops {
namespace {

TEST(CostVolumePaperScale, OpEqualsTheReferenceBitForBit) {
  const VoxelGrid grid;  // Occ3D-Waymo: 200 x 200 x 16 at 0.4 m
  const auto scales = round_scales_to_float32(default_line_of_sight_scales());
  torch::manual_seed(0);
  const auto volumes = torch::randn({7, 16, 16, 200, 200});
  std::vector<torch::Tensor> poses;
  for (int64_t k = 6; k >= 1; --k) {  // the history frame k·0.5 s back: 5 m per step, 0.05 rad of yaw per step
    poses.push_back(RigidTransform::from_yaw(-0.05 * static_cast<double>(k), {-5.0 * static_cast<double>(k), 0.3, 0.0})
                        .to_tensor());
  }
  poses.push_back(torch::eye(4, torch::kFloat64));
  const auto curr_to_frame = torch::stack(poses);
  for (const auto mask : {SampleMask::StrictRange, SampleMask::PaddingOnly}) {
    const auto op = cost_volume_sample(volumes, curr_to_frame, scales, grid, 7, {}, mask);
    const auto ref = cost_volume_sample_reference(volumes, curr_to_frame, scales, grid, 7, {}, mask);
    ASSERT_EQ(op.sizes(), ref.sizes());
    EXPECT_TRUE(torch::equal(op, ref)) << "max |op - reference| = " << (op - ref).abs().max().item<float>();
  }
}

}  // namespace
}  // namespace cvtocc::ops
