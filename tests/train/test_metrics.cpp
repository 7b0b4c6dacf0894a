#include <gtest/gtest.h>
#include <gmock/gmock.h>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <functional>
#include <nlohmann/json.hpp>

#include "train/metrics.h"
#include "support/test_support.h"
#include "util/error.h"
#include "util/fs.h"

namespace fs = std::filesystem;
using ::testing::HasSubstr;

namespace {

constexpr double kPi = 3.14159265358979323846;
const double kC45 = std::sqrt(0.5);

sq::Pose pose(double w, double x, double y, double z, double tx, double ty, double tz) {
  sq::Pose p;
  p.q = Eigen::Quaterniond(w, x, y, z);
  p.t = Eigen::Vector3d(tx, ty, tz);
  return p;
}

std::string temp_dir(const std::string& name) {
  const fs::path d = fs::temp_directory_path() / ("sq_test_metrics_" + name + "_" + std::to_string(::getpid()));
  fs::remove_all(d);
  fs::create_directories(d);
  return d.string();
}

// Two labeled images (identity at 10 m on the optical axis; a 30-degree yaw at 5 m) and
// an unlabeled one.
std::string write_labels(const std::string& dir) {
  const std::string path = dir + "/labels.json";
  sq::write_file_atomic(path, R"([
    {"filename": "img000001.jpg", "q_vbs2tango": [1, 0, 0, 0], "r_Vo2To_vbs_true": [0, 0, 10]},
    {"filename": "img000002.jpg", "q_vbs2tango": [0.9659258262890683, 0, 0, 0.25881904510252074],
     "r_Vo2To_vbs_true": [3, 0, 4]}
  ])");
  return path;
}


}  // namespace

TEST(Metrics, IdenticalPosesScoreZero) {
  sq::MetricsAccumulator acc;
  acc.add(pose(1, 0, 0, 0, 0, 0, 10), pose(1, 0, 0, 0, 0, 0, 10));
  acc.add(pose(-0.5, -0.5, -0.5, -0.5, 1, 2, 3), pose(0.5, 0.5, 0.5, 0.5, 1, 2, 3));  // q and -q
  const sq::PoseMetrics m = acc.result();
  EXPECT_EQ(m.count, 2);
  EXPECT_NEAR(m.esa_score, 0, 1e-7);
  EXPECT_NEAR(m.e_q_deg, 0, 1e-5);
  EXPECT_EQ(m.e_t_m, 0);
}

TEST(Metrics, QuarterTurnAndOneMetreAtTenMetres) {
  sq::MetricsAccumulator acc;
  // 90 degrees about z; position off by 1 m at 10 m.
  acc.add(pose(kC45, 0, 0, kC45, 1, 0, 10), pose(1, 0, 0, 0, 0, 0, 10));
  sq::PoseMetrics m = acc.result();
  EXPECT_NEAR(m.e_q_deg, 90, 1e-9);
  EXPECT_NEAR(m.e_t_m, 1, 1e-12);
  EXPECT_NEAR(m.e_t_norm, 0.1, 1e-12);
  EXPECT_NEAR(m.esa_score, kPi / 2 + 0.1, 1e-9);
  // Add a perfect one: means halve.
  acc.add(pose(1, 0, 0, 0, 0, 0, 5), pose(1, 0, 0, 0, 0, 0, 5));
  m = acc.result();
  EXPECT_EQ(m.count, 2);
  EXPECT_NEAR(m.e_q_deg, 45, 1e-9);
  EXPECT_NEAR(m.e_t_m, 0.5, 1e-12);
  EXPECT_NEAR(m.esa_score, kPi / 4 + 0.05, 1e-9);
}

TEST(Metrics, JsonHasSpecKeys) {
  sq::PoseMetrics m;
  m.esa_score = 1.5;
  m.e_q_deg = 2;
  m.e_t_m = 3;
  m.e_t_norm = 0.25;
  m.count = 7;
  const nlohmann::json j = sq::metrics_to_json(m);
  EXPECT_EQ(j["esa_score"], 1.5);
  EXPECT_EQ(j["e_q_deg"], 2.0);
  EXPECT_EQ(j["e_t_m"], 3.0);
  EXPECT_EQ(j["e_t_norm"], 0.25);
  EXPECT_EQ(j["count"], 7);
}

