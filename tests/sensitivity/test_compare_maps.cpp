// compare-maps end to end on the tiny set: paired seeds give identical runs for
// identical maps (verdict: equivalent), the report split (a holdout) is neither trained
// nor selected on, each run's checkpoint is its best epoch on val, the per-map and
// per-pair statistics are in comparison.json and report.md, a kill -9 loses no
// finished run, and bad input is named.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <chrono>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>

#include "sweep_fixture.h"
#include "util/fs.h"

using namespace sq::test;

namespace {

std::string compare_args(const std::string& out, const std::string& maps, int seeds) {
  return "compare-maps --data " + tiny_dataset() + " --init " + tiny_float_checkpoint() + " --out " + out + " --maps " +
         maps + " --seeds " + std::to_string(seeds) +
         " --epochs 2 --milestones 0.9 --calib-steps 1 --threads 1 --workers 1 --report-split holdout --holdout-fraction 0.2"
         " --bootstrap 500";
}

std::set<std::string> names(const nlohmann::json& list) {
  std::set<std::string> s;
  for (const auto& f : list) s.insert(f.get<std::string>());
  return s;
}

}  // namespace

TEST(CompareMaps, PairedSeedsHoldoutSelectionAndVerdicts) {
  const std::string out = fresh_dir("sq_compare_maps");
  auto r = run_cli(compare_args(out, "a=w4a4,b=w4a4,c=w8a8", 2));
  ASSERT_EQ(r.rc, 0) << r.output;
  // The same map under two names, seed for seed: the same run, to the last digit.
  for (int k : {1, 2}) {
    const auto a = sq::read_json_file(out + "/runs/a/seed" + std::to_string(k) + "/result.json");
    const auto b = sq::read_json_file(out + "/runs/b/seed" + std::to_string(k) + "/result.json");
    EXPECT_EQ(a["scores"], b["scores"]) << k;
    EXPECT_EQ(a["seed"], b["seed"]);
    EXPECT_EQ(a["seed"].get<uint64_t>(), 1001u + k - 1);
  }
  // Not a constant model: the holdout's per-image scores differ.
  const auto s1 = sq::read_json_file(out + "/runs/c/seed1/result.json");
  std::set<double> distinct;
  for (const auto& v : s1["scores"]) distinct.insert(v.get<double>());
  EXPECT_GE(distinct.size(), 4u);
  // The holdout is out of the runs' split: never trained on, never selected on.
  const auto split = sq::read_json_file(out + "/split.json");
  const auto report = sq::read_json_file(out + "/report_split.json");
  EXPECT_EQ(report["split"], "holdout");
  const auto held = names(report["filenames"]), train = names(split["train"]), val = names(split["val"]);
  EXPECT_GE(held.size(), 4u);
  for (const auto& f : held) {
    EXPECT_EQ(train.count(f), 0u) << f;
    EXPECT_EQ(val.count(f), 0u) << f;
  }
  EXPECT_EQ(names(s1["filenames"]), held);
  EXPECT_EQ(sq::read_json_file(out + "/runs/c/seed1/split.json")["train"], split["train"]);
  // The checkpoint is the epoch with the best val ESA (metrics.csv), whatever the holdout says.
  std::ifstream csv(out + "/runs/c/seed1/metrics.csv");
  std::string line;
  std::getline(csv, line);
  const auto header = line;
  const size_t col = [&] {
    size_t k = 0, pos = 0;
    for (std::string h; pos != std::string::npos; ++k) {
      const size_t next = header.find(',', pos);
      h = header.substr(pos, next == std::string::npos ? std::string::npos : next - pos);
      if (h == "val_esa") return k;
      pos = next == std::string::npos ? next : next + 1;
    }
    return std::string::npos;
  }();
  ASSERT_NE(col, std::string::npos) << header;
  double best = 1e300;
  int best_epoch = 0, epoch = 0;
  while (std::getline(csv, line)) {
    ++epoch;
    std::stringstream ss(line);
    std::string cell;
    for (size_t k = 0; k <= col; ++k) std::getline(ss, cell, ',');
    if (std::stod(cell) < best) best = std::stod(cell), best_epoch = epoch;
  }
  EXPECT_EQ(epoch, 2);
  EXPECT_EQ(s1["best_epoch"], best_epoch);
  EXPECT_NEAR(s1["selection"]["esa_score"].get<double>(), best, 1e-4 * best);

  const auto j = sq::read_json_file(out + "/comparison.json");
  ASSERT_EQ(j["maps"].size(), 3u);
  for (const auto& m : j["maps"]) {
    EXPECT_EQ(m["seeds_done"], 2);
    EXPECT_LE(m["esa_ci95"][0].get<double>(), m["esa_mean"].get<double>());
    EXPECT_GE(m["esa_ci95"][1].get<double>(), m["esa_mean"].get<double>());
    EXPECT_GT(m["fpga"]["lut"].get<double>(), 0);
  }
  EXPECT_DOUBLE_EQ(j["maps"][2]["weight_kbits"].get<double>(), 2 * j["maps"][0]["weight_kbits"].get<double>());
  EXPECT_GT(j["maps"][2]["fpga"]["lut"].get<double>(), j["maps"][0]["fpga"]["lut"].get<double>());
  ASSERT_EQ(j["pairs"].size(), 3u);
  EXPECT_EQ(j["pairs"][0]["a"], "a");
  EXPECT_EQ(j["pairs"][0]["b"], "b");
  EXPECT_EQ(j["pairs"][0]["verdict"], "equivalent");
  EXPECT_EQ(j["pairs"][0]["difference"], 0.0);
  const std::string md = sq::read_text_file(out + "/report.md");
  for (const char* s : {"| a | b |", "**equivalent**", "holdout", "95% CI", "weight kbits"})
    EXPECT_NE(md.find(s), std::string::npos) << s << "\n" << md;

  // The Pareto figures and table of the comparison.
  r = run_cli("pareto --compare " + out + " --out " + out + "/pareto");
  ASSERT_EQ(r.rc, 0) << r.output;
  for (const char* png : {"pareto_kbits.png", "pareto_lut.png"}) {
    const cv::Mat img = cv::imread(out + "/pareto/" + png);
    EXPECT_EQ(img.cols, 760) << png;
    EXPECT_EQ(img.rows, 500) << png;
  }
  const std::string table = sq::read_text_file(out + "/pareto/pareto.md");
  EXPECT_NE(table.find("| sq_compare_maps_"), std::string::npos) << table;
  EXPECT_NE(table.find("| c |"), std::string::npos) << table;
  r = run_cli("pareto --compare " + out + "/nothing --out " + out + "/pareto");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("comparison.json' does not exist"));

  // Resume with nothing missing runs nothing; with other maps it is a named error.
  r = run_cli(compare_args(out, "a=w4a4,b=w4a4,c=w8a8", 2) + " --resume");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_EQ(r.output.find("compare-maps: a seed"), std::string::npos) << r.output;
  r = run_cli(compare_args(out, "a=w4a4,c=w8a8", 2) + " --resume");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("'maps' differs"));
}

