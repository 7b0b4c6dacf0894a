#include <gtest/gtest.h>
#include <gmock/gmock.h>

#include <torch/torch.h>

#include <cmath>

#include "train/loss.h"
#include "train/orientation.h"
#include "util/error.h"

namespace {

// Two samples, K = 3, positions chosen so every number below is worked out by hand.
struct Toy {
  torch::Tensor logits = torch::tensor({0.0f, 0.0f, 0.0f, 0.0f, std::log(2.0f), 0.0f}).reshape({2, 3});
  torch::Tensor labels = torch::tensor({1.0f, 0.0f, 0.0f, 0.5f, 0.5f, 0.0f}).reshape({2, 3});
  torch::Tensor pos_pred = torch::tensor({1.0f, 2.0f, 3.0f, 0.0f, 0.0f, 0.0f}).reshape({2, 3});
  torch::Tensor pos_true = torch::tensor({1.0f, 2.0f, 5.0f, 3.0f, 0.0f, 4.0f}).reshape({2, 3});
};

}  // namespace

TEST(Loss, HandComputedAllBins) {
  Toy t;
  const sq::PoseLoss l = sq::pose_loss(t.logits, t.labels, t.pos_pred, t.pos_true, 0.5);
  // Sample 1: softmax(0,0,0) = 1/3 each, CE = ln 3.
  // Sample 2: softmax(0, ln2, 0) = (1/4, 1/2, 1/4), CE = -(0.5 ln 1/4 + 0.5 ln 1/2) = 1.5 ln 2.
  const double ce = (std::log(3.0) + 1.5 * std::log(2.0)) / 2;
  // P - T = [[0,0,-2],[-3,0,-4]]: ||.||_F = sqrt(29); ||T||_F = sqrt(1+4+25+9+16) = sqrt(55).
  const double pos = std::sqrt(29.0 / 55.0);
  EXPECT_NEAR(l.orientation.item<double>(), ce, 1e-6);
  EXPECT_NEAR(l.position.item<double>(), pos, 1e-6);
  EXPECT_NEAR(l.total.item<double>(), 0.5 * ce + pos, 1e-6);
  EXPECT_EQ(l.total.dim(), 0);
}

TEST(Loss, HandComputedUsableBinsOnly) {
  Toy t;
  const torch::Tensor mask = torch::tensor({true, true, false});
  // Bin 2 excluded, even with an absurd logit there.
  torch::Tensor logits = t.logits.clone();
  logits.index_put_({torch::indexing::Slice(), 2}, 1e30f);
  const sq::PoseLoss l = sq::pose_loss(logits, t.labels, t.pos_pred, t.pos_true, 1.0, mask);
  // Sample 1: softmax(0,0) = 1/2, CE = ln 2.
  // Sample 2: softmax(0, ln2) = (1/3, 2/3), CE = -(0.5 ln 1/3 + 0.5 ln 2/3) = ln 3 - 0.5 ln 2.
  const double ce = (std::log(2.0) + std::log(3.0) - 0.5 * std::log(2.0)) / 2;
  EXPECT_NEAR(l.orientation.item<double>(), ce, 1e-6);
  EXPECT_NEAR(l.total.item<double>(), ce + std::sqrt(29.0 / 55.0), 1e-6);
  // The same with an index tensor instead of a bool mask.
  const sq::PoseLoss l2 =
      sq::pose_loss(logits, t.labels, t.pos_pred, t.pos_true, 1.0, torch::tensor({0, 1}, torch::kLong));
  EXPECT_NEAR(l2.orientation.item<double>(), ce, 1e-6);
}

TEST(Loss, GradientIsSoftmaxMinusLabelOverBatch) {
  // d CE / d logits = (softmax - p) / B on usable bins (labels sum to 1), 0 on masked ones.
  Toy t;
  const torch::Tensor mask = torch::tensor({true, true, false});
  torch::Tensor logits = t.logits.clone().requires_grad_(true);
  torch::Tensor pred = t.pos_pred.clone().requires_grad_(true);
  sq::PoseLoss l = sq::pose_loss(logits, t.labels, pred, t.pos_true, 2.0, mask);
  l.total.backward();
  const double g[2][3] = {{2.0 * (0.5 - 1.0) / 2, 2.0 * (0.5 - 0.0) / 2, 0.0},
                          {2.0 * (1.0 / 3 - 0.5) / 2, 2.0 * (2.0 / 3 - 0.5) / 2, 0.0}};
  for (int i = 0; i < 2; ++i)
    for (int k = 0; k < 3; ++k) EXPECT_NEAR(logits.grad()[i][k].item<double>(), g[i][k], 1e-6) << i << "," << k;
  EXPECT_FALSE(torch::isnan(logits.grad()).any().item<bool>());
  // d/dP ||P - T|| / ||T|| = (P - T) / (||P - T|| ||T||).
  const torch::Tensor expected = (t.pos_pred - t.pos_true) / (std::sqrt(29.0) * std::sqrt(55.0));
  EXPECT_LT((pred.grad() - expected).abs().max().item<double>(), 1e-6);
}

