// Micro-benchmarks of the custom ops against their references (Google Benchmark), at the tiny configs' sizes,
// where the training step spends its time, forward and backward:
//   ./build/bench/ops_bench [--benchmark_filter=CostVolume] [--benchmark_repetitions=5]
// The paper-scale figures come from `cvtocc bench cost-volume --preset paper` and `cvtocc bench model`; the
// Layout items time ATen layers in the layouts the inference fast paths choose, at paper-scale layer shapes.
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "cvtocc/core/large_tensor.h"
#include "cvtocc/core/runtime.h"
#include "cvtocc/geometry/rigid_transform.h"
#include "cvtocc/ops/conv3d_depth_slices.h"
#include "cvtocc/ops/cost_volume_sampling.h"
#include "cvtocc/ops/modulated_deform_conv.h"
#include "cvtocc/ops/ms_deform_attn.h"
#include "cvtocc/ops/stereo_correlation.h"
#include "cvtocc/ops/voxel_pooling.h"

namespace {

using namespace cvtocc;

// The tiny grid: 50 x 50 x 8 voxels of 1.6 x 1.6 x 0.8 m, 8 channels, 4 frames, the 7 official scales.
VoxelGrid tiny_grid() {
  GridConfig g;
  g.point_cloud_range = {-40.0, -40.0, -1.0, 40.0, 40.0, 5.4};
  g.voxel_size = {1.6, 1.6, 0.8};
  return VoxelGrid(g);
}

torch::Tensor tiny_poses(int64_t T) {
  std::vector<torch::Tensor> m;
  for (int64_t t = 0; t + 1 < T; ++t) {
    m.push_back(RigidTransform::from_yaw(0.02 * static_cast<double>(T - 1 - t),
                                         {1.5 * static_cast<double>(T - 1 - t), 0.1, 0.0})
                    .to_tensor());
  }
  m.push_back(torch::eye(4, torch::kFloat64));
  return torch::stack(m);
}

// The timed loop: the op's forward, and when asked its backward from the sum of the outputs into `leaf`, whose
// gradient is dropped after each iteration (so no iteration pays for accumulating into the last one's).
template <class Op>
void time_op(benchmark::State& state, bool backward, torch::Tensor leaf, Op&& op) {
  for (auto _ : state) {
    auto out = op();
    if (backward) {
      out.sum().backward();
      leaf.mutable_grad() = torch::Tensor();
    }
    benchmark::DoNotOptimize(out.data_ptr());
  }
}

const std::vector<double> kScales = {0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.2};

template <bool Reference, bool Backward>
void CostVolume(benchmark::State& state) {
  torch::manual_seed(0);
  const auto grid = tiny_grid();
  const auto vol = torch::randn({4, 8, 8, 50, 50}).requires_grad_(Backward);
  const auto poses = tiny_poses(4);
  time_op(state, Backward, vol, [&] {
    return Reference ? ops::cost_volume_sample_reference(vol, poses, kScales, grid, 4)
                     : ops::cost_volume_sample(vol, poses, kScales, grid, 4);
  });
}
BENCHMARK(CostVolume<false, false>)->Name("CostVolume/op")->Unit(benchmark::kMillisecond);
BENCHMARK(CostVolume<true, false>)->Name("CostVolume/reference")->Unit(benchmark::kMillisecond);
BENCHMARK(CostVolume<false, true>)->Name("CostVolume/op+backward")->Unit(benchmark::kMillisecond);
BENCHMARK(CostVolume<true, true>)->Name("CostVolume/reference+backward")->Unit(benchmark::kMillisecond);

// TemporalNet's first convolution at the tiny size: 4 slots x 7 scales x 8 channels -> 16, 3 x 3 x 3.
template <int Path, bool Backward>
void Conv3d(benchmark::State& state) {
  torch::manual_seed(1);
  const auto x = torch::randn({1, 224, 8, 50, 50}).requires_grad_(Backward);
  const auto w = torch::randn({16, 224, 3, 3, 3}) * 0.05, b = torch::randn({16});
  time_op(state, Backward, x, [&] {
    return Path == 0   ? ops::conv3d_depth_slices(x, w, b, {1, 1, 1}, true)
           : Path == 1 ? ops::conv3d_depth_slices(x, w, b, {1, 1, 1}, false)
                       : ops::conv3d_reference(x, w, b, {1, 1, 1});
  });
}
BENCHMARK(Conv3d<0, false>)->Name("Conv3d/depth_slices")->Unit(benchmark::kMillisecond);
BENCHMARK(Conv3d<1, false>)->Name("Conv3d/depth_slices_aten_sum")->Unit(benchmark::kMillisecond);
BENCHMARK(Conv3d<2, false>)->Name("Conv3d/reference")->Unit(benchmark::kMillisecond);
BENCHMARK(Conv3d<0, true>)->Name("Conv3d/depth_slices+backward")->Unit(benchmark::kMillisecond);
BENCHMARK(Conv3d<2, true>)->Name("Conv3d/reference+backward")->Unit(benchmark::kMillisecond);

// The tiny encoder's spatial cross-attention: 2500 BEV queries, 4 heads of 16 channels, one level of 5 cameras'
// 12 x 20 feature maps (stacked as 60 x 20), 8 points per query.
template <bool Reference, bool Backward>
void MsDeformAttn(benchmark::State& state) {
  torch::manual_seed(2);
  const auto value = torch::randn({1, 60 * 20, 4, 16}).requires_grad_(Backward);
  const auto shapes = torch::tensor({60, 20}, torch::kInt64).view({1, 2});
  const auto start = torch::zeros({1}, torch::kInt64);
  const auto loc = torch::rand({1, 2500, 4, 1, 8, 2});
  const auto attn = torch::softmax(torch::randn({1, 2500, 4, 1, 8}), -1);
  time_op(state, Backward, value, [&] {
    return Reference ? ops::ms_deform_attn_reference(value, shapes, start, loc, attn)
                     : ops::ms_deform_attn(value, shapes, start, loc, attn);
  });
}
BENCHMARK(MsDeformAttn<false, false>)->Name("MsDeformAttn/op")->Unit(benchmark::kMillisecond);
BENCHMARK(MsDeformAttn<true, false>)->Name("MsDeformAttn/reference")->Unit(benchmark::kMillisecond);
BENCHMARK(MsDeformAttn<false, true>)->Name("MsDeformAttn/op+backward")->Unit(benchmark::kMillisecond);
BENCHMARK(MsDeformAttn<true, true>)->Name("MsDeformAttn/reference+backward")->Unit(benchmark::kMillisecond);

// ResNet-18's DCN stage at the tiny input: 5 cameras, 256 -> 512 channels at 3 x 5 (layer4), 3 x 3.
template <bool Reference, bool Backward>
void DeformConv(benchmark::State& state) {
  torch::manual_seed(3);
  const auto input = torch::randn({5, 256, 6, 10}).requires_grad_(Backward);
  const auto offset = torch::randn({5, 18, 3, 5}) * 0.5, mask = torch::sigmoid(torch::randn({5, 9, 3, 5}));
  const auto weight = torch::randn({512, 256, 3, 3}) * 0.02;
  ops::DeformConvOptions o;
  o.stride = 2;
  time_op(state, Backward, input, [&] {
    return Reference ? ops::modulated_deform_conv2d_reference(input, offset, mask, weight, {}, o)
                     : ops::modulated_deform_conv2d(input, offset, mask, weight, {}, o);
  });
}
BENCHMARK(DeformConv<false, false>)->Name("DeformConv/op")->Unit(benchmark::kMillisecond);
BENCHMARK(DeformConv<true, false>)->Name("DeformConv/reference")->Unit(benchmark::kMillisecond);
BENCHMARK(DeformConv<false, true>)->Name("DeformConv/op+backward")->Unit(benchmark::kMillisecond);
BENCHMARK(DeformConv<true, true>)->Name("DeformConv/reference+backward")->Unit(benchmark::kMillisecond);

// ResNet-101-DCN's layer3 deformable conv at the paper's input (5 cameras, 256 -> 256 at 40 x 60, 3 x 3), no
// gradient, as the inference paths run it: the NCHW op (columns by channel, the backbone's layout converted
// around it) against the channels-last op (columns by position, output channels-last). GFLOP/s of the GEMM.
//   ./build/bench/ops_bench --benchmark_filter=DeformConvPaper
template <bool ChannelsLast>
void DeformConvPaper(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(11);
  auto input = torch::randn({5, 256, 40, 60}).contiguous(at::MemoryFormat::ChannelsLast);
  const auto offset = torch::randn({5, 18, 40, 60}), mask = torch::sigmoid(torch::randn({5, 9, 40, 60}));
  const auto weight = torch::randn({256, 256, 3, 3}) * 0.02, bias = torch::randn({256});
  for (auto _ : state) {
    auto y = ChannelsLast ? ops::modulated_deform_conv2d(input, offset, mask, weight, bias)
                          : ops::modulated_deform_conv2d(input.contiguous(), offset, mask, weight, bias)
                                .contiguous(at::MemoryFormat::ChannelsLast);
    benchmark::DoNotOptimize(y.data_ptr());
  }
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * 5 * 256 * 256 * 9 * 40 * 60 / 1e9,
                                                 benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(DeformConvPaper<false>)->Name("DeformConvPaper/nchw")->Unit(benchmark::kMillisecond);
BENCHMARK(DeformConvPaper<true>)->Name("DeformConvPaper/channels_last")->Unit(benchmark::kMillisecond);

// The LSS view transformer's voxel pooling (SOLOFusion, spec §3.12). Args {N, D, H, W, C, voxels}: the paper's
// 5 cameras × 112 depth bins × 40 × 60 feature pixels of 80 channels into 200 × 200 × 1 voxels, and the tiny
// configs' 5 × 28 × 6 × 10 × 32 into 50 × 50. The voxel of each point is drawn at random, 60 % inside the grid
// (the real frustum's points are spatially coherent, so these figures are the cache's worst case).
template <bool Reference, bool Backward>
void VoxelPooling(benchmark::State& state) {
  torch::manual_seed(5);
  const int64_t N = state.range(0), D = state.range(1), H = state.range(2), W = state.range(3);
  const int64_t C = state.range(4), V = state.range(5);
  const auto depth = torch::softmax(torch::randn({N, D, H, W}), 1).requires_grad_(Backward);
  const auto features = torch::randn({N, H, W, C}).requires_grad_(Backward);
  auto index = torch::randint(0, V, {N, D, H, W}, torch::kInt64);
  index.masked_fill_(torch::rand({N, D, H, W}) < 0.4, -1);
  for (auto _ : state) {
    auto out = Reference ? ops::voxel_pooling_reference(depth, features, index, V)
                         : ops::voxel_pooling(depth, features, index, V);
    if (Backward) {
      out.sum().backward();
      depth.mutable_grad() = torch::Tensor();
      features.mutable_grad() = torch::Tensor();
    }
    benchmark::DoNotOptimize(out.data_ptr());
  }
}
#define CVTOCC_VOXEL_POOLING_SIZES ->Args({5, 28, 6, 10, 32, 2500})->Args({5, 112, 40, 60, 80, 40000})
BENCHMARK(VoxelPooling<false, false>)->Name("VoxelPooling/op") CVTOCC_VOXEL_POOLING_SIZES->Unit(benchmark::kMillisecond);
BENCHMARK(VoxelPooling<true, false>)->Name("VoxelPooling/reference") CVTOCC_VOXEL_POOLING_SIZES->Unit(benchmark::kMillisecond);
BENCHMARK(VoxelPooling<false, true>)->Name("VoxelPooling/op+backward") CVTOCC_VOXEL_POOLING_SIZES->Unit(benchmark::kMillisecond);
BENCHMARK(VoxelPooling<true, true>)->Name("VoxelPooling/reference+backward") CVTOCC_VOXEL_POOLING_SIZES->Unit(benchmark::kMillisecond);
#undef CVTOCC_VOXEL_POOLING_SIZES

// SOLOFusion's stereo matching cost (spec §3.12). Args {N = M cameras, C, H, W, K hypotheses, G groups}: the
// paper's 5 cameras' 64-channel maps at 160 x 240 with 7 hypotheses in 8 groups, and the tiny configs' 16
// channels at 24 x 40 in 4 groups. The points land anywhere in the earlier maps, 60 % of them valid.
template <bool Reference, bool Backward>
void StereoCorrelation(benchmark::State& state) {
  torch::manual_seed(6);
  const int64_t N = state.range(0), C = state.range(1), H = state.range(2), W = state.range(3);
  const int64_t K = state.range(4), G = state.range(5);
  const auto cur = torch::randn({N, C, H, W}).requires_grad_(Backward);
  const auto prev = torch::randn({N, C, H, W});
  const auto grid = torch::rand({N, N, K, H, W, 2}) * 2.2 - 1.1;
  const auto valid = torch::rand({N, N, K, H, W}) < 0.6;
  time_op(state, Backward, cur, [&] {
    return Reference ? ops::stereo_correlation_reference(cur, prev, grid, valid, G)
                     : ops::stereo_correlation(cur, prev, grid, valid, G);
  });
}
#define CVTOCC_STEREO_SIZES ->Args({5, 16, 24, 40, 7, 4})->Args({5, 64, 160, 240, 7, 8})
BENCHMARK(StereoCorrelation<false, false>)->Name("StereoCorrelation/op") CVTOCC_STEREO_SIZES->Unit(benchmark::kMillisecond);
BENCHMARK(StereoCorrelation<true, false>)->Name("StereoCorrelation/reference") CVTOCC_STEREO_SIZES->Unit(benchmark::kMillisecond);
BENCHMARK(StereoCorrelation<false, true>)->Name("StereoCorrelation/op+backward") CVTOCC_STEREO_SIZES->Unit(benchmark::kMillisecond);
BENCHMARK(StereoCorrelation<true, true>)->Name("StereoCorrelation/reference+backward") CVTOCC_STEREO_SIZES->Unit(benchmark::kMillisecond);
#undef CVTOCC_STEREO_SIZES

// The layouts the inference fast paths choose, on layer shapes of the paper-scale network (half its BEV for the
// 3-D ones), no gradient: the backbone's convolutions in NCHW against channels-last (OccupancyNetwork's
// image_features in inference), and TemporalNet's 1x1x1 convolutions through oneDNN's conv3d against the matrix
// product ConvModule3d uses in inference. Items report GFLOP/s as a counter.
//   ./build/bench/ops_bench --benchmark_filter=Layout
template <bool ChannelsLast>
void LayoutConv2d(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(4);
  const int64_t c = state.range(0), o = state.range(1), k = state.range(2), h = state.range(3), w = state.range(4);
  auto x = torch::randn({5, c, h, w}), weight = torch::randn({o, c, k, k}) * 0.02;
  if (ChannelsLast) x = x.contiguous(at::MemoryFormat::ChannelsLast);
  for (auto _ : state) {
    auto y = torch::conv2d(x, weight, {}, 1, k / 2);
    benchmark::DoNotOptimize(y.data_ptr());
  }
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * 5 * o * c * k * k * h * w / 1e9,
                                                 benchmark::Counter::kIsIterationInvariantRate);
}
// ResNet-101 at 640 x 960: layer1's 3x3 (64 -> 64) and 1x1 (256 -> 64) at 160 x 240, layer3's 1x1 (1024 -> 256) at 40 x 60.
BENCHMARK(LayoutConv2d<false>)->Name("Layout/conv2d_nchw")->Args({64, 64, 3, 160, 240})->Args({256, 64, 1, 160, 240})
    ->Args({1024, 256, 1, 40, 60})->Args({256, 256, 3, 200, 200})->Unit(benchmark::kMillisecond);
BENCHMARK(LayoutConv2d<true>)->Name("Layout/conv2d_channels_last")->Args({64, 64, 3, 160, 240})
    ->Args({256, 64, 1, 160, 240})->Args({1024, 256, 1, 40, 60})->Args({256, 256, 3, 200, 200})->Unit(benchmark::kMillisecond);

template <bool ChannelsLast>
void LayoutConv3d(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(6);
  const int64_t c = state.range(0), o = state.range(1), v = 16 * 100 * 100;
  auto x = torch::randn({1, c, 16, 100, 100}), weight = torch::randn({o, c, 3, 3, 3}) * 0.02;
  if (ChannelsLast) {
    x = x.contiguous(at::MemoryFormat::ChannelsLast3d);
    weight = weight.contiguous(at::MemoryFormat::ChannelsLast3d);
  }
  for (auto _ : state) {
    auto y = torch::conv3d(x, weight, {}, 1, 1);
    benchmark::DoNotOptimize(y.data_ptr());
  }
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * o * c * 27 * v / 1e9, benchmark::Counter::kIsIterationInvariantRate);
}
// TemporalNet's 3x3x3 convolutions 128 -> 128 and 16 -> 128 (layer1) on a 16 x 100 x 100 volume.
BENCHMARK(LayoutConv3d<false>)->Name("Layout/conv3d_ncdhw")->Args({128, 128})->Args({16, 128})
    ->Unit(benchmark::kMillisecond);
