// The sensitivity sweep: rows of the right layers with the table's params/MACs, restart
// after kill -9 without redoing or losing a run, concurrent shards into one directory.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <fstream>
#include <map>
#include <thread>

#include "models/layer_table.h"
#include "sensitivity/results.h"
#include "sensitivity/sweep.h"
#include "support/doc_examples.h"
#include "sweep_fixture.h"
#include "train/checkpoint.h"
#include "util/shard_registry.h"
#include "util/cpus.h"
#include "util/fs.h"

using namespace sq::test;

namespace {

int count_lines(const std::string& path) {
  std::ifstream in(path);
  std::string line;
  int n = 0;
  while (std::getline(in, line)) n += !line.empty();
  return n;
}

std::map<std::string, sq::SweepRow> by_key(const std::vector<sq::SweepRow>& rows) {
  std::map<std::string, sq::SweepRow> m;
  for (const auto& r : rows) m[r.key()] = r;
  return m;
}

}  // namespace

TEST(Sweep, ThreeLayersGiveBaselinePlusThreeRowsFromTheLayerTable) {
  sq::SweepConfig c = sq::test::tiny_sweep_config("sq_sweep_three", {0, 7, 51});
  c.train.epochs = 1;
  c.train.augment = false;
  const auto s = sq::run_sweep(c);
  EXPECT_EQ(s.ran, 5);
  ASSERT_EQ(s.rows.size(), 5u);
  // Two baselines: the second with the next seed on the same split, for the spread.
  EXPECT_TRUE(s.rows[0].is_baseline());
  EXPECT_TRUE(s.rows[1].is_baseline());
  EXPECT_EQ(s.rows[0].repeat, 0);
  EXPECT_EQ(s.rows[1].repeat, 1);
  EXPECT_EQ(sq::read_json_file(c.out + "/runs/baseline_repeat1/config.json").at("seed"), c.train.seed + 1);
  EXPECT_EQ(sq::read_json_file(c.out + "/runs/baseline_repeat1/split.json"),
            sq::read_json_file(c.out + "/runs/baseline/split.json"));
  const auto table = sq::LayerTable::build(sq::read_checkpoint_meta(c.init).model);
  for (size_t k = 2; k < 5; ++k) {
    const auto& r = s.rows[k];
    const auto& l = table.at(c.layers[k - 2]);
    EXPECT_EQ(r.layer, l.index);
    EXPECT_EQ(r.name, l.name);
    EXPECT_EQ(r.role, sq::layer_role_name(l.role));
    EXPECT_EQ(r.params, l.params);
    EXPECT_EQ(r.macs, l.macs);
    EXPECT_EQ(r.probe, "weight:1");
    EXPECT_EQ(r.epochs, 1);
  }
  for (const auto& r : s.rows) {
    EXPECT_TRUE(std::isfinite(r.esa_score) && r.esa_score > 0) << r.key();
    EXPECT_TRUE(std::isfinite(r.e_q_deg) && std::isfinite(r.e_t_m)) << r.key();
    EXPECT_GT(r.seconds, 0);
  }
  // Checkpoints of recorded runs are removed; the bit-width config of each run is kept.
  EXPECT_FALSE(sq::file_exists(c.out + "/runs/layer7_w1/best.pt"));
  const auto bits = sq::read_json_file(c.out + "/configs/layer7_w1.json");
  EXPECT_EQ(bits["layers"][table.at(7).name]["weight_bits"], 1);
  EXPECT_EQ(bits["layers"][table.at(8).name]["weight_bits"], 8);
  // A second call has nothing to do.
  EXPECT_EQ(sq::run_sweep(c).ran, 0);
}

