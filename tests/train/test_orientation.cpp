#include <gtest/gtest.h>
#include <gmock/gmock.h>

#include <torch/torch.h>

#include <cmath>
#include <random>

#include "data/pose.h"
#include "train/orientation.h"
#include "util/error.h"

namespace {

constexpr double kPi = 3.14159265358979323846;
const double kC45 = std::sqrt(0.5);

Eigen::Quaterniond bin_quat(const sq::OrientationBins& b, int64_t i) {
  auto q = b.quaternions().accessor<double, 2>()[i];
  return Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
}

Eigen::Quaterniond row_quat(const torch::Tensor& t, int64_t i) {
  auto q = t.accessor<double, 2>()[i];
  return Eigen::Quaterniond(q[0], q[1], q[2], q[3]);
}

Eigen::Quaterniond random_quat(std::mt19937_64& rng) {
  std::normal_distribution<double> g;  // isotropic Gaussian in R^4 -> uniform on SO(3)
  Eigen::Quaterniond q(g(rng), g(rng), g(rng), g(rng));
  return q.normalized();
}

torch::Tensor to_tensor(const std::vector<Eigen::Quaterniond>& qs) {
  torch::Tensor t = torch::empty({static_cast<int64_t>(qs.size()), 4}, torch::kFloat64);
  for (size_t i = 0; i < qs.size(); ++i) {
    auto row = t.accessor<double, 2>()[i];
    row[0] = qs[i].w();
    row[1] = qs[i].x();
    row[2] = qs[i].y();
    row[3] = qs[i].z();
  }
  return t;
}

double deg(double rad) { return rad * 180.0 / kPi; }

// Same rotation up to sign, component by component.
void expect_same_rotation(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b, double tol = 1e-9) {
  const double s = a.dot(b) < 0 ? -1.0 : 1.0;
  EXPECT_NEAR(a.w(), s * b.w(), tol);
  EXPECT_NEAR(a.x(), s * b.x(), tol);
  EXPECT_NEAR(a.y(), s * b.y(), tol);
  EXPECT_NEAR(a.z(), s * b.z(), tol);
}

}  // namespace

TEST(Orientation, EulerConventionPinned) {
  const double d = kPi / 180.0;
  // Z-Y-X: yaw about z, pitch about y, roll about x; scalar first.
  expect_same_rotation(sq::quat_from_euler_zyx(90 * d, 0, 0), Eigen::Quaterniond(kC45, 0, 0, kC45));
  expect_same_rotation(sq::quat_from_euler_zyx(0, 90 * d, 0), Eigen::Quaterniond(kC45, 0, kC45, 0));
  expect_same_rotation(sq::quat_from_euler_zyx(0, 0, 90 * d), Eigen::Quaterniond(kC45, kC45, 0, 0));
  // Composition order q_z (x) q_y: yaw 90 then pitch 90 = (1/2)(1, -1, 1, 1) by hand:
  // (c,0,0,c)(c,0,c,0) = (c^2, -c^2, c^2, c^2).
  expect_same_rotation(sq::quat_from_euler_zyx(90 * d, 90 * d, 0), Eigen::Quaterniond(0.5, -0.5, 0.5, 0.5));
}

TEST(Orientation, BinIndexingAndGrid) {
  // N = 5: yaw, roll in {-180,-90,0,90,180}, pitch in {-90,-45,0,45,90};
  // index = (iy * N + ip) * N + ir.
  sq::OrientationBins b(5);
  ASSERT_EQ(b.count(), 125);
  ASSERT_EQ(b.quaternions().sizes(), (std::vector<int64_t>{125, 4}));
  EXPECT_EQ(b.quaternions().scalar_type(), torch::kFloat64);
  const double c225 = std::cos(kPi / 8), s225 = std::sin(kPi / 8);
  expect_same_rotation(bin_quat(b, (2 * 5 + 2) * 5 + 2), Eigen::Quaterniond(1, 0, 0, 0));          // 0,0,0
  expect_same_rotation(bin_quat(b, (3 * 5 + 2) * 5 + 2), Eigen::Quaterniond(kC45, 0, 0, kC45));    // yaw 90
  expect_same_rotation(bin_quat(b, (2 * 5 + 3) * 5 + 2), Eigen::Quaterniond(c225, 0, s225, 0));    // pitch 45
  expect_same_rotation(bin_quat(b, (2 * 5 + 2) * 5 + 3), Eigen::Quaterniond(kC45, kC45, 0, 0));    // roll 90
  expect_same_rotation(bin_quat(b, (0 * 5 + 2) * 5 + 2), Eigen::Quaterniond(0, 0, 0, 1));          // yaw -180
}