BENCHMARK(LayoutConv3d<true>)->Name("Layout/conv3d_channels_last")->Args({128, 128})->Args({16, 128})
    ->Unit(benchmark::kMillisecond);

// conv_head's convolution of one cost-volume block at paper scale (4 scales x 16 channels = 64 -> 16, 3x3x3, on
// 16 x 200 x 200), as ops::cost_volume_conv runs it per block: oneDNN's conv3d against the depth-slice form
// (ops::conv3d_depth_slices: one conv2d 64 -> 48 over the 16 slices, then the shifted sum).
template <int Variant>
void LayoutHeadBlock(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(7);
  const int64_t c = 64, o = 16, v = 16 * 200 * 200;
  const auto x = torch::randn({1, c, 16, 200, 200}), weight = torch::randn({o, c, 3, 3, 3}) * 0.02;
  const auto w2 = weight.permute({2, 0, 1, 3, 4}).reshape({3 * o, c, 3, 3});
  for (auto _ : state) {
    torch::Tensor y;
    if (Variant == 0) y = torch::conv3d(x, weight, {}, 1, 1);
    if (Variant == 1) y = ops::conv3d_depth_slices(x, weight, {}, {1, 1, 1});
    if (Variant == 2) {
      const auto slices = x[0].permute({1, 0, 2, 3}).contiguous(at::MemoryFormat::ChannelsLast);
      const auto partial = torch::conv2d(slices, w2, {}, 1, 1).contiguous();
      y = ops::depth_shift_sum(partial, 1, 16, 3, o, 1, 16);
    }
    benchmark::DoNotOptimize(y.data_ptr());
  }
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * o * c * 27 * v / 1e9, benchmark::Counter::kIsIterationInvariantRate);
}
BENCHMARK(LayoutHeadBlock<0>)->Name("Layout/head_block_conv3d")->Unit(benchmark::kMillisecond);
BENCHMARK(LayoutHeadBlock<1>)->Name("Layout/head_block_depth_slices")->Unit(benchmark::kMillisecond);
BENCHMARK(LayoutHeadBlock<2>)->Name("Layout/head_block_depth_slices_channels_last")->Unit(benchmark::kMillisecond);

