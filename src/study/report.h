// DIR/report.md of a study, from the files its stages wrote (never typed-in numbers):
// the Table I analogue (every model's validation ESA, e_q, e_t and its ESA against
// Float32, beside the paper's), whether the integer engine and csim rows equal the
// mixed row, the sensitivity figures, the bit-width map, the folding and resources at
// the target frame rate, and each stage's time, with the machine it ran on; the
// sensitivity methods' rankings and agreement, the allocation against the paper map at
// equal weight memory over two seeds (won, lost or tied within the seed spread), and a
// line per quantized model on its quantizers' health.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

namespace sq {

// The allocated map against the paper's over seeds (validation ESA, lower is better):
// the difference of the means (positive: the allocation is better) against the seed
// spread, sigma = sqrt(s_p^2 / n_p + s_a^2 / n_a) with s the sample standard deviations.
struct MapComparison {
  double paper_mean = 0, allocated_mean = 0, difference = 0, sigma = 0;
  std::string verdict;  // "won", "lost", or "tied" (|difference| <= sigma)
};
MapComparison compare_maps(const std::vector<double>& paper, const std::vector<double>& allocated);

// `state`: DIR/study.json (config and finished stages).
std::string study_report(const std::string& dir, const nlohmann::json& state);

}  // namespace sq
