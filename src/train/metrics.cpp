#include "train/metrics.h"

#include <algorithm>
#include <charconv>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "data/dataset.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr const char* kColumns[] = {"filename", "q0", "q1", "q2", "q3", "x", "y", "z"};

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t");
  if (b == std::string::npos) return "";
  return s.substr(b, s.find_last_not_of(" \t") - b + 1);
}

std::vector<std::string> split_commas(const std::string& line) {
  std::vector<std::string> out;
  std::string::size_type start = 0;
  while (true) {
    const auto c = line.find(',', start);
    out.push_back(trim(line.substr(start, c == std::string::npos ? std::string::npos : c - start)));
    if (c == std::string::npos) return out;
    start = c + 1;
  }
}

// Shortest text that reads back to exactly the same double.
void append_number(std::string& out, double v) {
  char buf[64];
  const auto r = std::to_chars(buf, buf + sizeof(buf), v);
  out.append(buf, r.ptr);
}

// Lists up to `limit` names, then how many more.
std::string name_list(const std::vector<std::string>& names, size_t limit = 5) {
  std::ostringstream os;
  for (size_t i = 0; i < names.size() && i < limit; ++i) os << (i ? ", " : "") << "'" << names[i] << "'";
  if (names.size() > limit) os << " and " << names.size() - limit << " more";
  return os.str();
}

}  // namespace

nlohmann::json metrics_to_json(const PoseMetrics& m) {
  return {{"esa_score", m.esa_score}, {"e_q_deg", m.e_q_deg}, {"e_t_m", m.e_t_m},
          {"e_t_norm", m.e_t_norm},   {"count", m.count}};
}

void MetricsAccumulator::add(const Pose& predicted, const Pose& truth) {
  const double t_norm = truth.t.norm();
  SQ_CHECK(t_norm > 0, "metrics: a ground-truth position is the zero vector (e_t_norm = e_t / ||t|| is undefined)");
  const double e_t = (predicted.t - truth.t).norm();
  sum_eq_rad_ += quat_angle(predicted.q, truth.q);
  sum_et_ += e_t;
  sum_et_norm_ += e_t / t_norm;
  ++n_;
}

PoseMetrics MetricsAccumulator::result() const {
  PoseMetrics m;
  m.count = n_;
  if (n_ == 0) return m;
  const double n = static_cast<double>(n_);
  const double e_q = sum_eq_rad_ / n;
  m.e_t_norm = sum_et_norm_ / n;
  m.e_q_deg = e_q * 180.0 / kPi;
  m.e_t_m = sum_et_ / n;
  m.esa_score = e_q + m.e_t_norm;
  return m;
}

std::vector<double> MetricsAccumulator::sums() const {
  return {sum_eq_rad_, sum_et_, sum_et_norm_, static_cast<double>(n_)};
}

MetricsAccumulator MetricsAccumulator::from_sums(const std::vector<double>& s) {
  SQ_CHECK(s.size() == 4, "metrics: expected 4 sums, got " << s.size());
  MetricsAccumulator a;
  a.sum_eq_rad_ = s[0];
  a.sum_et_ = s[1];
  a.sum_et_norm_ = s[2];
  a.n_ = static_cast<int64_t>(std::llround(s[3]));
  return a;
}

void write_submission_csv(const std::string& path, const std::vector<Prediction>& rows) {
  std::string out;
  out.reserve(rows.size() * 128);
  for (const Prediction& r : rows) {
    SQ_CHECK(!r.filename.empty() && r.filename.find_first_of(",\n\r") == std::string::npos,
             "submission '" << path << "': filename '" << r.filename
                            << "' cannot be written to a CSV row (empty, or contains a comma or newline)");
    out += r.filename;
    const auto q = quat_to_wxyz(r.pose.q);
    const double values[7] = {q[0], q[1], q[2], q[3], r.pose.t.x(), r.pose.t.y(), r.pose.t.z()};
    for (double v : values) {
      out += ',';
      append_number(out, v);
    }
    out += '\n';
  }
  write_file_atomic(path, out);
}

