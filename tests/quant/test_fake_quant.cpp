// Quantizer arithmetic (SPEC section 5): exact grids, Brevitas/libtorch equality,
// round half to even, clamping, straight-through and LSQ scale gradients.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <set>

#include "quant/act_quantizer.h"
#include "quant/fake_quant.h"
#include "quant/weight_quantizer.h"
#include "sensitivity/methods.h"
#include "support/test_support.h"

namespace {

using sq::IntRange;

torch::Tensor random_weight() {
  torch::manual_seed(3);
  return torch::randn({16, 8, 3, 3}) * torch::rand({16, 1, 1, 1});
}

TEST(IntRange, NarrowSignedFullSignedUnsigned) {
  EXPECT_EQ(sq::int_range(3, true, true).qmin, -3);
  EXPECT_EQ(sq::int_range(3, true, true).qmax, 3);
  EXPECT_EQ(sq::int_range(4, true, false).qmin, -8);
  EXPECT_EQ(sq::int_range(4, true, false).qmax, 7);
  EXPECT_EQ(sq::int_range(4, false, false).qmin, 0);
  EXPECT_EQ(sq::int_range(4, false, false).qmax, 15);
}

TEST(WeightQuantizer, ExactPerChannelGridsForEveryBitWidth) {
  const auto w = random_weight();
  for (int bits = 1; bits <= 8; ++bits) {
    SCOPED_TRACE("bits " + std::to_string(bits));
    sq::WeightQuantOptions o;
    o.bits = bits;
    sq::WeightQuantizer q(o, w.size(0));
    const auto wq = q->forward(w).detach();
    const auto s = q->scale(w).detach();
    const auto codes = q->codes(w);
    // w^ is exactly code * s_c, codes are integers in the narrow range.
    EXPECT_TRUE(torch::equal(wq, codes * s.reshape({-1, 1, 1, 1})));
    EXPECT_TRUE(torch::equal(codes, torch::round(codes)));
    const double qmax = bits == 1 ? 1 : (1 << (bits - 1)) - 1;
    EXPECT_LE(codes.abs().max().item<double>(), qmax);
    if (bits == 1) EXPECT_EQ(codes.eq(0).sum().item<int64_t>(), 0);  // +-1 only
    for (int64_t c = 0; c < w.size(0); ++c) {
      auto levels = std::get<0>(torch::_unique(wq[c].flatten()));
      EXPECT_LE(levels.numel(), bits == 1 ? 2 : (1 << bits) - 1);
      if (bits >= 2) {
        EXPECT_FLOAT_EQ(wq[c].abs().max().item<float>(), w[c].abs().max().item<float>());
      } else {
        EXPECT_FLOAT_EQ(s[c].item<float>(), w[c].abs().mean().item<float>());
      }
    }
    if (bits >= 2) {
      // libtorch's own per-channel fake quantization at the same scales.
      const auto ref = torch::fake_quantize_per_channel_affine(w, s, torch::zeros({w.size(0)}, torch::kInt), 0,
                                                               -static_cast<int64_t>(qmax), static_cast<int64_t>(qmax));
      EXPECT_TRUE(torch::equal(wq, ref));
    }
  }
}

TEST(WeightQuantizer, BinarizedSignOfZeroIsPlusOneAndConstScale) {
  sq::WeightQuantOptions o;
  o.bits = 1;
  o.binary = sq::BinaryScaleMode::Const;
  sq::WeightQuantizer q(o, 2);
  const auto w = torch::tensor({0.0f, -0.3f, 0.2f, 0.0f}).reshape({2, 2, 1, 1});
  const auto wq = q->forward(w);
  EXPECT_TRUE(torch::allclose(wq.flatten(), torch::tensor({0.1f, -0.1f, 0.1f, 0.1f})));
}

TEST(WeightQuantizer, StraightThroughAndLearnedScaleGradient) {
  for (auto mode : {sq::WeightScaleMode::Stats, sq::WeightScaleMode::Learned}) {
    sq::WeightQuantOptions o;
    o.bits = 3;
    o.scale = mode;
    sq::WeightQuantizer q(o, 16);
    auto w = random_weight().requires_grad_(true);
    q->forward(w).sum().backward();
    ASSERT_TRUE(w.grad().defined());
    EXPECT_GT(w.grad().abs().sum().item<double>(), 0);
    if (mode == sq::WeightScaleMode::Learned) {
      auto s = q->named_parameters()["scale"];
      ASSERT_TRUE(s.grad().defined());
      EXPECT_GT(s.grad().abs().sum().item<double>(), 0);
      // Initialized from the stats on first use.
      EXPECT_TRUE(torch::allclose(s.detach(), std::get<0>(w.detach().abs().flatten(1).max(1)) / 3));
      // The scale the weights are quantized with is the parameter, bit for bit.
      EXPECT_TRUE(torch::equal(q->scale(w).detach(), s.detach()));
    }
  }
}

// The fused stats-scale weight quantizer (one pass forward and backward) equals the
// libtorch composition it replaces: the same values bit for bit, the same gradient up
// to float rounding of its sums, the max's gradient on the largest |w|; an all-zero
// channel stays 0 with no NaN.
TEST(WeightQuantizer, FusedStatsPathEqualsTheLibtorchComposition) {
  for (int bits : {2, 3, 4, 6, 8}) {
    SCOPED_TRACE(bits);
    const IntRange r = sq::int_range(bits, true, true);
    auto w0 = random_weight();
    w0[5].zero_();
    auto upstream = torch::randn_like(w0);
    auto w1 = w0.clone().requires_grad_(true), w2 = w0.clone().requires_grad_(true);
    const auto fused = sq::fake_quant_per_channel_stats(w1, r, 1e-12);
    const auto s = std::get<0>(w2.abs().flatten(1).max(1)).clamp_min(1e-12) / static_cast<double>(r.qmax);
    const auto composed = sq::fake_quant_per_channel(w2, s, r);
    EXPECT_TRUE(torch::equal(fused, composed));
    EXPECT_EQ(fused[5].abs().sum().item<float>(), 0.0f);
    (fused * upstream).sum().backward();
    (composed * upstream).sum().backward();
    EXPECT_FALSE(w1.grad().isnan().any().item<bool>());
    EXPECT_TRUE(torch::allclose(w1.grad(), w2.grad(), 1e-4, 1e-5))
        << (w1.grad() - w2.grad()).abs().max().item<double>();
    // The gradient through the max is there: it differs from plain straight-through.
    EXPECT_GT((w1.grad() - upstream).abs().max().item<double>(), 1e-3);
  }
}

TEST(FakeQuant, RoundHalfToEvenAtExactTies) {
  // s = 0.25 is exact, so x / s lands exactly on the halves.
  const auto s = torch::tensor(0.25f);
  const auto x = torch::tensor({0.125f, 0.375f, 0.625f, -0.125f, -0.375f, -0.625f});
  const auto expect = torch::tensor({0.0f, 2.0f, 2.0f, 0.0f, -2.0f, -2.0f}) * 0.25f;
  const IntRange r = sq::int_range(4, true, false);
  EXPECT_TRUE(torch::equal(sq::fake_quant_per_tensor(x, s, r), expect));                    // fused kernel
  EXPECT_TRUE(torch::equal(sq::fake_quant_per_tensor(x.to(torch::kDouble), s, r),          // libtorch ops
                           expect.to(torch::kDouble)));
  EXPECT_TRUE(torch::equal(sq::fake_quant_per_channel(x.reshape({6, 1}), s.expand({6}), r), expect.reshape({6, 1})));
}

TEST(FakeQuant, ClampsAndMatchesLibtorchPerTensor) {
  torch::manual_seed(4);
  const auto x = torch::randn({3, 5, 17, 19}) * 3;  // well beyond the range at this scale
  const float s = 0.07f;
  for (bool is_signed : {false, true}) {
    const IntRange r = sq::int_range(4, is_signed, false);
    const auto y = sq::fake_quant_per_tensor(x, torch::tensor(s), r);
    EXPECT_TRUE(torch::equal(y, torch::fake_quantize_per_tensor_affine(x, s, 0, r.qmin, r.qmax)));
    EXPECT_FLOAT_EQ(y.max().item<float>(), r.qmax * s);
    EXPECT_FLOAT_EQ(y.min().item<float>(), r.qmin * s);
  }
}

TEST(FakeQuant, StraightThroughInsideZeroOutsideAndLsqScaleGradient) {
  const IntRange r = sq::int_range(2, false, false);  // codes 0..3
  const double s0 = 0.5;
  // x / s: -1 (below), 0.3, 1.2, 2.5 (tie, to even 2), 3 (edge, inside), 4 (above)
  const std::vector<float> v = {-0.5f, 0.15f, 0.6f, 1.25f, 1.5f, 2.0f};
  for (auto dtype : {torch::kFloat, torch::kDouble}) {  // fused kernel and libtorch ops
    auto x = torch::tensor(v).to(dtype).requires_grad_(true);
    auto s = torch::tensor(s0).to(dtype).requires_grad_(true);
    auto y = sq::fake_quant_per_tensor(x, s, r);
    EXPECT_TRUE(torch::allclose(y.detach(), torch::tensor({0.0, 0.0, 0.5, 1.0, 1.5, 1.5}).to(dtype)));
    y.sum().backward();
    EXPECT_TRUE(torch::equal(x.grad(), torch::tensor({0.0, 1.0, 1.0, 1.0, 1.0, 0.0}).to(dtype)));
    // dy/ds: bound 0 below; q - x/s inside: (0-0.3) + (1-1.2) + (2-2.5) + (3-3); bound 3 above.
    EXPECT_NEAR(s.grad().item<double>(), 0.0 - 0.3 - 0.2 - 0.5 + 0.0 + 3.0, 1e-6);
  }
}

TEST(FakeQuant, TwiceDifferentiableCompositionHasTheSameValuesGradientsAndAHessian) {
  const IntRange r = sq::int_range(2, false, false);
  const std::vector<float> v = {-0.5f, 0.15f, 0.6f, 1.25f, 1.5f, 2.0f};
  {
    sq::TwiceDifferentiableQuant composed;
    EXPECT_TRUE(sq::TwiceDifferentiableQuant::active());
    auto x = torch::tensor(v).requires_grad_(true);
    auto s = torch::tensor(0.5f).requires_grad_(true);
    auto y = sq::fake_quant_per_tensor(x, s, r);
    EXPECT_TRUE(torch::equal(y.detach(), torch::tensor({0.0f, 0.0f, 0.5f, 1.0f, 1.5f, 1.5f})));
    y.sum().backward();
    EXPECT_TRUE(torch::equal(x.grad(), torch::tensor({0.0f, 1.0f, 1.0f, 1.0f, 1.0f, 0.0f})));
    EXPECT_NEAR(s.grad().item<double>(), 0.0 - 0.3 - 0.2 - 0.5 + 0.0 + 3.0, 1e-6);
    // The stats weight quantizer: the fused kernel's values exactly.
    const auto w = random_weight();
    const IntRange r4 = sq::int_range(4, true, true);
    const auto a = sq::fake_quant_per_channel_stats(w, r4, 1e-12);
    sq::TwiceDifferentiableQuant nested;
    EXPECT_TRUE(torch::equal(a, sq::fake_quant_per_channel_stats(w, r4, 1e-12)));
  }
  EXPECT_FALSE(sq::TwiceDifferentiableQuant::active());  // restored when the guard ends
  // f(x) = sum fq(x)^2 has Hessian 2 (straight through) on the codes inside the range, 0
  // outside: v^T H v = 2 x (elements inside) for every +-1 vector v, by double backward.
  torch::manual_seed(5);
  const auto x0 = torch::randn({4000});
  const IntRange r8 = sq::int_range(8, true, false);
  const auto scale = torch::tensor(0.01f);  // inside: |x| <= 1.27 or so
  const double inside = ((x0 / 0.01f >= r8.qmin).logical_and(x0 / 0.01f <= r8.qmax)).sum().item<double>();
  ASSERT_GT(inside, 1000);
  ASSERT_LT(inside, 3900);
  sq::TwiceDifferentiableQuant composed;
  auto x = x0.clone().requires_grad_(true);
  const auto samples =
      sq::hutchinson_samples([&] { return sq::fake_quant_per_tensor(x, scale, r8).pow(2).sum(); }, {x}, 3);
  for (double v : samples[0]) EXPECT_NEAR(v, 2 * inside, 1e-3);
}

TEST(ActQuantizer, CalibrationSetsScaleFromPercentile) {
  sq::ActQuantOptions o;
  o.bits = 4;
  sq::ActQuantizer q(o);
  q->start_calibration(sq::Calibration::Percentile);
  const auto x = torch::arange(0, 100001, torch::kFloat) / 1000;  // 0..100
  auto y = q->forward(x - 50);  // unsigned: ReLU'd while calibrating
  EXPECT_EQ(y.min().item<float>(), 0.0f);
  EXPECT_TRUE(q->finish_calibration());
  // 99.999th percentile of max(x - 50, 0): rank 0.99999 * 100000 = 99999 -> 49.999.
  EXPECT_NEAR(q->scale_value(), 49.999 / 15, 1e-5);
  EXPECT_NEAR(sq::percentile(torch::arange(0, 100, torch::kFloat), 99), 98.01, 1e-4);
}

// The collapse mechanism: at 4 bits a percentile scale spent on the far tail of a
// heavy-tailed activation (log-normal here) rounds the bulk to 0; the MSE scale is the
// best of its candidates and keeps most of it.
TEST(ActQuantizer, MseCalibrationKeepsTheBulkWhereThePercentileRoundsItToZero) {
  torch::manual_seed(5);
  const auto x = torch::exp(torch::randn({200000}));
  auto calibrated = [&](sq::Calibration how) {
    sq::ActQuantOptions o;
    o.bits = 4;
    sq::ActQuantizer q(o);
    q->start_calibration(how);
    q->forward(x);
    EXPECT_TRUE(q->finish_calibration());
    return q;
  };
  auto zeros = [&](sq::ActQuantizer& q) { return (torch::round(x / q->scale_value()) == 0).to(torch::kFloat).mean().item<double>(); };
  auto pct = calibrated(sq::Calibration::Percentile), mse = calibrated(sq::Calibration::Mse);
  const double p = sq::percentile(x, 99.999);
  EXPECT_NEAR(pct->scale_value(), p / 15, 1e-6 * p);
  EXPECT_GT(zeros(pct), 0.75);
  EXPECT_LT(zeros(mse), 0.5);
  // The chosen scale is the least-error candidate p * k / 40 / 15 (every value measured:
  // 200,000 is under the subsampling limit).
  auto error = [&](double s) { return (torch::round(x / s).clamp(0, 15) * s - x).pow(2).sum().item<double>(); };
  double best = 1e300, best_s = 0;
  for (int k = 1; k <= 40; ++k) {
    const double s = p * k / 40 / 15;
    if (error(s) < best) best = error(s), best_s = s;
  }
  EXPECT_NEAR(mse->scale_value(), best_s, 1e-6 * best_s);
  EXPECT_LT(best, error(pct->scale_value()));
  EXPECT_EQ(sq::parse_calibration("mse"), sq::Calibration::Mse);
  EXPECT_THAT(sq::test::error_of([] { sq::parse_calibration("max"); }), ::testing::HasSubstr("'max'"));
}

}  // namespace

