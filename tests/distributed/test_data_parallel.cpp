// Data-parallel training over c10d on the loopback: two processes of the real CLI, each
// with one thread. Two ranks of batch B end with the weights of one process of batch 2B;
// QAT scales are equal on both ranks; only rank 0 writes; a killed or stopped rank is an
// error naming it, and the run resumes from the last checkpoint. torchrun and srun's
// variables both launch it. Label "distributed" (ctest -L distributed / -LE distributed).
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>

#include "distributed/launch.h"
#include "quant/quantized_ursonet.h"
#include "support/test_support.h"
#include "support/tiny_dataset.h"
#include "train/checkpoint.h"
#include "util/fs.h"

namespace fs = std::filesystem;
using namespace sq::test::dp;

namespace {

// How far apart two trainings' updates from the same initial weights are:
// ||(a - init) - (b - init)|| / ||a - init|| over all parameters.
struct UpdateDistance {
  double relative = 0, update_norm = 0;
};
UpdateDistance update_distance(const std::string& ckpt_a, const std::string& ckpt_b, uint64_t seed) {
  auto a = sq::load_checkpoint(ckpt_a).model, b = sq::load_checkpoint(ckpt_b).model;
  torch::manual_seed(seed);  // the runs' --seed: the weights both started from
  sq::MobileURSONet init = sq::make_ursonet(a->config(), sq::model_bits(*a));
  auto pb = b->named_parameters(true), pi = init->named_parameters(true);
  double diff = 0, norm = 0;
  for (const auto& p : a->named_parameters(true)) {
    const auto ua = p.value() - pi[p.key()], ub = pb[p.key()] - pi[p.key()];
    diff += (ua - ub).pow(2).sum().item<double>();
    norm += ua.pow(2).sum().item<double>();
  }
  return {std::sqrt(diff / norm), std::sqrt(norm)};
}

}  // namespace

// 34 training images: batch 16 on each of two ranks is one step per epoch, as batch 32
// in one process. Batch norm runs the synchronized arithmetic in both (--sync-bn; torch's
// own kernel rounds differently, which alone moves one step's update by 0.26% here).
TEST(DataParallel, TwoRanksOfBatchBEqualOneProcessOfBatch2B) {
  const std::string one = tmp("one"), two = tmp("two"), one_2threads = tmp("one_2threads");
  const std::string flags = " --sync-bn";
  for (int epochs : {1, 3}) {
    const auto single = sq::test::run_cli(train_args(one, 32, epochs) + flags);
    ASSERT_EQ(single.rc, 0) << single.output;
    const Job job = run_ranks([&](int) { return train_args(two, 16, epochs) + flags; }, "equal");
    ASSERT_EQ(job.rc, (std::vector<int>{0, 0})) << log_of(job, 0) << log_of(job, 1);
    EXPECT_THAT(log_of(job, 0), ::testing::HasSubstr("data parallel: rank 0 of 2 (torchrun, gloo"));
    EXPECT_THAT(log_of(job, 0), ::testing::ContainsRegex("MB of gradients in [0-9]+ buckets per step"));
    const UpdateDistance d = update_distance(one + "/last.pt", two + "/last.pt", 1001);
    // Not vacuous: the steps moved the weights (a collapsed or untouched model fails here).
    EXPECT_GT(d.update_norm, 0.01);
    if (epochs == 1) {
      // One step: the averaged gradient is one process's up to summation order.
      EXPECT_LT(d.relative, 1e-4) << "after one step";
    } else {
      // Later steps amplify rounding at this random initialization: one process with 2
      // threads instead of 1 (another summation order, nothing else) is the yardstick.
      const auto control = sq::test::run_cli(train_args(one_2threads, 32, epochs) + flags + " --threads 2");
      ASSERT_EQ(control.rc, 0) << control.output;
      const double noise = update_distance(one + "/last.pt", one_2threads + "/last.pt", 1001).relative;
      EXPECT_LT(d.relative, 4 * noise + 1e-4) << "after " << epochs << " steps; summation-order noise " << noise;
    }
    const auto ma = sq::read_checkpoint_meta(one + "/last.pt"), mb = sq::read_checkpoint_meta(two + "/last.pt");
    const auto va = ma.train_state["history"].back()["val"], vb = mb.train_state["history"].back()["val"];
    EXPECT_EQ(va["count"], vb["count"]);  // each rank validated half; the sums cover all
    EXPECT_NEAR(va["e_t_m"].get<double>(), vb["e_t_m"].get<double>(), 1e-2 * va["e_t_m"].get<double>());
    const double loss = ma.train_state["history"].back()["train_loss"].get<double>();
    EXPECT_NEAR(loss, mb.train_state["history"].back()["train_loss"].get<double>(), 1e-3 * loss);
    EXPECT_EQ(mb.train_state["world_size"], 2);
    EXPECT_EQ(sq::read_json_file(two + "/config.json")["world_size"], 2);
  }
}