TEST(Sweep, RestartAfterKillKeepsFinishedRowsAndRunsEachLayerOnce) {
  const std::string out = fresh_dir("sq_sweep_kill");
  const std::string args = tiny_sweep_args(out, "0-5");
  const int pid = start_cli_in_background(args, out + ".log");
  ASSERT_GT(pid, 0);
  const std::string results = out + "/results.jsonl";
  // Kill -9 as soon as three runs (baseline + 2 layers) are recorded.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(300);
  while (count_lines(results) < 3 && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  kill_and_wait(pid);
  const auto before = sq::read_sweep_results(out);
  ASSERT_GE(before.size(), 3u);
  ASSERT_LT(before.size(), 7u) << "the sweep finished before it could be killed";

  auto r = run_cli(args);
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, ::testing::HasSubstr(std::to_string(before.size()) + " already in"));
  const auto after = sq::read_sweep_results(out);
  EXPECT_EQ(after.size(), 7u);
  EXPECT_EQ(count_lines(results), 7);  // nothing run twice
  const auto a = by_key(after);
  for (const auto& b : before) {  // the finished rows are kept as they were
    ASSERT_TRUE(a.count(b.key())) << b.key();
    EXPECT_EQ(a.at(b.key()).seconds, b.seconds) << b.key();
  }
}

TEST(Sweep, TwoConcurrentShardsGiveTheRowsOfOneRun) {
  const std::string sharded = fresh_dir("sq_sweep_sharded"), single = fresh_dir("sq_sweep_single");
  const std::string cli = SPACEQUANT_CLI_PATH;
  auto r = run_shell(cli + " " + tiny_sweep_args(sharded, "0-3") + " --shard 0/2 > " + sharded + ".0.log 2>&1 & " +
                     cli + " " + tiny_sweep_args(sharded, "0-3") + " --shard 1/2 > " + sharded + ".1.log 2>&1 & wait");
  ASSERT_EQ(r.rc, 0) << r.output;
  auto one = run_cli(tiny_sweep_args(single, "0-3"));
  ASSERT_EQ(one.rc, 0) << one.output;
  const auto a = by_key(sq::read_sweep_results(sharded)), b = by_key(sq::read_sweep_results(single));
  ASSERT_EQ(a.size(), 5u);
  ASSERT_EQ(b.size(), 5u);
  EXPECT_EQ(count_lines(sharded + "/results.jsonl"), 5);
  for (const auto& [key, row] : b) {
    ASSERT_TRUE(a.count(key)) << key;
    EXPECT_DOUBLE_EQ(a.at(key).esa_score, row.esa_score) << key;  // same runs, same numbers
  }
}

// Shards started together on one node (no cpuset each) divide its CPUs: a neighbour
// registered in the sweep's directory (this test process, alive, on the same CPUs)
// halves the threads the shard takes by default; its own registration goes when it ends.
TEST(Sweep, ShardsOnOneNodeTakeTheirShareOfTheCpus) {
  const std::string out = fresh_dir("sq_sweep_share");
  sq::ShardRegistry neighbour(out + "/.cpu-share");
  std::string args = tiny_sweep_args(out, "0,3");
  args.replace(args.find(" --threads 1"), 12, "");
  auto r = run_shell("env -u OMP_NUM_THREADS -u SLURM_CPUS_PER_TASK " + std::string(SPACEQUANT_CLI_PATH) + " " + args +
                     " --shard 1/2");
  ASSERT_EQ(r.rc, 0) << r.output;
  const sq::ThreadChoice alone = sq::choose_threads(0, 1, [](const char*) -> const char* { return nullptr; });
  const std::string share = std::to_string(std::max(1, alone.threads / 2)) + " (" + alone.from + ": ";
  EXPECT_THAT(r.output, ::testing::HasSubstr("sensitivity: threads " + share));
  EXPECT_THAT(r.output, ::testing::HasSubstr("shared by 2 processes)"));
  EXPECT_THAT(r.output, ::testing::HasSubstr("threads: " + share));  // the run's training took it too
  EXPECT_EQ(count_lines(out + "/results.jsonl"), 1);  // shard 1 of 2: layer 3, no baseline
  int registered = 0;
  for (const auto& e : std::filesystem::directory_iterator(out + "/.cpu-share")) registered += e.path().extension() == ".json";
  EXPECT_EQ(registered, 1);  // the neighbour's; the shard's own left with it
}