TEST(Loss, PerfectPositionHasFiniteGradient) {
  Toy t;
  torch::Tensor pred = t.pos_true.clone().requires_grad_(true);
  sq::PoseLoss l = sq::pose_loss(t.logits, t.labels, pred, t.pos_true);
  EXPECT_EQ(l.position.item<double>(), 0.0);
  l.total.backward();
  EXPECT_FALSE(torch::isnan(pred.grad()).any().item<bool>());
}

TEST(Loss, RealBinsNoNanAndMaskedLogitsGetNoGradient) {
  sq::OrientationBins b(8);
  const torch::Tensor q = torch::tensor({1.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5}).reshape({2, 4});
  const torch::Tensor labels = b.soft_labels(q);
  torch::Tensor logits = torch::randn({2, b.count()}).requires_grad_(true);
  sq::PoseLoss l = sq::pose_loss(logits, labels, torch::ones({2, 3}), torch::full({2, 3}, 2.0f), 1.0, b.mask());
  l.total.backward();
  EXPECT_TRUE(std::isfinite(l.total.item<double>()));
  EXPECT_FALSE(torch::isnan(logits.grad()).any().item<bool>());
  const torch::Tensor masked_grad = logits.grad().index({torch::indexing::Slice(), ~b.mask()});
  EXPECT_EQ(masked_grad.abs().max().item<float>(), 0.0f);
}

TEST(Loss, FallsUnderSgdOnToyTarget) {
  torch::manual_seed(0);
  sq::OrientationBins b(8);
  const torch::Tensor q = torch::tensor({1.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.5, 0.5, 0.0, 1.0, 0.0, 0.0}).reshape({3, 4});
  const torch::Tensor labels = b.soft_labels(q);
  const torch::Tensor target = torch::tensor({0.5f, -0.2f, 10.0f, 0.0f, 0.3f, 7.0f, -1.0f, 1.0f, 20.0f}).reshape({3, 3});
  torch::Tensor logits = torch::zeros({3, b.count()}, torch::requires_grad());
  torch::Tensor pos = torch::zeros({3, 3}, torch::requires_grad());
  // lr 10 is below 2 / L for the CE (its Hessian in the logits has norm <= 1/2 per
  // sample, 1/(2B) for the batch mean), and moves the position 10 / ||T||_F ~ 0.4 m a
  // step, far less than the 23 m to the target: every step must lower the loss.
  torch::optim::SGD opt({logits, pos}, torch::optim::SGDOptions(10.0));
  std::vector<double> losses;
  for (int step = 0; step < 20; ++step) {
    opt.zero_grad();
    sq::PoseLoss l = sq::pose_loss(logits, labels, pos, target, 1.0, b.mask());
    losses.push_back(l.total.item<double>());
    l.total.backward();
    opt.step();
  }
  for (size_t i = 1; i < losses.size(); ++i) EXPECT_LT(losses[i], losses[i - 1]) << "step " << i;
  EXPECT_LT(losses.back(), 0.7 * losses.front()) << losses.front() << " -> " << losses.back();
}

TEST(Loss, RejectsMismatchedShapes) {
  Toy t;
  try {
    sq::pose_loss(t.logits, t.labels.slice(1, 0, 2), t.pos_pred, t.pos_true);
    FAIL() << "no error";
  } catch (const sq::Error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("soft labels"));
  }
  EXPECT_THROW(sq::pose_loss(t.logits, t.labels, t.pos_pred.slice(1, 0, 2), t.pos_true.slice(1, 0, 2)), sq::Error);
}

// Data parallel: the position term from sums over the processes is the global batch's.
TEST(PoseLoss, PositionTermOfTheGlobalBatchFromCrossProcessSums) {
  Toy t;
  auto p1 = t.pos_pred.clone().requires_grad_(), p2 = t.pos_pred.clone().requires_grad_();
  const auto plain = sq::pose_loss(t.logits, t.labels, p1, t.pos_true);
  const auto one = sq::pose_loss(t.logits, t.labels, p2, t.pos_true, 1.0, {}, [](const torch::Tensor& x) { return x; });
  EXPECT_NEAR(plain.position.item<double>(), one.position.item<double>(), 1e-6);
  plain.total.backward();
  one.total.backward();
  EXPECT_TRUE(torch::allclose(p1.grad(), p2.grad(), 1e-5, 1e-6));
  // Rank 0 of two holds row 0 (||P-T||^2 = 4, ||T||^2 = 30); rank 1 row 1 (25, 25).
  // Its term is the whole batch's sqrt(29 / 55), not its own 2 / sqrt(30).
  const auto rank0 = sq::pose_loss(t.logits.slice(0, 0, 1), t.labels.slice(0, 0, 1), t.pos_pred.slice(0, 0, 1),
                                   t.pos_true.slice(0, 0, 1), 1.0, {},
                                   [](const torch::Tensor& x) { return x + torch::tensor({25.0f, 25.0f}); });
  EXPECT_NEAR(rank0.position.item<double>(), std::sqrt(29.0 / 55.0), 1e-6);
}
