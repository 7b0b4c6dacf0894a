// Data parallel across two hosts on one machine: two network namespaces joined by a veth
// pair (scripts/two_hosts.sh), addresses and host names that exist only inside them, one
// rank per namespace. Nothing routes over the loopback: the master is 10.231.0.1, Gloo
// must bind to the address that routes to it without GLOO_SOCKET_IFNAME (its own default,
// the address the machine's hostname resolves to, does not exist in either namespace).
// Needs root and iproute2; without them every test reports a skip and why.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <filesystem>

#include "distributed/launch.h"
#include "support/test_support.h"
#include "train/checkpoint.h"
#include "util/fs.h"

namespace fs = std::filesystem;
using namespace sq::test::dp;

namespace {

class TwoHosts : public ::testing::Test {
 protected:
  static std::string name_, skip_;

  static void SetUpTestSuite() {
    name_ = "sq" + std::to_string(::getpid() % 100000);
    const auto r = sq::test::run_shell(std::string(SPACEQUANT_SOURCE_DIR) + "/scripts/two_hosts.sh up " + name_);
    if (r.rc != 0) skip_ = "cannot create network namespaces here (scripts/two_hosts.sh up: " + r.output + ")";
  }
  static void TearDownTestSuite() {
    sq::test::run_shell(std::string(SPACEQUANT_SOURCE_DIR) + "/scripts/two_hosts.sh down " + name_);
  }
  void SetUp() override {
    if (!skip_.empty()) GTEST_SKIP() << skip_;
  }

  static std::string host(int rank) { return "ip netns exec " + name_ + (rank == 0 ? "-a" : "-b"); }
  // No GLOO_SOCKET_IFNAME from the caller's environment: the choice must be spacequant's.
  static std::string clean(const std::string& env) { return "-u GLOO_SOCKET_IFNAME " + env; }
};
std::string TwoHosts::name_, TwoHosts::skip_;

}  // namespace

TEST_F(TwoHosts, TorchrunVariablesTrainAcrossTheLinkAndRankZeroWrites) {
  const std::string run = tmp("hosts_torchrun"), elsewhere = tmp("hosts_torchrun_rank1");
  fs::remove_all(run);
  fs::remove_all(elsewhere);
  const Job job = run_ranks([&](int r) { return train_args(r == 0 ? run : elsewhere, 4, 2); }, "hosts_torchrun", 300,
                            [](int rank, int) { return clean(torchrun_env(rank, 2, 29500, "10.231.0.1")); }, host);
  ASSERT_EQ(job.rc, (std::vector<int>{0, 0})) << log_of(job, 0) << log_of(job, 1);
  EXPECT_THAT(log_of(job, 0), ::testing::HasSubstr("master 10.231.0.1:29500, this rank at 10.231.0.1)"));
  EXPECT_THAT(log_of(job, 1), ::testing::HasSubstr("master 10.231.0.1:29500, this rank at 10.231.0.2)"));
  const auto p0 = fingerprints(log_of(job, 0), "parameters"), p1 = fingerprints(log_of(job, 1), "parameters");
  ASSERT_EQ(p0.size(), 2u);
  EXPECT_EQ(p0, p1);
  EXPECT_NE(p0[0], p0[1]);  // the second epoch moved the weights: the comparison is not of a constant
  EXPECT_FALSE(fs::exists(elsewhere));
  auto written = sq::load_checkpoint(run + "/last.pt").model;
  EXPECT_EQ(hex(sq::state_fingerprint(written)), p0.back());
  EXPECT_EQ(sq::read_checkpoint_meta(run + "/last.pt").train_state["world_size"], 2);
}

TEST_F(TwoHosts, SlurmVariablesWithATwoHostNodeList) {
  const std::string run = tmp("hosts_slurm");
  fs::remove_all(run);
  // As srun sets them for one task on each of two nodes; no MASTER_ADDR, no MASTER_PORT:
  // the master is the node list's first host, resolved inside the namespaces only.
  const Job job = run_ranks([&](int) { return train_args(run, 4, 1); }, "hosts_slurm", 300,
                            [](int rank, int) {
                              return clean("-u MASTER_ADDR -u MASTER_PORT SLURM_PROCID=" + std::to_string(rank) +
                                           " SLURM_NTASKS=2 SLURM_LOCALID=0 'SLURM_NTASKS_PER_NODE=1(x2)'"
                                           " 'SLURM_JOB_NODELIST=" + name_ + "[1-2]'");
                            },
                            host);
  ASSERT_EQ(job.rc, (std::vector<int>{0, 0})) << log_of(job, 0) << log_of(job, 1);
  EXPECT_THAT(log_of(job, 1), ::testing::HasSubstr("data parallel: rank 1 of 2 (slurm, gloo, master " + name_ +
                                                   "1:29500, this rank at 10.231.0.2)"));
  EXPECT_EQ(fingerprints(log_of(job, 0), "parameters"), fingerprints(log_of(job, 1), "parameters"));
  EXPECT_EQ(sq::read_checkpoint_meta(run + "/last.pt").train_state["world_size"], 2);
}

TEST_F(TwoHosts, KilledRankOnTheOtherHostIsNamed) {
  const std::string run = tmp("hosts_kill");
  fs::remove_all(run);
  const std::string args = train_args(run, 4, 30);
  const pid_t r0 = spawn(clean(torchrun_env(0, 2, 29500, "10.231.0.1")), args, tmp("hosts_kill_rank0.log"), host(0));
  const pid_t r1 = spawn(clean(torchrun_env(1, 2, 29500, "10.231.0.1")), args, tmp("hosts_kill_rank1.log"), host(1));
  ASSERT_TRUE(wait_for_file(run + "/last.pt", 120)) << sq::read_text_file(tmp("hosts_kill_rank0.log"));
  ::kill(r1, SIGKILL);
  wait_for(r1, 10);
  const auto killed = Clock::now();
  const int rc0 = wait_for(r0, 60);
  const std::string log0 = sq::read_text_file(tmp("hosts_kill_rank0.log"));
  EXPECT_NE(rc0, 0) << log0;
  EXPECT_NE(rc0, -1) << "rank 0 hung after rank 1 died";
  EXPECT_LT(std::chrono::duration<double>(Clock::now() - killed).count(), 30.0);
  EXPECT_THAT(log0, ::testing::HasSubstr("rank 1 has stopped"));
}

TEST_F(TwoHosts, UnreachableOrWrongMasterIsANamedErrorWithinTheTimeout) {
  // 10.231.0.9 is on the link's subnet but no host answers; a name nothing resolves.
  for (const std::string master : {"10.231.0.9", "nosuchmaster"}) {
    const std::string run = tmp("hosts_unreachable");
    const auto t0 = Clock::now();
    const pid_t r1 = spawn(clean(torchrun_env(1, 2, 29500, master)), train_args(run, 4, 1) + " --dist-timeout 5",
                           tmp("hosts_unreachable.log"), host(1));
    const int rc = wait_for(r1, 120);
    const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    const std::string log = sq::read_text_file(tmp("hosts_unreachable.log"));
    EXPECT_NE(rc, 0) << log;
    EXPECT_NE(rc, -1) << "rank 1 hung on master " << master;
    EXPECT_LT(seconds, 30.0) << master << ": " << log;
    EXPECT_THAT(log, ::testing::HasSubstr("rank 1 of 2 (torchrun) could not reach the rendezvous store at " + master +
                                          ":29500 within 5 s"));
  }
}