TEST(Sweep, BadArgumentsNameTheValue) {
  EXPECT_THAT(error_of([] { sq::parse_layer_list("0-60", 52); }), ::testing::HasSubstr("'60'"));
  EXPECT_THAT(error_of([] { sq::Probe::parse("weights:1"); }), ::testing::HasSubstr("weight:B"));
  EXPECT_THAT(error_of([] { sq::Probe::parse("act:1"); }), ::testing::HasSubstr("2..8"));
  int i, n;
  EXPECT_THAT(error_of([&] { sq::parse_shard("2/2", &i, &n); }), ::testing::HasSubstr("'2/2'"));
  EXPECT_EQ(sq::parse_layer_list("3,0-2,3", 52), (std::vector<int>{3, 0, 1, 2}));
  EXPECT_EQ(sq::shard_layers({0, 1, 2, 3, 4}, 1, 2), (std::vector<int>{1, 3}));
}

// The rows of docs/sensitivity.md, read by the real reader.
TEST(SweepResults, TheDocumentedExampleReads) {
  const auto rows = sq::read_sweep_results(sq::test::doc_example("sensitivity.md", "results.jsonl"));
  ASSERT_EQ(rows.size(), 3u);
  EXPECT_TRUE(rows[0].is_baseline());
  EXPECT_EQ(rows[0].method, "qat");
  EXPECT_DOUBLE_EQ(rows[0].esa_score, 0.7356);
  EXPECT_EQ(rows[1].layer, 50);
  EXPECT_EQ(rows[1].probe, "weight:1");
  EXPECT_EQ(rows[1].params, 307200);
  EXPECT_EQ(rows[2].method, "hessian");
  ASSERT_EQ(rows[2].predicted_delta.size(), 8u);
  EXPECT_DOUBLE_EQ(rows[2].predicted_delta.at(1), 1.07);
  EXPECT_DOUBLE_EQ(rows[2].delta_std, 0.12);
}

// One layer's run diverges (SPACEQUANT_FAULT_LR on its run directory): the sweep
// finishes, the layer is in diverged.jsonl (not a row), the report names it, and a rerun
// does not train it again.
TEST(Sweep, ADivergingLayerIsRecordedAndTheSweepGoesOn) {
  const std::string out = fresh_dir("sq_sweep_diverged");
  const std::string faulty = "SPACEQUANT_FAULT_LR=runs/layer3_=1e6 " + std::string(SPACEQUANT_CLI_PATH) + " ";
  auto r = run_shell(faulty + tiny_sweep_args(out, "0,3") + " --retries 1");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, ::testing::HasSubstr("1 diverged (diverged.jsonl)"));
  const auto rows = sq::read_sweep_results(out);
  ASSERT_EQ(rows.size(), 2u);  // the baseline and layer 0
  for (const auto& row : rows) EXPECT_NE(row.layer, 3);
  const auto diverged = sq::read_diverged_runs(out);
  ASSERT_EQ(diverged.size(), 1u);
  EXPECT_EQ(diverged[0].row.layer, 3);
  EXPECT_EQ(diverged[0].epoch, 1);
  EXPECT_EQ(diverged[0].retries, 1);
  EXPECT_THAT(diverged[0].message, ::testing::HasSubstr("no checkpoint was written yet"));
  r = run_cli("sensitivity merge " + out);
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(sq::read_text_file(out + "/report.md"),
              ::testing::HasSubstr("- layer 3 (" + diverged[0].row.name + ") weight:1 diverged at epoch 1"));
  r = run_shell(faulty + tiny_sweep_args(out, "0,3"));
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, ::testing::HasSubstr("0 to do"));
  // Its layer has no sensitivity: an allocation says why it is missing.
  r = run_cli("allocate --sensitivity " + out + " --out " + out + "/map.json --policy paper --width-mult 0.25");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("(1 run(s) diverged: diverged.jsonl)"));
  // The model's width is the sweep's (its rows' parameter counts): without --width-mult
  // the same message, and a width that disagrees is named.
  r = run_cli("allocate --sensitivity " + out + " --out " + out + "/map.json --policy paper");
  EXPECT_THAT(r.output, ::testing::HasSubstr("(1 run(s) diverged: diverged.jsonl)"));
  r = run_cli("allocate --sensitivity " + out + " --out " + out + "/map.json --policy paper --width-mult 1.0 --allow-partial");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("measured a model of width 0.25"));
  r = run_cli("allocate --sensitivity " + out + " --out " + out + "/map.json --policy paper --allow-partial");
  EXPECT_EQ(r.rc, 0) << r.output;
}
