// The sensitivity methods beside the QAT sweep (ptq, hessian), the noise they carry, and
// an allocation that does not move bits on noise.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <set>

#include "quant/weight_quantizer.h"
#include "sensitivity/allocate.h"
#include "sensitivity/methods.h"
#include "sensitivity/ranking.h"
#include "sensitivity/sweep.h"
#include "sensitivity/sweep_fixture.h"
#include "train/checkpoint.h"

namespace {

using sq::test::fresh_dir;
using sq::test::tiny_config;
using sq::test::tiny_float_checkpoint;

TEST(Hutchinson, ExactOnADiagonalHessianAndUnbiasedWithCrossTerms) {
  torch::manual_seed(3);
  auto x = torch::randn({5}, torch::requires_grad()), y = torch::randn({3}, torch::requires_grad());
  const auto a = torch::tensor({1.0, 2.0, 3.0, 4.0, 5.0}), b = torch::tensor({0.5, -1.0, 7.0});
  auto diagonal = [&] { return 0.5 * (a * x * x).sum() + 0.5 * (b * y * y).sum(); };
  const auto d = sq::hutchinson_samples(diagonal, {x, y}, 5);
  for (double v : d[0]) EXPECT_NEAR(v, 15.0, 1e-9);  // v^T diag(a) v = sum(a) for every +-1 vector
  for (double v : d[1]) EXPECT_NEAR(v, 6.5, 1e-9);
  // x0 * y0 couples the two tensors: each sample is off by +-1, the mean is not.
  auto coupled = [&] { return diagonal() + x[0] * y[0]; };
  const auto c = sq::hutchinson_samples(coupled, {x, y}, 400);
  double mean = 0;
  std::set<double> values;
  for (double v : c[0]) {
    mean += v / 400;
    values.insert(std::round(v * 1e6) / 1e6);
  }
  EXPECT_EQ(values, (std::set<double>{14.0, 16.0}));
  EXPECT_NEAR(mean, 15.0, 0.2);  // 4 standard errors
}

TEST(LayerSelection, RolesCoverEveryRoleEarlyMidwayAndLate) {
  const auto table = sq::LayerTable::build(sq::ModelConfig{});
  const auto layers = sq::parse_layer_list("roles", 52);
  EXPECT_EQ(layers, sq::representative_layers(table));
  std::set<std::string> roles;
  std::set<int> blocks;
  for (int i : layers) {
    roles.insert(sq::layer_role_name(table.at(i).role));
    blocks.insert(table.at(i).block);
  }
  EXPECT_EQ(roles, (std::set<std::string>{"first", "expand", "depthwise", "project", "last"}));
  EXPECT_EQ(blocks, (std::set<int>{0, 1, 3, 9, 17, 18}));
  EXPECT_EQ(layers.size(), 13u);
}

sq::SweepRow row(int layer, const std::string& probe, double esa, const std::string& method = "ptq", int repeat = 0) {
  const auto table = sq::LayerTable::build(sq::ModelConfig{});
  sq::SweepRow r;
  r.layer = layer;
  r.method = method;
  r.repeat = repeat;
  r.esa_score = esa;
  if (layer >= 0) {
    r.name = table.at(layer).name;
    r.params = table.at(layer).params;
    r.probe = probe;
  }
  return r;
}

TEST(LayerCosts, DeltasInsideTheBaselineSpreadAreNoise) {
  const auto table = sq::LayerTable::build(sq::ModelConfig{});
  // Baselines 0.50 and 0.52: spread (sample std) 0.01414, a single run against their
  // mean has sigma 0.01414 * sqrt(1.5) = 0.01732.
  const std::vector<sq::SweepRow> rows{row(-1, "", 0.50), row(-1, "", 0.52, "ptq", 1), row(0, "weight:1", 0.525),
                                       row(1, "weight:1", 0.61), row(3, "act:4", 0.56), row(5, "weight:1", 0.9, "qat")};
  double noise = 0;
  const auto c = sq::layer_costs(rows, table, sq::SweepMethod::Ptq, &noise);
  EXPECT_NEAR(noise, 0.02 / std::sqrt(2.0), 1e-12);
  const double sigma = 0.02 / std::sqrt(2.0) * std::sqrt(1.5);
  EXPECT_EQ(c[0].delta_at.at(1), 0.0);  // 0.015 < sigma
  EXPECT_NEAR(c[0].sigma_at.at(1), sigma, 1e-12);
  EXPECT_NEAR(c[1].delta_at.at(1), 0.10, 1e-12);
  EXPECT_NEAR(c[3].act_delta_at.at(4), 0.05, 1e-12);
  EXPECT_TRUE(c[5].delta_at.empty());  // a qat row is not a ptq sensitivity
  EXPECT_NEAR(sq::predicted_sigma(c[1], 3), sigma * (std::pow(4.0, -3) - std::pow(4.0, -8)) / (0.25 - std::pow(4.0, -8)),
              1e-12);
}

TEST(Allocate, KeepsTheReferenceMapWhenTheGainIsInsideTheUncertainty) {
  const auto table = sq::LayerTable::build(sq::ModelConfig{});
  const auto paper = sq::BitWidthConfig::preset("paper", table);
  std::vector<sq::LayerCost> costs(52);
  for (int i = 0; i < 52; ++i) {
    costs[i].params = table.at(i).params;
    costs[i].delta_at[3] = 0.001;
    costs[i].sigma_at[3] = 0.01;
  }
  // features.2's expand (1,536 weights): 4 bits there gain 0.02 * (1 - noise(4) / noise(3)),
  // paid for by layers 0-2 at 3 bits (the paper gives them 4, 6, 4).
  costs[3].delta_at[3] = 0.02;
  const double kbits = sq::weight_kbits(paper, table);
  const auto best = sq::allocate_budget(costs, table, kbits, {3, 4, 6, 8});
  const auto noisy = sq::keep_reference_unless_better(best, costs, table, paper);
  EXPECT_TRUE(noisy.kept_reference);
  EXPECT_EQ(noisy.config.to_json(), paper.to_json());
  EXPECT_GT(noisy.difference_sigma, 0.0);
  // With a tenth of the uncertainty the same gain is real.
  for (auto& c : costs) c.sigma_at[3] = 0.0001;
  const auto best2 = sq::allocate_budget(costs, table, kbits, {3, 4, 6, 8});
  const auto clear = sq::keep_reference_unless_better(best2, costs, table, paper);
  EXPECT_FALSE(clear.kept_reference);
  EXPECT_LT(clear.predicted_loss, clear.reference_loss - clear.difference_sigma);
  EXPECT_GT(clear.weight_bits[3], 3);
}

TEST(SweepMethods, PtqAndHessianRowsOnTheTinyModel) {
  sq::SweepConfig c;
  c.out = fresh_dir("sq_sweep_methods");
  c.init = tiny_float_checkpoint();
  c.layers = {0, 1, 51};
  c.train = tiny_config("");
  c.train.calib_steps = 1;
  c.ptq_images = 16;
  c.method = sq::SweepMethod::Ptq;
  const auto p = sq::run_sweep(c);
  EXPECT_EQ(p.ran, 5);  // two baselines (another re-estimation subset) and three layers
  c.method = sq::SweepMethod::Hessian;
  c.hessian_samples = 6;
  const auto h = sq::run_sweep(c);
  EXPECT_EQ(h.ran, 4);  // the Float32 baseline and three layers, in one pass
  EXPECT_EQ(sq::run_sweep(c).ran, 0);
  ASSERT_EQ(h.rows.size(), 9u);

  sq::LoadedCheckpoint init = sq::load_checkpoint(c.init);
  const auto& table = init.model->table();
  int ptq_rows = 0;
  for (const auto& r : h.rows) {
    EXPECT_TRUE(std::isfinite(r.esa_score)) << r.key();
    if (r.method == "ptq") {
      ++ptq_rows;
      EXPECT_GT(r.esa_score, 0) << r.key();
      EXPECT_GT(r.val_loss, 0) << r.key();
      EXPECT_EQ(r.epochs, 0);
    }
    if (r.method != "hessian" || r.is_baseline()) continue;
    // Omega(b) = Tr/n * ||Q_b(W) - W||^2: between bit widths only the error changes.
    const auto w = init.model->named_parameters(true).find(r.name + ".weight")->detach();
    auto err = [&](int bits) {
      sq::WeightQuantizerImpl q(sq::WeightQuantOptions{bits}, table.at(r.layer).cout);
      return (q.forward(w) - w).pow(2).sum().item<double>();
    };
    ASSERT_EQ(r.predicted_delta.size(), 8u);
    EXPECT_NE(r.predicted_delta.at(1), 0.0);
    for (int bits : {2, 4, 8})
      EXPECT_NEAR(r.predicted_delta.at(bits) / r.predicted_delta.at(1), err(bits) / err(1), 1e-6) << r.name;
    EXPECT_GT(r.delta_std, 0.0);
  }
  EXPECT_EQ(ptq_rows, 5);
  const auto costs = sq::layer_costs(h.rows, table, sq::SweepMethod::Hessian);
  EXPECT_EQ(costs[1].sigma_at.size(), 8u);
  EXPECT_TRUE(costs[2].delta_at.empty());
}

}  // namespace

