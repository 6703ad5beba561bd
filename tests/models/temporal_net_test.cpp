#include "cvtocc/models/fusion/temporal_net.h"

#include <map>

#include <gtest/gtest.h>
#include <torch/torch.h>

namespace cvtocc {
namespace {

int64_t parameter_count(const torch::nn::Module& m) {
  int64_t n = 0;
  for (const auto& p : m.parameters()) n += p.numel();
  return n;
}

std::map<std::string, std::vector<int64_t>> shapes(const torch::nn::Module& m) {
  std::map<std::string, std::vector<int64_t>> out;
  for (const auto& p : m.named_parameters()) out[p.key()] = p.value().sizes().vec();
  for (const auto& b : m.named_buffers()) out[b.key()] = b.value().sizes().vec();
  return out;
}

TEST(TemporalNet, OfficialParameterCountAndNames) {
  const TemporalNet net(1008);
  EXPECT_EQ(parameter_count(*net), 2545636);  // spec §3.8
  const auto s = shapes(*net);
  // Spec §6, under T.costvolume.resnet.
  const std::map<std::string, std::vector<int64_t>> expected = {
      {"conv_head.conv.weight", {16, 1008, 3, 3, 3}},
      {"conv_head.bn.weight", {16}},
      {"conv_head.bn.running_var", {16}},
      {"conv_head.bn.num_batches_tracked", {}},
      {"layer1.0.conv1.conv.weight", {128, 16, 3, 3, 3}},
      {"layer1.0.conv2.conv.weight", {128, 128, 3, 3, 3}},
      {"layer1.0.downsample.conv.weight", {128, 16, 1, 1, 1}},
      {"layer1.1.downsample.conv.weight", {128, 128, 1, 1, 1}},
      {"layer2.0.conv1.conv.weight", {64, 128, 3, 3, 3}},
      {"layer2.1.conv2.conv.weight", {64, 64, 3, 3, 3}},
      {"layer3.0.downsample.conv.weight", {32, 64, 1, 1, 1}},
      {"layer3.1.conv2.bn.bias", {32}},
      {"conv_back.conv.weight", {2, 32, 1, 1, 1}},
      {"conv_back.bn.running_mean", {2}},
  };
  for (const auto& [name, shape] : expected) {
    ASSERT_TRUE(s.count(name)) << name;
    EXPECT_EQ(s.at(name), shape) << name;
  }
  // No conv biases (a norm follows every conv).
  for (const auto& [name, shape] : s) EXPECT_EQ(name.find("conv.bias"), std::string::npos) << name;
}

TEST(TemporalNet, ForwardShapesAndTrainEvalBatchNorm) {
  TemporalNet net(12, std::vector<int64_t>{4, 8, 6, 5});
  const auto x = torch::randn({1, 12, 3, 5, 7});
  const auto y = net->forward(x);
  EXPECT_EQ(y.sizes(), (std::vector<int64_t>{1, 2, 3, 5, 7}));
  // Train mode: the final BN normalises single-sample statistics, so each logit channel has mean ~0, var ~1.
  EXPECT_NEAR(y[0][1].mean().item<double>(), 0.0, 1e-5);
  EXPECT_NEAR(y[0][1].var(false).item<double>(), 1.0, 1e-2);
  net->eval();
  const auto z = net->forward(x);
  EXPECT_FALSE(torch::allclose(y, z));  // running statistics now
}

// conv (no bias) then BatchNorm with the module's own statistics (eval mode), written out by hand.
torch::Tensor conv_bn_by_hand(ConvModule3d& m, const torch::Tensor& x, int64_t pad) {
  const auto y = torch::conv3d(x, m->conv->weight, {}, 1, pad);
  const auto view = [](const torch::Tensor& t) { return t.view({1, -1, 1, 1, 1}); };
  return (y - view(m->bn->running_mean)) / view(torch::sqrt(m->bn->running_var + m->bn->options.eps())) *
             view(m->bn->weight) +
         view(m->bn->bias);
}

TEST(ConcatFusionBlock, OfficialParameterCountAndTheResidualBottleneckByHand) {
  ConcatFusionBlock block(112, 16);
  EXPECT_EQ(parameter_count(*block), 10880);  // spec §3.9
  const auto s = shapes(*block);
  EXPECT_EQ(s.at("conv1.conv.weight"), (std::vector<int64_t>{16, 112, 1, 1, 1}));
  EXPECT_EQ(s.at("conv2.conv.weight"), (std::vector<int64_t>{16, 16, 3, 3, 3}));
  EXPECT_EQ(s.at("conv3.conv.weight"), (std::vector<int64_t>{16, 16, 1, 1, 1}));
  EXPECT_EQ(s.at("downsample.conv.weight"), (std::vector<int64_t>{16, 112, 1, 1, 1}));
  // ReLU(conv3(ReLU(conv2(ReLU(conv1 x)))) + downsample x), with statistics and affine terms made non-trivial.
  torch::manual_seed(8);
  torch::NoGradGuard no_grad;
  for (auto& b : block->named_buffers()) {
    if (b.key().find("running_mean") != std::string::npos) b.value().normal_(0, 0.1);
    if (b.key().find("running_var") != std::string::npos) b.value().uniform_(0.5, 2.0);
  }
  for (auto& p : block->named_parameters()) {
    if (p.key().find("bn.weight") != std::string::npos) p.value().uniform_(0.5, 1.5);
    if (p.key().find("bn.bias") != std::string::npos) p.value().normal_(0.0, 0.3);
  }
  block->eval();
  const auto x = torch::randn({1, 112, 2, 3, 4});
  const auto out = block->forward(x);
  EXPECT_EQ(out.sizes(), (std::vector<int64_t>{1, 16, 2, 3, 4}));
  const auto a1 = torch::relu(conv_bn_by_hand(block->conv1, x, 0));
  const auto a2 = torch::relu(conv_bn_by_hand(block->conv2, a1, 1));
  const auto expected = torch::relu(conv_bn_by_hand(block->conv3, a2, 0) + conv_bn_by_hand(block->downsample, x, 0));
  EXPECT_TRUE(torch::allclose(out, expected, 1e-5, 1e-5)) << (out - expected).abs().max();
  EXPECT_GT((expected == 0).sum().item<int64_t>(), 0);  // the final ReLU is exercised
  EXPECT_GT((expected > 0).sum().item<int64_t>(), 0);
}

TEST(ConvModule3d, ForwardPartsEqualsTheConcatenationAndSkipsUnneededGradients) {
  // Both convolution paths (depth slices for a small volume, conv3d for a large one), float64.
  for (const auto& dims : {std::vector<int64_t>{4, 5, 6}, std::vector<int64_t>{8, 130, 130}}) {
    torch::manual_seed(11);
    ConvModule3d m(ConvModuleOptions{5, 3, 3, 1, 1, 1, true, true});
    m->to(torch::kFloat64);
    m->train();
    const auto a = torch::randn({1, 2, dims[0], dims[1], dims[2]}, torch::kFloat64);
    const auto b = torch::randn({1, 3, dims[0], dims[1], dims[2]}, torch::kFloat64).requires_grad_();
    const auto w = torch::randn({1, 3, dims[0], dims[1], dims[2]}, torch::kFloat64);
    const auto parts = (m->forward_parts({a, b}) * w).sum();
    parts.backward();
    const auto grad_b = b.grad().clone(), grad_w = m->conv->weight.grad().clone();
    b.mutable_grad() = torch::Tensor();
    m->conv->weight.mutable_grad() = torch::Tensor();
    const auto whole = (m->forward(torch::cat({a, b}, 1)) * w).sum();
    whole.backward();
    EXPECT_NEAR(parts.item<double>(), whole.item<double>(), 1e-9 * std::abs(whole.item<double>()));
    EXPECT_TRUE(torch::allclose(grad_b, b.grad(), 1e-9, 1e-9));
    EXPECT_TRUE(torch::allclose(grad_w, m->conv->weight.grad(), 1e-9, 1e-9));
    EXPECT_FALSE(a.requires_grad());
  }
  ConvModule3d m(ConvModuleOptions{5, 3, 3, 1, 1, 1, true, true});
  EXPECT_THROW(m->forward_parts({torch::randn({1, 2, 4, 4, 4}), torch::randn({1, 2, 4, 4, 4})}), c10::Error);
}

// In inference a 1x1x1 ConvModule is a matrix product (the BLAS) instead of conv3d: the same values to rounding,
// with a bias (no norm) and with a folded norm, on a batch of two and on a non-contiguous input.
TEST(ConvModule, PointwiseConvolutionInInferenceIsTheMatrixProduct) {
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    const double tol = dtype == torch::kFloat64 ? 1e-12 : 1e-5;
    for (bool norm : {false, true}) {
      torch::manual_seed(norm ? 31 : 32);
      ConvModule3d m(ConvModuleOptions{5, 7, 1, 1, 0, 1, norm, true});
      m->to(dtype);
      m->eval();
      const auto x = torch::randn({2, 5, 3, 6, 4}, dtype);
      const auto strided = torch::randn({2, 3, 6, 4, 5}, dtype).permute({0, 4, 1, 2, 3});
      for (const auto& input : {x, strided}) {
        torch::Tensor expected;
        {
          torch::AutoGradMode grad(true);  // the conv3d path
          expected = m->forward(input).detach();
        }
        torch::NoGradGuard no_grad;
        const auto direct = torch::relu(norm ? m->bn(torch::conv3d(input, m->conv->weight))
                                             : torch::conv3d(input, m->conv->weight, m->conv->bias));
        for (bool fold : {false, true}) {  // the product with the norm apart, and with it folded into w and b
          m->set_fold_norm(fold);
          const auto got = m->forward(input);
          EXPECT_LT((got - expected).abs().max().item<double>(), tol * std::max(1.0, expected.abs().max().item<double>()))
              << dtype << " norm " << norm << " fold " << fold;
          EXPECT_LT((got - direct).abs().max().item<double>(), tol * std::max(1.0, direct.abs().max().item<double>()));
        }
      }
    }
  }
}

// Inference folds each ConvModule's BatchNorm into its convolution: equal to the conv + BN (eval) path to
// rounding, for 3-D (both convolution forms) and 2-D modules, with and without ReLU; training mode, or a
// recorded gradient, keeps the BatchNorm apart (the same bits as with folding off).
TEST(ConvModule, FoldedBatchNormInInferenceMatchesConvThenNorm) {
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    const double tol = dtype == torch::kFloat64 ? 1e-12 : 1e-5;
    for (bool relu : {true, false}) {
      torch::manual_seed(relu ? 21 : 22);
      ConvModule3d m3(ConvModuleOptions{4, 6, 3, 1, 1, 1, true, relu});
      ConvModule2d m2(ConvModuleOptions{4, 6, 3, 1, 2, 2, true, relu});
      m3->to(dtype);
      m2->to(dtype);
      torch::NoGradGuard no_grad;
      for (auto* bn : {static_cast<torch::nn::Module*>(m3->bn.get()), static_cast<torch::nn::Module*>(m2->bn.get())}) {
        for (auto& p : bn->parameters()) p.uniform_(0.5, 1.5);
        for (auto& b : bn->buffers()) {
          if (b.is_floating_point()) b.uniform_(0.2, 2.0);
        }
      }
      m3->eval();
      m2->eval();
      for (const auto& dims : {std::vector<int64_t>{3, 6, 5}, std::vector<int64_t>{4, 190, 190}}) {
        const auto x3 = torch::randn({1, 4, dims[0], dims[1], dims[2]}, dtype);
        m3->set_fold_norm(true);
        const auto folded = m3->forward(x3);
        m3->set_fold_norm(false);
        const auto apart = m3->forward(x3);
        EXPECT_LT((folded - apart).abs().max().item<double>(), tol * std::max(1.0, apart.abs().max().item<double>()));
      }
      const auto x2 = torch::randn({2, 4, 9, 7}, dtype);
      m2->set_fold_norm(true);
      const auto folded2 = m2->forward(x2);
      m2->set_fold_norm(false);
      const auto apart2 = m2->forward(x2);
      EXPECT_LT((folded2 - apart2).abs().max().item<double>(), tol * std::max(1.0, apart2.abs().max().item<double>()));
    }
  }
  // With a gradient recorded, no folding: the same bits whether folding is on or off.
  torch::manual_seed(23);
  ConvModule3d m(ConvModuleOptions{2, 3, 3, 1, 1, 1, true, true});
  m->eval();
  const auto x = torch::randn({1, 2, 3, 4, 4});
  m->set_fold_norm(true);
  const auto a = m->forward(x);
  m->set_fold_norm(false);
  const auto b = m->forward(x);
  EXPECT_TRUE(torch::equal(a, b));
}

}  // namespace
}  // namespace cvtocc
