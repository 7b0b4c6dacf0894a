// Statistics of a comparison of bit-width maps: every map trained with the same seeds
// and scored on the same images, so scores[s][i] (seed s, image i; ESA per image, lower
// is better) of two maps are paired. Confidence intervals come from a percentile
// bootstrap that resamples seeds and images (both with replacement, the same draws for
// both maps of a pair); the verdict of a pair is a significance test and an
// equivalence test (two one-sided tests, TOST) on the mean paired difference.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace sq {

using SeedImageScores = std::vector<std::vector<double>>;  // [seed][image]

struct BootstrapOptions {
  int resamples = 4000;
  uint64_t seed = 1;
};

struct Interval {
  double mean = 0, low = 0, high = 0;
};

// The mean over seeds of each seed's mean over images, and its `level` (e.g. 0.95)
// percentile interval. Every seed must score the same images.
Interval bootstrap_mean(const SeedImageScores& scores, double level, const BootstrapOptions& o = {});
// a - b, paired by seed and image.
Interval bootstrap_paired_difference(const SeedImageScores& a, const SeedImageScores& b, double level,
                                     const BootstrapOptions& o = {});

enum class Verdict { Better, Worse, Equivalent, Inconclusive };
std::string verdict_name(Verdict v);

struct PairComparison {
  Interval difference95;  // a - b: below 0 means a has the lower (better) ESA
  Interval difference90;  // the TOST interval: both one-sided tests at 5%
  Verdict verdict = Verdict::Inconclusive;
  std::string reason;  // one sentence, with the numbers
};

// a against b, lower ESA being better: Better when the 95% interval of a - b lies below
// 0, Worse when above; otherwise Equivalent when the 90% interval lies inside
// (-margin, +margin); else Inconclusive. With fewer than two seeds the seed-to-seed
// spread is unknown: Inconclusive whatever the numbers.
PairComparison compare_paired(const SeedImageScores& a, const SeedImageScores& b, double margin,
                              const BootstrapOptions& o = {});

}  // namespace sq
