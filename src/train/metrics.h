// ESA SPEED metrics and Kelvins submission files.
//   e_t = ||t - t^|| (m), e_t_norm = e_t / ||t||, e_q = 2 acos(min(1, |<q, q^>|)) (rad),
//   ESA score = mean(e_q) + mean(e_t_norm).
#pragma once

#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "data/pose.h"

namespace sq {

struct PoseMetrics {
  double esa_score = 0, e_q_deg = 0, e_t_m = 0, e_t_norm = 0;
  int64_t count = 0;
};
// {"esa_score", "e_q_deg", "e_t_m", "count"} (+ "e_t_norm").
nlohmann::json metrics_to_json(const PoseMetrics& m);

class MetricsAccumulator {
 public:
  void add(const Pose& predicted, const Pose& truth);
  PoseMetrics result() const;
  // The sums behind result(), to add up accumulators of several processes.
  std::vector<double> sums() const;
  static MetricsAccumulator from_sums(const std::vector<double>& sums);

 private:
  double sum_eq_rad_ = 0, sum_et_ = 0, sum_et_norm_ = 0;
  int64_t n_ = 0;
};

struct Prediction {
  std::string filename;
  Pose pose;
};

// Kelvins CSV: rows "filename,q0,q1,q2,q3,x,y,z", no header. Written atomically.
void write_submission_csv(const std::string& path, const std::vector<Prediction>& rows);
// Errors name the file, the line and what was wrong.
std::vector<Prediction> read_submission_csv(const std::string& path);
// Every labeled entry of the label file must have exactly one prediction (by filename).
PoseMetrics score_submission(const std::string& csv_path, const std::string& labels_json);

}  // namespace sq