// The learned scale lives in the log domain: its gradient is LSQ's divided by s, so a
// small SGD step moves s as LSQ's raw step would (to second order), and a step that
// would take a raw scale through zero (here -2 s) leaves s exp(-2) > 0. Every value of
// x clips at the top, so dL/ds = qmax per value and LSQ's g = 1 / sqrt(256 * qmax).
TEST(ActQuantizer, ALogDomainScaleTakesLsqStepsAndNeverCrossesZero) {
  sq::ActQuantOptions o;
  o.bits = 4;  // qmax 15
  const double s = 0.1, g = 1.0 / std::sqrt(256.0 * 15), lsq_gradient = g * 4 * 256 * 15;
  auto stepped = [&](double raw_step) {
    sq::ActQuantizer q(o);
    q->set_scale(s);
    EXPECT_EQ(q->named_parameters().size(), 1u);
    auto u = q->named_parameters()["log_scale"];
    EXPECT_EQ(u.scalar_type(), torch::kFloat64);
    torch::optim::SGD sgd(q->parameters(), torch::optim::SGDOptions(raw_step / lsq_gradient));
    q->forward(torch::full({4, 256}, 10.0f)).sum().backward();
    EXPECT_NEAR(u.grad().item<double>(), lsq_gradient / s, 1e-3);
    sgd.step();
    return q->scale_value();
  };
  const double small = stepped(0.01 * s);  // LSQ's raw step: s - 0.01 s
  EXPECT_NEAR(small, s * std::exp(-0.01), 1e-7);
  EXPECT_NEAR(small, s - 0.01 * s, 0.5 * 0.01 * 0.01 * s * 1.01);
  const double big = stepped(2 * s);  // raw: s - 2 s = -s
  EXPECT_GT(big, 0);
  EXPECT_NEAR(big, s * std::exp(-2.0), 1e-7);
}