TEST(Orientation, RedundantCountsMatchSpec) {
  EXPECT_EQ(sq::OrientationBins(8).redundant_count(), 204);
  EXPECT_EQ(sq::OrientationBins(12).redundant_count(), 496);
  EXPECT_EQ(sq::OrientationBins(16).redundant_count(), 916);
  sq::OrientationBins b(16);
  EXPECT_EQ((~b.mask()).sum().item<int64_t>(), 916);
  EXPECT_EQ(b.usable_indices().size(0), 4096 - 916);
}

TEST(Orientation, MaskRuleByIndex) {
  const int n = 8;
  sq::OrientationBins b(n);
  auto idx = [&](int iy, int ip, int ir) { return (static_cast<int64_t>(iy) * n + ip) * n + ir; };
  auto usable = [&](int iy, int ip, int ir) { return b.mask()[idx(iy, ip, ir)].item<bool>(); };
  EXPECT_TRUE(usable(0, 3, 0));       // yaw -180, roll -180 kept
  EXPECT_FALSE(usable(n - 1, 3, 0));  // yaw 180
  EXPECT_FALSE(usable(2, 3, n - 1));  // roll 180
  EXPECT_FALSE(usable(2, 0, 2));      // pitch -90, yaw != -180
  EXPECT_FALSE(usable(2, n - 1, 2));  // pitch 90, yaw != -180
  EXPECT_TRUE(usable(0, 0, 2));       // pitch -90 at yaw -180 kept
  EXPECT_TRUE(usable(0, n - 1, 5));   // pitch 90 at yaw -180 kept
  EXPECT_FALSE(usable(0, n - 1, n - 1));  // ... except roll 180
  // Every masked bin duplicates some usable bin (same rotation up to sign): masking
  // loses no attitude.
  const torch::Tensor h = b.quaternions();
  const torch::Tensor dots = h.mm(h.index_select(0, b.usable_indices()).t()).abs().amax(1);  // [K]
  const torch::Tensor masked_best = dots.masked_select(~b.mask());
  EXPECT_GT(masked_best.min().item<double>(), 1 - 1e-12);
}

TEST(Orientation, BinsAreUnitQuaternions) {
  for (int n : {8, 16}) {
    sq::OrientationBins b(n);
    const torch::Tensor norms = b.quaternions().norm(2, 1);
    EXPECT_LT((norms - 1).abs().max().item<double>(), 1e-12) << "N = " << n;
  }
}

TEST(Orientation, SoftLabelSumsToOneZeroOnMaskedPeaksAtNearestBin) {
  std::mt19937_64 rng(7);
  for (int n : {8, 16}) {
    sq::OrientationBins b(n);
    std::vector<Eigen::Quaterniond> qs;
    for (int i = 0; i < 20; ++i) qs.push_back(random_quat(rng));
    const torch::Tensor p = b.soft_labels(to_tensor(qs).to(torch::kFloat32));
    ASSERT_EQ(p.sizes(), (std::vector<int64_t>{20, b.count()}));
    EXPECT_EQ(p.scalar_type(), torch::kFloat32);
    EXPECT_LT((p.sum(1) - 1).abs().max().item<double>(), 1e-5);
    EXPECT_EQ(p.masked_select((~b.mask()).unsqueeze(0).expand_as(p)).abs().max().item<float>(), 0.0f);
    EXPECT_GE(p.min().item<float>(), 0.0f);
    auto usable = b.mask().accessor<bool, 1>();
    for (size_t i = 0; i < qs.size(); ++i) {
      // Nearest usable bin by a plain loop over quat_angle.
      int64_t best = -1;
      double best_angle = 1e9;
      for (int64_t k = 0; k < b.count(); ++k) {
        if (!usable[k]) continue;
        const double a = sq::quat_angle(qs[i], bin_quat(b, k));
        if (a < best_angle) {
          best_angle = a;
          best = k;
        }
      }
      EXPECT_EQ(p[i].argmax().item<int64_t>(), best) << "N = " << n << ", sample " << i;
    }
  }
}

TEST(Orientation, SoftLabelMatchesFormulaForOneBin) {
  // q = a bin's own quaternion: that bin has d = 0 (weight exp(0) = 1); check the ratio
  // to another usable bin against the formula computed here in plain doubles.
  sq::OrientationBins b(8, 3.0);
  const int64_t i0 = b.usable_indices()[100].item<int64_t>(), i1 = b.usable_indices()[101].item<int64_t>();
  const Eigen::Quaterniond q = bin_quat(b, i0);
  const torch::Tensor p = b.soft_labels(to_tensor({q}));
  const double sigma2 = (3.0 / 8) * (3.0 / 8) / 12.0;
  const double d = sq::quat_angle(q, bin_quat(b, i1)) / kPi;
  const double expected_ratio = std::exp(-d * d / (2 * sigma2));
  EXPECT_NEAR(p[0][i1].item<double>() / p[0][i0].item<double>(), expected_ratio, 1e-5);
}