TEST(CompareMaps, KilledMidwayResumesWithoutLosingAFinishedRun) {
  const std::string out = fresh_dir("sq_compare_kill");
  const std::string args = compare_args(out, "a=w4a4,c=w8a8", 2);
  const int pid = start_cli_in_background(args, out + ".log");
  ASSERT_GT(pid, 0);
  const std::string first = out + "/runs/a/seed1/result.json";
  // Kill -9 as soon as the first run is recorded (the second is then training).
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(300);
  while (!sq::file_exists(first) && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  kill_and_wait(pid);
  ASSERT_TRUE(sq::file_exists(first));
  ASSERT_FALSE(sq::file_exists(out + "/comparison.json")) << "it finished before it could be killed";
  const std::string kept = sq::read_text_file(first);
  auto r = run_cli(args + " --resume");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_EQ(sq::read_text_file(first), kept);  // the finished run is not redone
  EXPECT_EQ(r.output.find("compare-maps: a seed 1"), std::string::npos) << r.output;
  EXPECT_EQ(sq::read_json_file(out + "/comparison.json")["pairs"].size(), 1u);
}

TEST(CompareMaps, BadInputIsNamed) {
  const std::string out = fresh_dir("sq_compare_bad");
  auto r = run_cli(compare_args(out, "a=w4a4", 1));
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("at least 2"));
  r = run_cli(compare_args(out, "a=w4a4,a=w8a8", 1));
  EXPECT_THAT(r.output, ::testing::HasSubstr("names 'a' twice"));
  r = run_cli(compare_args(out, "a=w4a4,b", 1));
  EXPECT_THAT(r.output, ::testing::HasSubstr("'b' is not NAME=CFG"));
  r = run_cli(compare_args(out, "a=w4a4,f=float", 1));
  EXPECT_THAT(r.output, ::testing::HasSubstr("map 'f' (float) is Float32"));
  r = run_cli(compare_args(out, "a=w4a4,b=/no/such.json", 1));
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("/no/such.json"));
  r = run_cli(compare_args(out, "a=w4a4,b=w8a8", 1) + " --report-split train");
  EXPECT_THAT(r.output, ::testing::HasSubstr("--report-split 'train': allowed: test, holdout, auto"));
  r = run_cli(compare_args(out, "a=w4a4,b=w8a8", 1) + " --selection-split test");
  EXPECT_THAT(r.output, ::testing::HasSubstr("--selection-split 'test': allowed: val"));
}