template <bool Matmul>
void LayoutPointwise3d(benchmark::State& state) {
  torch::NoGradGuard no_grad;
  torch::manual_seed(5);
  const int64_t c = state.range(0), o = state.range(1), v = 16 * 100 * 100;
  const auto x = torch::randn({1, c, 16, 100, 100}), weight = torch::randn({o, c, 1, 1, 1}) * 0.05;
  for (auto _ : state) {
    auto y = Matmul ? torch::mm(weight.view({o, c}), x.view({c, v})).view({1, o, 16, 100, 100})
                    : torch::conv3d(x, weight);
    benchmark::DoNotOptimize(y.data_ptr());
  }
  state.counters["GFLOP/s"] = benchmark::Counter(2.0 * o * c * v / 1e9, benchmark::Counter::kIsIterationInvariantRate);
}
// TemporalNet's downsamples 128 -> 64 and 16 -> 128 on a 16 x 100 x 100 volume.
BENCHMARK(LayoutPointwise3d<false>)->Name("Layout/pointwise3d_conv3d")->Args({128, 64})->Args({16, 128})
    ->Unit(benchmark::kMillisecond);
BENCHMARK(LayoutPointwise3d<true>)->Name("Layout/pointwise3d_matmul")->Args({128, 64})->Args({16, 128})
    ->Unit(benchmark::kMillisecond);

}  // namespace

int main(int argc, char** argv) {
  // Debian's LibTorch starts with one intra-op thread: use every core, as the CLI does.
  cvtocc::set_num_threads(0);
  // And the CLI's heap setting: without it every output tensor above glibc's mmap threshold is fresh pages from
  // the system, whose page faults on this VM cost more than a memory-bound layer itself.
  cvtocc::keep_freed_memory_in_heap();
  cvtocc::install_large_block_allocator();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