TEST(DataParallel, QatScalesAreEqualOnBothRanksAndOnlyRankZeroWrites) {
  const std::string init = tmp("qat_init"), run = tmp("qat_run"), elsewhere = tmp("qat_rank1_out");
  ASSERT_EQ(sq::test::run_cli(train_args(init, 8, 1)).rc, 0);
  fs::remove_all(elsewhere);
  // Rank 1 is given another --out: it must not create it (a shared --out is the normal use).
  const Job job = run_ranks(
      [&](int r) {
        return train_args(r == 0 ? run : elsewhere, 4, 2) + " --bits w4a4 --init " + init + "/last.pt --lr 0.001";
      },
      "qat");
  ASSERT_EQ(job.rc, (std::vector<int>{0, 0})) << log_of(job, 0) << log_of(job, 1);
  EXPECT_FALSE(fs::exists(elsewhere));
  for (const char* f : {"config.json", "split.json", "metrics.csv", "last.pt", "best.pt", "quant_report.json"})
    EXPECT_TRUE(fs::exists(fs::path(run) / f)) << f;
  // Each rank prints its fingerprints after every epoch: equal on both, and equal to what
  // rank 0 wrote; the scales moved during QAT (the last epoch's differ from the first's).
  const auto s0 = fingerprints(log_of(job, 0), "quantizer scales"), s1 = fingerprints(log_of(job, 1), "quantizer scales");
  const auto p0 = fingerprints(log_of(job, 0), "parameters"), p1 = fingerprints(log_of(job, 1), "parameters");
  ASSERT_EQ(s0.size(), 2u);
  EXPECT_EQ(s0, s1);
  EXPECT_EQ(p0, p1);
  EXPECT_NE(s0[0], s0[1]);
  auto written = sq::load_checkpoint(run + "/last.pt").model;
  EXPECT_EQ(hex(sq::state_fingerprint(written, sq::StateSet::QuantizerScales)), s0.back());
  EXPECT_EQ(hex(sq::state_fingerprint(written)), p0.back());
  EXPECT_THAT(log_of(job, 1), ::testing::Not(::testing::HasSubstr("calibrated")));  // rank 0 reports
}

TEST(DataParallel, SensitivitySweepTrainsOnBothRanksAndWritesEachRowOnce) {
  const std::string init = tmp("sweep_init"), sweep = tmp("sweep");
  ASSERT_EQ(sq::test::run_cli(train_args(init, 8, 1)).rc, 0);
  fs::remove_all(sweep);
  const std::string args = "sensitivity run --data " + sq::test::tiny_dataset() + " --init " + init + "/last.pt --out " +
                           sweep + " --layers 0,3 --baseline-repeats 1 --epochs 1 --batch 4 --calib-steps 2 " +
                           "--threads 1 --workers 1 --no-augment";
  const Job job = run_ranks([&](int) { return args; }, "sweep");
  ASSERT_EQ(job.rc, (std::vector<int>{0, 0})) << log_of(job, 0) << log_of(job, 1);
  const std::string rows = sq::read_text_file(sweep + "/results.jsonl");
  EXPECT_EQ(std::count(rows.begin(), rows.end(), '\n'), 3) << rows;  // baseline, layers 0 and 3
  // Every QAT run was data parallel: rank 1 trained it and checked its weights with rank 0.
  EXPECT_EQ(fingerprints(log_of(job, 1), "parameters").size(), 3u);
  EXPECT_EQ(fingerprints(log_of(job, 1), "parameters"), fingerprints(log_of(job, 0), "parameters"));
  EXPECT_THAT(log_of(job, 0), ::testing::HasSubstr("3 rows in"));
  EXPECT_THAT(log_of(job, 1), ::testing::Not(::testing::HasSubstr("rows in")));
}