// One map trained at an absurd learning rate (SPACEQUANT_FAULT_LR, its runs only)
// diverges through both retries: the comparison finishes, the map is named as diverged
// in comparison.json and report.md with "diverged" as every verdict of its pairs, and
// the other pair's numbers and verdict are those of a comparison without that map.
TEST(CompareMaps, ADivergingMapIsNamedAndTheOtherVerdictsStand) {
  const std::string plain = fresh_dir("sq_compare_plain"), faulty = fresh_dir("sq_compare_faulty");
  auto r = run_cli(compare_args(plain, "a=w4a4,c=w8a8", 1));
  ASSERT_EQ(r.rc, 0) << r.output;
  r = run_shell("SPACEQUANT_FAULT_LR=runs/broken/=1e6 " + std::string(SPACEQUANT_CLI_PATH) + " " +
                compare_args(faulty, "a=w4a4,broken=w4a4,c=w8a8", 1));
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, ::testing::HasSubstr("retry 2 of 2"));
  const auto before = sq::read_json_file(plain + "/comparison.json"), after = sq::read_json_file(faulty + "/comparison.json");
  // Not a constant model: the healthy run's per-image scores differ.
  std::set<double> distinct;
  const auto healthy = sq::read_json_file(faulty + "/runs/a/seed1/result.json");
  for (const auto& v : healthy["scores"]) distinct.insert(v.get<double>());
  EXPECT_GE(distinct.size(), 4u);
  nlohmann::json broken, ac_before, ac_after;
  for (const auto& m : after["maps"])
    if (m["name"] == "broken") broken = m;
  ASSERT_TRUE(broken.contains("diverged")) << after.dump(1);
  EXPECT_THAT(broken["diverged"].get<std::string>(), ::testing::HasSubstr("broken seed 1 diverged at epoch 1"));
  EXPECT_THAT(broken["diverged"].get<std::string>(), ::testing::HasSubstr("after 2 retries"));
  EXPECT_FALSE(broken.contains("esa_mean"));
  int diverged_pairs = 0;
  for (const auto& p : after["pairs"]) {
    if (p["a"] == "broken" || p["b"] == "broken") {
      EXPECT_EQ(p["verdict"], "diverged");
      EXPECT_FALSE(p.contains("difference"));
      ++diverged_pairs;
    } else {
      ac_after = p;
    }
  }
  EXPECT_EQ(diverged_pairs, 2);
  ASSERT_EQ(before["pairs"].size(), 1u);
  ac_before = before["pairs"][0];
  for (const char* key : {"a", "b", "difference", "ci95", "ci90", "verdict"}) EXPECT_EQ(ac_after[key], ac_before[key]) << key;
  const std::string report = sq::read_text_file(faulty + "/report.md");
  EXPECT_THAT(report, ::testing::HasSubstr("## Diverged runs"));
  EXPECT_THAT(report, ::testing::HasSubstr("**diverged**: broken seed 1 diverged"));
  // Each retry from the start (no epoch finished) at 0.3 times the learning rate before.
  const auto retries = sq::read_json_file(faulty + "/runs/broken/seed1/retries.json");
  ASSERT_EQ(retries.size(), 2u);
  for (const auto& x : retries) {
    EXPECT_EQ(x["restart"], "the start");
    EXPECT_DOUBLE_EQ(x["lr_after"].get<double>(), 0.3 * x["lr_before"].get<double>());
  }
  EXPECT_DOUBLE_EQ(retries[1]["lr_before"].get<double>(), retries[0]["lr_after"].get<double>());
  EXPECT_TRUE(sq::read_json_file(faulty + "/runs/broken/seed1/result.json").contains("diverged"));
}
