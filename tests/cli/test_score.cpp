// End-to-end: `spacequant score` on hand-made files.
#include <gtest/gtest.h>
#include <gmock/gmock.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "support/test_support.h"
#include "util/fs.h"

namespace fs = std::filesystem;
using ::testing::HasSubstr;

namespace {

sq::test::RunResult run(const std::string& args) { return sq::test::run_cli(args); }

class ScoreCli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = (fs::temp_directory_path() / ("sq_test_score_cli_" + std::to_string(::getpid()))).string();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    sq::write_file_atomic(dir_ + "/train.json", R"([
      {"filename": "img000001.jpg", "q_vbs2tango": [1, 0, 0, 0], "r_Vo2To_vbs_true": [0, 0, 10]},
      {"filename": "img000002.jpg", "q_vbs2tango": [0.5, 0.5, 0.5, 0.5], "r_Vo2To_vbs_true": [1, 2, 20]}
    ])");
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string dir_;
};

}  // namespace

TEST_F(ScoreCli, IdenticalPosesScoreZero) {
  sq::write_file_atomic(dir_ + "/sub.csv", "img000001.jpg,1,0,0,0,0,0,10\nimg000002.jpg,0.5,0.5,0.5,0.5,1,2,20\n");
  const sq::test::RunResult r = run("score --pred " + dir_ + "/sub.csv --labels " + dir_ + "/train.json --json " + dir_ + "/m.json");
  ASSERT_EQ(r.rc, 0) << r.output;
  const auto j = sq::read_json_file(dir_ + "/m.json");
  EXPECT_EQ(j["count"], 2);
  EXPECT_NEAR(j["esa_score"].get<double>(), 0, 1e-7);
  EXPECT_NEAR(j["e_q_deg"].get<double>(), 0, 1e-5);
  EXPECT_EQ(j["e_t_m"].get<double>(), 0);
  EXPECT_THAT(r.output, HasSubstr("\"esa_score\""));
}

TEST_F(ScoreCli, QuarterTurnAndTenPercentOffset) {
  // img1: 90 deg about z, 1 m off at 10 m (e_t_norm 0.1). img2: exact.
  // Means over 2: e_q = 45 deg, e_t = 0.5 m, ESA = (pi/2 + 0.1) / 2.
  sq::write_file_atomic(dir_ + "/sub.csv",
                        "img000001.jpg,0.70710678118654752,0,0,0.70710678118654752,1,0,10\n"
                        "img000002.jpg,0.5,0.5,0.5,0.5,1,2,20\n");
  const sq::test::RunResult r = run("score --pred " + dir_ + "/sub.csv --labels " + dir_ + "/train.json");
  ASSERT_EQ(r.rc, 0) << r.output;
  const auto j = nlohmann::json::parse(r.output);
  EXPECT_EQ(j["count"], 2);
  EXPECT_NEAR(j["e_q_deg"].get<double>(), 45, 1e-6);
  EXPECT_NEAR(j["e_t_m"].get<double>(), 0.5, 1e-12);
  EXPECT_NEAR(j["e_t_norm"].get<double>(), 0.05, 1e-12);
  EXPECT_NEAR(j["esa_score"].get<double>(), (M_PI / 2 + 0.1) / 2, 1e-7);
}

TEST_F(ScoreCli, WrongColumnCountNamesFileAndLine) {
  sq::write_file_atomic(dir_ + "/bad.csv", "img000001.jpg,1,0,0,0,0,0,10\nimg000002.jpg,0.5,0.5,0.5,0.5,1,2\n");
  const sq::test::RunResult r = run("score --pred " + dir_ + "/bad.csv --labels " + dir_ + "/train.json");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, HasSubstr("bad.csv:2"));
  EXPECT_THAT(r.output, HasSubstr("columns"));
}

TEST_F(ScoreCli, MissingPredictionNamesFilename) {
  sq::write_file_atomic(dir_ + "/short.csv", "img000001.jpg,1,0,0,0,0,0,10\n");
  const sq::test::RunResult r = run("score --pred " + dir_ + "/short.csv --labels " + dir_ + "/train.json");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, HasSubstr("img000002.jpg"));
  EXPECT_THAT(r.output, HasSubstr("no prediction"));
}

TEST_F(ScoreCli, DuplicateNamesFilenameAndLine) {
  sq::write_file_atomic(dir_ + "/dup.csv",
                        "img000001.jpg,1,0,0,0,0,0,10\nimg000002.jpg,0.5,0.5,0.5,0.5,1,2,20\n"
                        "img000001.jpg,1,0,0,0,0,0,10\n");
  const sq::test::RunResult r = run("score --pred " + dir_ + "/dup.csv --labels " + dir_ + "/train.json");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, HasSubstr("dup.csv:3"));
  EXPECT_THAT(r.output, HasSubstr("duplicate filename 'img000001.jpg'"));
}

TEST_F(ScoreCli, MissingOptionIsAnError) {
  const sq::test::RunResult r = run("score --pred " + dir_ + "/x.csv");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, HasSubstr("--labels"));
  const sq::test::RunResult h = run("score --help");
  EXPECT_EQ(h.rc, 0);
  EXPECT_THAT(h.output, HasSubstr("--pred"));
}
