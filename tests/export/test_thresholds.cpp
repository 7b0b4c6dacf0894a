// The first export passes: datatypes of the integer graph and batch norm + scales +
// quantizer folded into MultiThreshold form, exactly equal to the requantizer.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <random>

#include "export/ir/datatype.h"
#include "export/ir/thresholds.h"

namespace {

TEST(IntType, NamesRangesAndPropagationByHand) {
  EXPECT_EQ(sq::IntType::for_range(-3, 3).name(), "INT3");
  EXPECT_EQ(sq::IntType::for_range(0, 15).name(), "UINT4");
  EXPECT_EQ(sq::IntType::for_range(0, 16).name(), "UINT5");
  EXPECT_EQ(sq::IntType::for_range(-8, 7).name(), "INT4");
  EXPECT_EQ(sq::IntType::for_range(-9, 0).name(), "INT5");
  EXPECT_EQ(sq::IntType::bipolar_type().name(), "BIPOLAR");
  const auto int4 = sq::IntType::of_codes(4, true), uint4 = sq::IntType::of_codes(4, false);
  EXPECT_EQ(sq::add_type(int4, int4).name(), "INT5");   // -16..14
  EXPECT_EQ(sq::add_type(uint4, uint4).name(), "UINT5");  // 0..30
  // sum w x with w = (3, -2, 1), x in UINT4: [-30, 60] -> INT7.
  const auto r = sq::accumulator_range({3, -2, 1}, uint4);
  EXPECT_EQ(r.lo, -30);
  EXPECT_EQ(r.hi, 60);
  EXPECT_EQ(sq::accumulator_type({{3, -2, 1}, {-1, -1, 0}}, uint4).name(), "INT7");
  // The widest layer of Mobile-URSONet at 8 bits: 1x1 conv over 960 channels of UINT8
  // inputs with INT8 narrow weights fits int32 with room to spare.
  const std::vector<std::vector<int64_t>> w(1, std::vector<int64_t>(960, 127));
  EXPECT_LE(sq::accumulator_type(w, sq::IntType::of_codes(8, false)).bits, 26);
}

// Every accumulator value of the range gives the requantizer's code.
void expect_exact(const sq::Requantizer& r, const sq::AccRange& acc) {
  const auto m = sq::fold_thresholds(r, acc);
  ASSERT_EQ(m.channels(), static_cast<int>(r.a.size()));
  for (int c = 0; c < m.channels(); ++c) {
    EXPECT_TRUE(std::is_sorted(m.thresholds[c].begin(), m.thresholds[c].end())) << "channel " << c;
    EXPECT_EQ(m.increasing[c], r.a[c] >= 0) << "channel " << c;
    for (int64_t v = acc.lo; v <= acc.hi; ++v)
      ASSERT_EQ(m.apply(c, v), r.apply_one(c, static_cast<double>(v))) << "channel " << c << " acc " << v;
  }
}

TEST(Thresholds, EqualTheRequantizerOnEveryAccumulatorValue) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (auto range : {sq::int_range(4, false, false), sq::int_range(4, true, false), sq::int_range(8, false, false),
                     sq::int_range(2, false, false)}) {
    sq::Requantizer r;
    r.out_scale = 0.37;
    r.range = range;
    for (int c = 0; c < 6; ++c) {
      r.a.push_back(0.003 * u(rng));  // both signs: negative gamma flips the direction
      r.b.push_back(2.0 * u(rng));
    }
    r.a.push_back(0.0);  // gamma 0 / a dead channel: a constant code
    r.b.push_back(0.9);
    r.a.push_back(0.0);
    r.b.push_back(-5.0);
    expect_exact(r, {-3000, 3000});
  }
}

TEST(Thresholds, ExactTiesAndClampedRanges) {
  // acc * 0.5 / 1.0 lands exactly on halves: ties round to even, as the requantizer.
  sq::Requantizer r;
  r.a = {0.5, -0.5};
  r.b = {0.0, 0.25};
  r.out_scale = 1.0;
  r.range = sq::int_range(4, false, false);
  expect_exact(r, {-40, 40});
  const auto m = sq::fold_thresholds(r, {-40, 40});
  // Increasing channel: code k from acc >= 2k - 1 except ties to even: 1 at acc 3 (1.5 -> 2)...
  EXPECT_EQ(m.apply(0, 1), 0);   // 0.5 -> 0
  EXPECT_EQ(m.apply(0, 3), 2);   // 1.5 -> 2
  EXPECT_EQ(m.apply(0, 40), 15); // clamped
}

}  // namespace
