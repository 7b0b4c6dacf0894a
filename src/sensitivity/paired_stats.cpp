#include "sensitivity/paired_stats.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <random>

#include "util/error.h"

namespace sq {

namespace {

void check_shape(const SeedImageScores& s, const char* who) {
  SQ_CHECK(!s.empty() && !s[0].empty(), who << ": no scores (at least one seed and one image are needed)");
  for (const auto& row : s)
    SQ_CHECK(row.size() == s[0].size(), who << ": seeds scored different numbers of images (" << row.size() << " and "
                                            << s[0].size() << ")");
}

double mean_of(const SeedImageScores& s, const std::vector<size_t>& seeds, const std::vector<size_t>& images) {
  double total = 0;
  for (size_t k : seeds) {
    double row = 0;
    for (size_t i : images) row += s[k][i];
    total += row / static_cast<double>(images.size());
  }
  return total / static_cast<double>(seeds.size());
}

std::vector<size_t> all(size_t n) {
  std::vector<size_t> v(n);
  for (size_t i = 0; i < n; ++i) v[i] = i;
  return v;
}

// The percentile interval of the statistic over resampled (seeds, images).
Interval bootstrap(const SeedImageScores& s, double level, const BootstrapOptions& o) {
  SQ_CHECK(level > 0 && level < 1, "bootstrap: confidence level " << level << " is outside (0, 1)");
  SQ_CHECK(o.resamples >= 100, "bootstrap: " << o.resamples << " resamples are too few (at least 100)");
  const size_t n_seeds = s.size(), n_images = s[0].size();
  Interval r;
  r.mean = mean_of(s, all(n_seeds), all(n_images));
  std::mt19937_64 rng(o.seed);
  std::uniform_int_distribution<size_t> seed_of(0, n_seeds - 1), image_of(0, n_images - 1);
  std::vector<double> stats(o.resamples);
  std::vector<size_t> seeds(n_seeds), images(n_images);
  for (int b = 0; b < o.resamples; ++b) {
    for (auto& k : seeds) k = seed_of(rng);
    for (auto& i : images) i = image_of(rng);
    stats[b] = mean_of(s, seeds, images);
  }
  std::sort(stats.begin(), stats.end());
  const double tail = (1 - level) / 2;
  auto at = [&](double q) {
    const double pos = q * static_cast<double>(stats.size() - 1);
    const size_t lo = static_cast<size_t>(std::floor(pos));
    const size_t hi = std::min(lo + 1, stats.size() - 1);
    return stats[lo] + (pos - static_cast<double>(lo)) * (stats[hi] - stats[lo]);
  };
  r.low = at(tail);
  r.high = at(1 - tail);
  return r;
}

std::string fmt(const char* f, double a, double b, double c) {
  char buf[160];
  std::snprintf(buf, sizeof buf, f, a, b, c);
  return buf;
}

}  // namespace

Interval bootstrap_mean(const SeedImageScores& scores, double level, const BootstrapOptions& o) {
  check_shape(scores, "bootstrap");
  return bootstrap(scores, level, o);
}

Interval bootstrap_paired_difference(const SeedImageScores& a, const SeedImageScores& b, double level,
                                     const BootstrapOptions& o) {
  check_shape(a, "paired bootstrap");
  check_shape(b, "paired bootstrap");
  SQ_CHECK(a.size() == b.size() && a[0].size() == b[0].size(),
           "paired bootstrap: the maps were scored on " << a.size() << " x " << a[0].size() << " and " << b.size() << " x "
                                                        << b[0].size() << " (seeds x images); a pair needs the same");
  SeedImageScores d(a.size(), std::vector<double>(a[0].size()));
  for (size_t k = 0; k < a.size(); ++k)
    for (size_t i = 0; i < a[k].size(); ++i) d[k][i] = a[k][i] - b[k][i];
  return bootstrap(d, level, o);  // the same draws resample both maps: the pairs stay pairs
}

std::string verdict_name(Verdict v) {
  switch (v) {
    case Verdict::Better: return "better";
    case Verdict::Worse: return "worse";
    case Verdict::Equivalent: return "equivalent";
    case Verdict::Inconclusive: return "inconclusive";
  }
  return "?";
}

PairComparison compare_paired(const SeedImageScores& a, const SeedImageScores& b, double margin,
                              const BootstrapOptions& o) {
  SQ_CHECK(margin > 0, "compare: the equivalence margin " << margin << " must be above 0");
  PairComparison c;
  c.difference95 = bootstrap_paired_difference(a, b, 0.95, o);
  c.difference90 = bootstrap_paired_difference(a, b, 0.90, o);
  const Interval& d = c.difference95;
  if (a.size() < 2) {
    c.verdict = Verdict::Inconclusive;
    c.reason = "one seed: the spread between training runs is unknown";
  } else if (d.high < 0) {
    c.verdict = Verdict::Better;
    c.reason = fmt("ESA difference %+.4f, 95%% CI [%+.4f, %+.4f] below 0", d.mean, d.low, d.high);
  } else if (d.low > 0) {
    c.verdict = Verdict::Worse;
    c.reason = fmt("ESA difference %+.4f, 95%% CI [%+.4f, %+.4f] above 0", d.mean, d.low, d.high);
  } else if (c.difference90.low > -margin && c.difference90.high < margin) {
    c.verdict = Verdict::Equivalent;
    c.reason = fmt("90%% CI [%+.4f, %+.4f] inside +-%.4f (TOST)", c.difference90.low, c.difference90.high, margin);
  } else {
    c.verdict = Verdict::Inconclusive;
    c.reason = fmt("95%% CI [%+.4f, %+.4f] spans 0 and the 90%% CI is not inside +-%.4f", d.low, d.high, margin);
  }
  return c;
}

}  // namespace sq