TEST(DataParallel, KilledRankIsAnErrorNamingItAndTheRunResumes) {
  const std::string run = tmp("kill");
  fs::remove_all(run);
  const int port = next_port();
  const std::string args = train_args(run, 4, 30);
  const pid_t r0 = spawn(torchrun_env(0, 2, port), args, tmp("kill_rank0.log"));
  const pid_t r1 = spawn(torchrun_env(1, 2, port), args, tmp("kill_rank1.log"));
  // Kill rank 1 once the first checkpoint is on disk.
  const auto t0 = Clock::now();
  while (!fs::exists(run + "/last.pt") && Clock::now() - t0 < std::chrono::seconds(120))
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  ASSERT_TRUE(fs::exists(run + "/last.pt"));
  ::kill(r1, SIGKILL);
  wait_for(r1, 10);
  const auto killed = Clock::now();
  const int rc0 = wait_for(r0, 60);
  const double seconds = std::chrono::duration<double>(Clock::now() - killed).count();
  const std::string log0 = sq::read_text_file(tmp("kill_rank0.log"));
  EXPECT_NE(rc0, 0) << log0;
  EXPECT_NE(rc0, -1) << "rank 0 hung after rank 1 died";
  EXPECT_LT(seconds, 30.0);
  EXPECT_THAT(log0, ::testing::HasSubstr("rank 1 has stopped"));
  // The last checkpoint is whole; resuming with two ranks finishes the run.
  const int done = sq::read_checkpoint_meta(run + "/last.pt").epoch;
  EXPECT_GE(done, 1);
  EXPECT_LT(done, 30);
  const std::string resume = "train --out " + run + " --resume --threads 1 --workers 1 --stop-after " +
                             std::to_string(done + 1);
  const auto wrong = sq::test::run_cli(resume);
  EXPECT_NE(wrong.rc, 0);
  EXPECT_THAT(wrong.output, ::testing::HasSubstr("written by 2 processes"));
  const Job job = run_ranks([&](int) { return resume; }, "resume");
  ASSERT_EQ(job.rc, (std::vector<int>{0, 0})) << log_of(job, 0) << log_of(job, 1);
  EXPECT_EQ(sq::read_checkpoint_meta(run + "/last.pt").epoch, done + 1);
}

TEST(DataParallel, StoppedRankTimesOutWithAnErrorNamingIt) {
  const std::string run = tmp("stop");
  fs::remove_all(run);
  const int port = next_port();
  const std::string args = train_args(run, 4, 30) + " --dist-timeout 5";
  const pid_t r0 = spawn(torchrun_env(0, 2, port), args, tmp("stop_rank0.log"));
  const pid_t r1 = spawn(torchrun_env(1, 2, port), args, tmp("stop_rank1.log"));
  const auto t0 = Clock::now();
  while (!fs::exists(run + "/last.pt") && Clock::now() - t0 < std::chrono::seconds(120))
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  ::kill(r1, SIGSTOP);  // alive but silent: no connection closes, only the timeout can tell
  const int rc0 = wait_for(r0, 60);
  ::kill(r1, SIGKILL);
  wait_for(r1, 10);
  const std::string log0 = sq::read_text_file(tmp("stop_rank0.log"));
  EXPECT_NE(rc0, 0) << log0;
  EXPECT_NE(rc0, -1) << "rank 0 hung on a stopped rank";
  EXPECT_THAT(log0, ::testing::HasSubstr("rank 1 has stopped"));
}

TEST(DataParallel, SlurmVariablesLaunchIt) {
  const std::string run = tmp("slurm");
  const Job job = run_ranks([&](int) { return train_args(run, 4, 1); }, "slurm", 300, [](int rank, int port) {
    return "SLURM_PROCID=" + std::to_string(rank) + " SLURM_NTASKS=2 SLURM_LOCALID=" + std::to_string(rank) +
           " SLURM_NTASKS_PER_NODE=2 SLURM_JOB_NODELIST=localhost MASTER_PORT=" + std::to_string(port);
  });
  ASSERT_EQ(job.rc, (std::vector<int>{0, 0})) << log_of(job, 0) << log_of(job, 1);
  EXPECT_THAT(log_of(job, 1), ::testing::HasSubstr("data parallel: rank 1 of 2 (slurm, gloo, master localhost:"));
  EXPECT_EQ(sq::read_checkpoint_meta(run + "/last.pt").train_state["world_size"], 2);
}

TEST(DataParallel, TorchrunLaunchesIt) {
  // Debian bookworm's torchrun needs explicit per-rank -r/-t maps (its defaults fail).
  if (!fs::exists("/usr/bin/torchrun")) GTEST_SKIP() << "no /usr/bin/torchrun (python3-torch)";
  const std::string run = tmp("torchrun");
  const auto r = sq::test::run_shell("/usr/bin/torchrun --nproc_per_node 2 --master_port " +
                                     std::to_string(next_port()) + " -r 0:2,1:2 -t 0:1,1:1 --no_python " +
                                     SPACEQUANT_CLI_PATH + " " + train_args(run, 4, 1));
  ASSERT_EQ(r.rc, 0) << r.output;
  // -t 0:1,1:1 tees stdout with a rank prefix: rank 0 alone reports the run.
  EXPECT_THAT(r.output, ::testing::HasSubstr("[default0]:best epoch 1: val ESA"));
  EXPECT_THAT(r.output, ::testing::Not(::testing::HasSubstr("[default1]:best epoch")));
  EXPECT_EQ(sq::read_checkpoint_meta(run + "/last.pt").train_state["world_size"], 2);
}
