// DIR/report.md of a study, from the files its stages wrote (never typed-in numbers):
// the Table I analogue (every model's validation ESA, e_q, e_t and its ESA against
// Float32, beside the paper's), whether the integer engine and csim rows equal the
// mixed row, the sensitivity figures, the bit-width map, the folding and resources at
// the target frame rate, and each stage's time, with the machine it ran on.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>

namespace sq {

// `state`: DIR/study.json (config and finished stages).
std::string study_report(const std::string& dir, const nlohmann::json& state);

}  // namespace sq