namespace {

TEST(Ranking, SpearmanByHandAndAgreementOverCommonLayers) {
  EXPECT_DOUBLE_EQ(sq::spearman({1, 2, 3, 4}, {10, 20, 30, 40}), 1.0);
  EXPECT_DOUBLE_EQ(sq::spearman({1, 2, 3, 4}, {4, 3, 2, 1}), -1.0);
  // Ranks 1,2,3,4 against 1,3,2,4: 1 - 6 * 2 / (4 * 15) = 0.8.
  EXPECT_DOUBLE_EQ(sq::spearman({0.1, 0.2, 0.3, 0.4}, {1, 3, 2, 4}), 0.8);
  // Ties share the mean rank: (1, 2.5, 2.5, 4) against (1, 2, 3, 4).
  EXPECT_NEAR(sq::spearman({1, 2, 2, 3}, {1, 2, 3, 4}), 4.5 / std::sqrt(4.5 * 5.0), 1e-12);
  EXPECT_TRUE(std::isnan(sq::spearman({1, 2}, {1, 2})));

  std::vector<sq::SweepRow> rows{row(-1, "", 0.5, "qat"), row(-1, "", 0.5, "ptq")};
  const double qat[] = {0.9, 0.6, 0.7, 0.8}, ptq[] = {0.8, 0.55, 0.6, 0.7};
  for (int i = 0; i < 4; ++i) {
    rows.push_back(row(i, "weight:1", qat[i], "qat"));
    rows.push_back(row(i, "weight:1", ptq[i], "ptq"));
  }
  rows.push_back(row(9, "weight:1", 0.9, "ptq"));  // measured by one method only
  const auto rankings = sq::rank_methods(rows);
  ASSERT_EQ(rankings.size(), 2u);
  EXPECT_EQ(rankings[0].layers.front().row->layer, 0);
  EXPECT_EQ(rankings[1].layers.front().row->layer, 9);
  const auto agree = sq::method_agreements(rankings);
  ASSERT_EQ(agree.size(), 1u);
  EXPECT_EQ(agree[0].layers, 4);
  EXPECT_DOUBLE_EQ(agree[0].rho, 1.0);
}

}  // namespace