TEST(Orientation, DecodeSoftLabelRecoversQuaternion) {
  std::mt19937_64 rng(11);
  for (int n : {8, 16}) {
    sq::OrientationBins b(n);
    std::vector<Eigen::Quaterniond> qs;
    for (int i = 0; i < 200; ++i) qs.push_back(random_quat(rng));
    const torch::Tensor labels = b.soft_labels(to_tensor(qs));
    // log(label) as logits: softmax gives the label back (zeros -> -inf -> 0).
    const torch::Tensor dec = b.decode(labels.log());
    ASSERT_EQ(dec.sizes(), (std::vector<int64_t>{200, 4}));
    EXPECT_EQ(dec.scalar_type(), torch::kFloat64);
    double worst = 0, sum = 0;
    for (size_t i = 0; i < qs.size(); ++i) {
      const Eigen::Quaterniond d = row_quat(dec, i);
      EXPECT_NEAR(d.norm(), 1.0, 1e-9);
      EXPECT_GE(d.w(), 0.0);
      const double e = deg(sq::quat_angle(d, qs[i]));
      worst = std::max(worst, e);
      sum += e;
      // decode_probabilities on the same weights gives the same answer.
      if (i < 5) expect_same_rotation(b.decode_probabilities(labels[i]), d, 1e-6);
    }
    // Hard classification (nearest usable bin) as the yardstick, in plain loops.
    double nearest_sum = 0;
    auto usable = b.mask().accessor<bool, 1>();
    for (const auto& q : qs) {
      double best = 1e9;
      for (int64_t k = 0; k < b.count(); ++k)
        if (usable[k]) best = std::min(best, sq::quat_angle(q, bin_quat(b, k)));
      nearest_sum += deg(best);
    }
    std::printf("N=%d decode of soft labels: worst %.2f deg, mean %.2f deg (nearest bin: mean %.2f deg)\n", n,
                worst, sum / qs.size(), nearest_sum / qs.size());
    // The bins are 360/(N-1) degrees apart along yaw and roll; a soft label spreads
    // over its neighbours symmetrically about q, so the Markley average lands well
    // inside a quarter of the 360/N spacing, and on average beats the nearest bin.
    EXPECT_LT(worst, 90.0 / n) << "N = " << n;
    EXPECT_LT(sum, nearest_sum) << "N = " << n;
  }
}

TEST(Orientation, DecodeOneHotReturnsThatBin) {
  sq::OrientationBins b(8);
  const int64_t k = b.count();
  for (int64_t j : {b.usable_indices()[0].item<int64_t>(), b.usable_indices()[137].item<int64_t>(),
                    b.usable_indices()[b.usable_indices().size(0) - 1].item<int64_t>()}) {
    torch::Tensor probs = torch::zeros({k}, torch::kFloat64);
    probs[j] = 1.0;
    expect_same_rotation(b.decode_probabilities(probs), bin_quat(b, j), 1e-9);
    // Logits: a clear winner on bin j, and a huge logit on a masked bin that decode must ignore.
    torch::Tensor logits = torch::zeros({1, k});
    logits[0][j] = 60.0f;
    const int64_t masked = (~b.mask()).nonzero()[0][0].item<int64_t>();
    logits[0][masked] = 1000.0f;
    const torch::Tensor d = b.decode(logits);
    expect_same_rotation(row_quat(d, 0), bin_quat(b, j), 1e-6);
  }
}

TEST(Orientation, DecodeIsSignInvariantAndBatched) {
  // A bigger batch at N = 16 (K = 4096): rows decode independently.
  sq::OrientationBins b(16);
  std::mt19937_64 rng(3);
  std::vector<Eigen::Quaterniond> qs;
  for (int i = 0; i < 256; ++i) qs.push_back(random_quat(rng));
  const torch::Tensor q = to_tensor(qs);
  const torch::Tensor l1 = b.soft_labels(q), l2 = b.soft_labels(-q);
  EXPECT_LT((l1 - l2).abs().max().item<float>(), 1e-6f);
  const torch::Tensor all = b.decode(l1.log());
  const torch::Tensor one = b.decode(l1.slice(0, 77, 78).log());
  EXPECT_LT((all[77] - one[0]).abs().max().item<double>(), 1e-12);
}

TEST(Orientation, RejectsBadArguments) {
  EXPECT_THROW(sq::OrientationBins(1), sq::Error);
  EXPECT_THROW(sq::OrientationBins(8, 0.0), sq::Error);
  sq::OrientationBins b(8);
  try {
    b.decode(torch::zeros({2, 100}));
    FAIL() << "no error";
  } catch (const sq::Error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("512"));
  }
  EXPECT_THROW(b.soft_labels(torch::zeros({2, 3})), sq::Error);
}
