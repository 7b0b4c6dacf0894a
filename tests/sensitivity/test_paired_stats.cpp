// The statistics of compare-maps on hand-made scores with known answers: the bootstrap
// mean and its interval, paired differences, and the verdicts (a clear difference is
// better / worse, identical maps are equivalent, one seed is inconclusive, noise wider
// than the margin is inconclusive).
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <random>

#include "sensitivity/paired_stats.h"
#include "support/test_support.h"

namespace {

// seeds x images scores around `level`, each seed shifted by its own offset (training
// noise shared by every image of a run) plus per-image spread.
sq::SeedImageScores scores(int seeds, int images, double level, double seed_sd, double image_sd, uint64_t rng_seed) {
  std::mt19937_64 rng(rng_seed);
  std::normal_distribution<double> seed_noise(0, seed_sd), image_noise(0, image_sd);
  sq::SeedImageScores s(seeds, std::vector<double>(images));
  for (auto& row : s) {
    const double offset = seed_noise(rng);
    for (auto& v : row) v = level + offset + image_noise(rng);
  }
  return s;
}

TEST(PairedStats, BootstrapMeanIsTheMeanOfSeedMeansAndItsIntervalCoversIt) {
  const sq::SeedImageScores s{{1, 2, 3}, {3, 4, 5}};
  const sq::Interval i = sq::bootstrap_mean(s, 0.95);
  EXPECT_DOUBLE_EQ(i.mean, 3.0);
  EXPECT_LT(i.low, 3.0);
  EXPECT_GT(i.high, 3.0);
  EXPECT_GE(i.low, 1.0);  // no resample can leave [min, max]
  EXPECT_LE(i.high, 5.0);
  // Constant scores: the interval is the point.
  const sq::Interval c = sq::bootstrap_mean({{0.5, 0.5}, {0.5, 0.5}}, 0.95);
  EXPECT_DOUBLE_EQ(c.low, 0.5);
  EXPECT_DOUBLE_EQ(c.high, 0.5);
  // Reproducible from its seed; a wider level gives a wider interval.
  const auto big = scores(5, 40, 1.0, 0.05, 0.2, 3);
  const sq::Interval a = sq::bootstrap_mean(big, 0.95), b = sq::bootstrap_mean(big, 0.95), n = sq::bootstrap_mean(big, 0.5);
  EXPECT_EQ(a.low, b.low);
  EXPECT_EQ(a.high, b.high);
  EXPECT_LT(a.low, n.low);
  EXPECT_GT(a.high, n.high);
}

TEST(PairedStats, AClearDifferenceIsBetterOrWorse) {
  // b: a baseline; a: the same runs 0.05 lower (better), plus small noise of its own.
  const auto b = scores(3, 60, 0.6, 0.02, 0.1, 11);
  auto a = b;
  std::mt19937_64 rng(5);
  std::normal_distribution<double> small(0, 0.005);
  for (auto& row : a)
    for (auto& v : row) v += -0.05 + small(rng);
  const sq::PairComparison ab = sq::compare_paired(a, b, 0.02);
  EXPECT_EQ(ab.verdict, sq::Verdict::Better) << ab.reason;
  EXPECT_NEAR(ab.difference95.mean, -0.05, 0.003);
  EXPECT_LT(ab.difference95.low, -0.05);
  EXPECT_LT(ab.difference95.high, 0);
  EXPECT_GT(ab.difference95.high, -0.05);
  EXPECT_THAT(ab.reason, ::testing::HasSubstr("below 0"));
  const sq::PairComparison ba = sq::compare_paired(b, a, 0.02);
  EXPECT_EQ(ba.verdict, sq::Verdict::Worse) << ba.reason;
  EXPECT_NEAR(ba.difference95.mean, 0.05, 0.003);
}

TEST(PairedStats, IdenticalMapsAreEquivalentAndOneSeedIsInconclusive) {
  const auto a = scores(3, 30, 0.6, 0.05, 0.2, 13);
  const sq::PairComparison same = sq::compare_paired(a, a, 0.02);
  EXPECT_EQ(same.verdict, sq::Verdict::Equivalent) << same.reason;
  EXPECT_EQ(same.difference90.low, 0);
  EXPECT_EQ(same.difference90.high, 0);
  // One seed: even a large difference says nothing about another training run.
  sq::SeedImageScores one{a[0]}, worse{a[0]};
  for (auto& v : worse[0]) v += 0.3;
  const sq::PairComparison c = sq::compare_paired(one, worse, 0.02);
  EXPECT_EQ(c.verdict, sq::Verdict::Inconclusive);
  EXPECT_THAT(c.reason, ::testing::HasSubstr("one seed"));
}

TEST(PairedStats, NoiseWiderThanTheMarginIsInconclusive) {
  // Two maps with the same mean but independent noise of 0.2 per image on 6 images.
  const auto a = scores(2, 6, 0.6, 0.05, 0.2, 17), b = scores(2, 6, 0.6, 0.05, 0.2, 19);
  const sq::PairComparison c = sq::compare_paired(a, b, 0.02);
  EXPECT_EQ(c.verdict, sq::Verdict::Inconclusive) << c.reason;
  EXPECT_LT(c.difference95.low, 0);
  EXPECT_GT(c.difference95.high, 0);
  // With a margin wider than the noise, the same data are equivalent.
  EXPECT_EQ(sq::compare_paired(a, b, 5.0).verdict, sq::Verdict::Equivalent);
}

TEST(PairedStats, MismatchedScoresAreNamedErrors) {
  EXPECT_THAT(sq::test::error_of([] { sq::bootstrap_mean({}, 0.95); }), ::testing::HasSubstr("no scores"));
  EXPECT_THAT(sq::test::error_of([] { sq::bootstrap_mean({{1, 2}, {1}}, 0.95); }),
              ::testing::HasSubstr("different numbers of images"));
  EXPECT_THAT(sq::test::error_of([] { sq::compare_paired({{1, 2}}, {{1, 2, 3}}, 0.02); }),
              ::testing::HasSubstr("a pair needs the same"));
  EXPECT_THAT(sq::test::error_of([] { sq::compare_paired({{1}}, {{1}}, 0); }), ::testing::HasSubstr("margin"));
}

}  // namespace
