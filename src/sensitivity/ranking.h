// Each method's ranking of the layers and how far it can be trusted:
//   - agreement between two methods: Spearman's rank correlation over the layers both
//     measured with the same probe, over all of them and over the top k of either;
//   - test-retest reliability of one method: the same correlations between two repeats
//     with different seeds (sensitivity run --repeat). Two methods cannot agree better
//     than sqrt(r_a r_b), the ceiling their reliabilities put on the correlation;
//   - per-bit checks: a Hessian method's predicted loss increase at each bit width against
//     the increase post-training probes (ptq) measured at that bit width.
#pragma once

#include <limits>
#include <map>
#include <string>
#include <vector>

#include "sensitivity/results.h"

namespace sq {

// Layer rows of one (method, layer, probe, base) but several repeats averaged into one:
// esa_score, e_q, e_t, val_loss and predicted_delta the means, delta_std the standard error
// of the mean prediction (sqrt(sum se^2) / R), merged_repeats = R. Baselines stay as
// they are (their spread is the noise). Order: first occurrence.
std::vector<SweepRow> mean_over_repeats(const std::vector<SweepRow>& rows);

struct RankedLayer {
  SweepRow row;      // averaged over the repeats
  double delta = 0;  // qat, ptq: run ESA - mean baseline ESA; hessian*: predicted increase at the probe
  double sigma = 0;  // its uncertainty (baseline spread x sqrt(1/R + 1/B); Hutchinson's standard error)
  std::map<int, double> by_repeat;  // repeat -> that repeat's delta
};

struct MethodRanking {
  std::string method;
  std::vector<double> baselines;  // qat, ptq: the baseline ESA of each repeat
  double spread = 0;              // their sample standard deviation
  std::vector<RankedLayer> layers;  // one per (layer, probe), most sensitive first
};

// One ranking per method present in `rows`, in the order of all_sweep_methods().
std::vector<MethodRanking> rank_methods(const std::vector<SweepRow>& rows);

// Spearman's rho of two equally long samples (average ranks for ties); NaN under 3 values
// or when one sample is constant.
double spearman(const std::vector<double>& a, const std::vector<double>& b);
// Spearman's rho over the items in the k largest of a or of b (where the allocation
// decides: the layers that get more bits); NaN under 3 such items.
double spearman_top_k(const std::vector<double>& a, const std::vector<double>& b, int k);

constexpr int kDefaultTopK = 10;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

struct Reliability {
  std::string method, probe;
  int repeat_a = 0, repeat_b = 1;  // the two lowest repeats with 3 or more layers in common
  int layers = 0;
  double rho = kNaN, rho_top = kNaN;  // over all common layers; over the top k of either
};
// Per method and probe measured by two repeats on at least 3 common layers.
std::vector<Reliability> test_retest(const std::vector<MethodRanking>& rankings, int top_k = kDefaultTopK);

struct MethodAgreement {
  std::string a, b, probe;
  int layers = 0;
  double rho = 0;
  double rho_top = kNaN;  // over the top k of either
  double ceiling = kNaN;  // sqrt(r_a r_b) from their test-retest rho (NaN: unknown, or one below 0)
};
// Every pair of methods with at least 3 layers measured by both at the same probe.
std::vector<MethodAgreement> method_agreements(const std::vector<MethodRanking>& rankings, int top_k = kDefaultTopK,
                                               const std::vector<Reliability>& reliabilities = {});

struct PerBitPoint {
  int layer = -1, bits = 0;
  double measured = 0;   // ptq: probe val loss - mean ptq baseline val loss
  double predicted = 0;  // the Hessian method's predicted loss increase at these bits
};
struct PerBitCheck {
  std::string method;       // hessian or hessian-int8
  std::string measured_by;  // ptq (batch norm re-estimated) or ptq-raw
  std::vector<PerBitPoint> points;
  int layers = 0;
  double rho = kNaN;                   // Spearman over all (layer, bits) points
  std::map<int, double> rho_at_bits;   // bits -> Spearman over the layers (3 or more)
  double median_ratio = kNaN;          // median of predicted / measured where measured > 0
};
// For each measuring method (ptq, ptq-raw) with baselines that have a val loss, and each
// Hessian method: the layers the probe measured at two or more weight bit widths (below
// 8), each probe against the prediction at its bits.
std::vector<PerBitCheck> per_bit_checks(const std::vector<SweepRow>& rows);

}  // namespace sq