TEST(Metrics, EmptyAccumulatorIsZeroNotNan) {
  const sq::PoseMetrics m = sq::MetricsAccumulator().result();
  EXPECT_EQ(m.count, 0);
  EXPECT_EQ(m.esa_score, 0);
}

TEST(Metrics, CsvRoundTripIsExact) {
  const std::string dir = temp_dir("roundtrip");
  std::vector<sq::Prediction> rows = {{"a.jpg", pose(0.1, -0.2, 0.3, 0.9273618495495703, 0.1, 1e-7, 12.345678901234)},
                                      {"b.jpg", pose(1.0 / 3, 2.0 / 3, -2.0 / 3, 0, -3.25, 4.5, 37.0)}};
  sq::write_submission_csv(dir + "/sub.csv", rows);
  const std::string text = sq::read_text_file(dir + "/sub.csv");
  EXPECT_EQ(text.substr(0, 6), "a.jpg,");
  EXPECT_EQ(std::count(text.begin(), text.end(), '\n'), 2);
  EXPECT_EQ(std::count(text.begin(), text.end(), ','), 14);
  const auto back = sq::read_submission_csv(dir + "/sub.csv");
  ASSERT_EQ(back.size(), 2u);
  for (size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(back[i].filename, rows[i].filename);
    EXPECT_EQ(back[i].pose.q.coeffs(), rows[i].pose.q.coeffs());  // bit-exact
    EXPECT_EQ(back[i].pose.t, rows[i].pose.t);
  }
  // Only the CSV is left: the write was atomic.
  EXPECT_EQ(std::distance(fs::directory_iterator(dir), fs::directory_iterator()), 1);
}

TEST(Metrics, CsvReadsHandWrittenFile) {
  const std::string dir = temp_dir("hand");
  sq::write_file_atomic(dir + "/s.csv", "img1.jpg, 1, 0, 0, 0, 0.5, -0.5, 10\r\n\nimg2.jpg,0,1,0,0,1e1,2,3\n");
  const auto rows = sq::read_submission_csv(dir + "/s.csv");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_EQ(rows[0].filename, "img1.jpg");
  EXPECT_EQ(rows[0].pose.t, Eigen::Vector3d(0.5, -0.5, 10));
  EXPECT_EQ(rows[1].pose.q.x(), 1.0);
  EXPECT_EQ(rows[1].pose.t.x(), 10.0);
}

TEST(Metrics, CsvErrorsNameFileLineAndProblem) {
  const std::string dir = temp_dir("bad");
  const std::string p = dir + "/bad.csv";
  sq::write_file_atomic(p, "a.jpg,1,0,0,0,0,0,10\nb.jpg,1,0,0,0,0,10\n");
  std::string msg = sq::test::error_of([&] { sq::read_submission_csv(p); });
  EXPECT_THAT(msg, HasSubstr("bad.csv:2"));
  EXPECT_THAT(msg, HasSubstr("expected 8"));
  EXPECT_THAT(msg, HasSubstr("got 7"));

  sq::write_file_atomic(p, "a.jpg,1,0,0,0,0,0,10\nb.jpg,1,0,zero,0,0,0,10\n");
  msg = sq::test::error_of([&] { sq::read_submission_csv(p); });
  EXPECT_THAT(msg, HasSubstr("bad.csv:2"));
  EXPECT_THAT(msg, HasSubstr("'zero' is not a number"));
  EXPECT_THAT(msg, HasSubstr("q2"));

  sq::write_file_atomic(p, "filename,q0,q1,q2,q3,x,y,z\n");
  msg = sq::test::error_of([&] { sq::read_submission_csv(p); });
  EXPECT_THAT(msg, HasSubstr("bad.csv:1"));
  EXPECT_THAT(msg, HasSubstr("header"));

  sq::write_file_atomic(p, "a.jpg,1,0,0,0,0,0,10\n,1,0,0,0,0,0,10\n");
  msg = sq::test::error_of([&] { sq::read_submission_csv(p); });
  EXPECT_THAT(msg, HasSubstr("bad.csv:2"));
  EXPECT_THAT(msg, HasSubstr("filename"));

  sq::write_file_atomic(p, "a.jpg,1,0,0,0,0,0,10\nb.jpg,1,0,0,0,0,0,10\na.jpg,1,0,0,0,0,0,9\n");
  msg = sq::test::error_of([&] { sq::read_submission_csv(p); });
  EXPECT_THAT(msg, HasSubstr("bad.csv:3"));
  EXPECT_THAT(msg, HasSubstr("duplicate filename 'a.jpg'"));
  EXPECT_THAT(msg, HasSubstr("line 1"));

  sq::write_file_atomic(p, "a.jpg,0,0,0,0,0,0,10\n");
  msg = sq::test::error_of([&] { sq::read_submission_csv(p); });
  EXPECT_THAT(msg, HasSubstr("bad.csv:1"));
  EXPECT_THAT(msg, HasSubstr("zero"));

  sq::write_file_atomic(p, "a.jpg,1,0,0,0,0,nan,10\n");
  msg = sq::test::error_of([&] { sq::read_submission_csv(p); });
  EXPECT_THAT(msg, HasSubstr("not finite"));

  msg = sq::test::error_of([&] { sq::read_submission_csv(dir + "/missing.csv"); });
  EXPECT_THAT(msg, HasSubstr("missing.csv"));
}