std::vector<Prediction> read_submission_csv(const std::string& path) {
  const std::string text = read_text_file(path);
  std::vector<Prediction> rows;
  std::map<std::string, int> first_line;  // filename -> line it first appeared on
  std::istringstream in(text);
  std::string line;
  int line_no = 0;
  while (std::getline(in, line)) {
    ++line_no;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (trim(line).empty()) continue;
    const std::string where = path + ":" + std::to_string(line_no);
    const std::vector<std::string> cols = split_commas(line);
    SQ_CHECK(cols.size() == 8, where << ": expected 8 comma-separated columns (filename,q0,q1,q2,q3,x,y,z), got "
                                     << cols.size());
    SQ_CHECK(!cols[0].empty(), where << ": the filename (column 1) is empty");
    double v[7];
    for (int c = 1; c < 8; ++c) {
      const std::string& s = cols[c];
      const auto r = std::from_chars(s.data(), s.data() + s.size(), v[c - 1]);
      const bool ok = !s.empty() && r.ec == std::errc() && r.ptr == s.data() + s.size();
      SQ_CHECK(ok, where << ": column " << c + 1 << " (" << kColumns[c] << ") '" << s << "' is not a number"
                         << (line_no == 1 ? " (the file must not have a header row)" : ""));
      SQ_CHECK(std::isfinite(v[c - 1]),
               where << ": column " << c + 1 << " (" << kColumns[c] << ") is not finite: '" << s << "'");
    }
    Prediction p;
    p.filename = cols[0];
    p.pose.q = quat_from_wxyz({v[0], v[1], v[2], v[3]});
    SQ_CHECK(p.pose.q.norm() > 0, where << ": the quaternion (q0,q1,q2,q3) is zero");
    p.pose.t = Eigen::Vector3d(v[4], v[5], v[6]);
    const auto [it, inserted] = first_line.emplace(p.filename, line_no);
    SQ_CHECK(inserted, where << ": duplicate filename '" << p.filename << "' (first on line " << it->second << ")");
    rows.push_back(std::move(p));
  }
  return rows;
}

PoseMetrics score_submission(const std::string& csv_path, const std::string& labels_json) {
  const std::vector<Prediction> preds = read_submission_csv(csv_path);
  // The images directory does not matter for scoring: only filenames and poses are used.
  const std::vector<Sample> samples = read_label_file(labels_json, "");
  std::map<std::string, const Pose*> truth;
  for (const Sample& s : samples) {
    if (!s.has_label) continue;
    SQ_CHECK(truth.emplace(s.filename, &s.pose).second,
             "labels '" << labels_json << "': filename '" << s.filename << "' appears more than once");
  }
  SQ_CHECK(!truth.empty(), "labels '" << labels_json << "' has no pose labels to score against");

  std::set<std::string> predicted;
  std::vector<std::string> extra, missing;
  for (const Prediction& p : preds) {
    predicted.insert(p.filename);
    if (!truth.count(p.filename)) extra.push_back(p.filename);
  }
  for (const auto& [name, pose] : truth)
    if (!predicted.count(name)) missing.push_back(name);
  SQ_CHECK(extra.empty() && missing.empty(),
           "submission '" << csv_path << "' does not match labels '" << labels_json << "': "
                          << (missing.empty() ? "" : std::to_string(missing.size()) + " labeled image(s) have no prediction: " + name_list(missing))
                          << (missing.empty() || extra.empty() ? "" : "; ")
                          << (extra.empty() ? "" : std::to_string(extra.size()) + " prediction(s) name no labeled image: " + name_list(extra)));

  MetricsAccumulator acc;
  for (const Prediction& p : preds) acc.add(p.pose, *truth.at(p.filename));
  return acc.result();
}

}  // namespace sq