TEST(Metrics, ScoreSubmissionHandComputed) {
  const std::string dir = temp_dir("score");
  const std::string labels = write_labels(dir);
  // img1: 90 degrees about z and 1 m off at 10 m. img2: exact (written as -q: same attitude).
  sq::write_file_atomic(dir + "/sub.csv",
                        "img000002.jpg,-0.9659258262890683,0,0,-0.25881904510252074,3,0,4\n"
                        "img000001.jpg,0.7071067811865476,0,0,0.7071067811865476,1,0,10\n");
  const sq::PoseMetrics m = sq::score_submission(dir + "/sub.csv", labels);
  EXPECT_EQ(m.count, 2);
  EXPECT_NEAR(m.e_q_deg, 45, 1e-6);
  EXPECT_NEAR(m.e_t_m, 0.5, 1e-12);
  EXPECT_NEAR(m.e_t_norm, 0.05, 1e-12);
  EXPECT_NEAR(m.esa_score, kPi / 4 + 0.05, 1e-7);

  // 30-degree yaw error on img2 (predict identity), position 5 m -> off by (3,0,4) - (0,0,4) = 3 m of 5.
  sq::write_file_atomic(dir + "/sub2.csv",
                        "img000001.jpg,1,0,0,0,0,0,10\n"
                        "img000002.jpg,1,0,0,0,0,0,4\n");
  const sq::PoseMetrics m2 = sq::score_submission(dir + "/sub2.csv", labels);
  EXPECT_NEAR(m2.e_q_deg, 15, 1e-6);
  EXPECT_NEAR(m2.e_t_m, 1.5, 1e-12);
  EXPECT_NEAR(m2.esa_score, (kPi / 6) / 2 + 0.6 / 2, 1e-7);
}

TEST(Metrics, ScoreSubmissionNamesMissingAndExtraFiles) {
  const std::string dir = temp_dir("mismatch");
  const std::string labels = write_labels(dir);
  sq::write_file_atomic(dir + "/sub.csv", "img000001.jpg,1,0,0,0,0,0,10\nimg999.jpg,1,0,0,0,0,0,10\n");
  const std::string msg = sq::test::error_of([&] { sq::score_submission(dir + "/sub.csv", labels); });
  EXPECT_THAT(msg, HasSubstr("sub.csv"));
  EXPECT_THAT(msg, HasSubstr("'img000002.jpg'"));
  EXPECT_THAT(msg, HasSubstr("no prediction"));
  EXPECT_THAT(msg, HasSubstr("'img999.jpg'"));
}

TEST(Metrics, ScoreSubmissionNeedsLabels) {
  const std::string dir = temp_dir("nolabels");
  sq::write_file_atomic(dir + "/test.json", R"([{"filename": "img1.jpg"}])");
  sq::write_file_atomic(dir + "/sub.csv", "img1.jpg,1,0,0,0,0,0,10\n");
  const std::string msg = sq::test::error_of([&] { sq::score_submission(dir + "/sub.csv", dir + "/test.json"); });
  EXPECT_THAT(msg, HasSubstr("test.json"));
  EXPECT_THAT(msg, HasSubstr("no pose labels"));
}
