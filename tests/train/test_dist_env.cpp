// The launch environment of a data-parallel job, as torchrun and srun set it.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <map>

#include "support/test_support.h"
#include "train/dist_env.h"

namespace {

sq::EnvLookup env(const std::map<std::string, std::string>& vars) {
  return [vars](const char* name) -> const char* {
    const auto it = vars.find(name);
    return it == vars.end() ? nullptr : it->second.c_str();
  };
}

TEST(DistEnv, NoLauncherIsOneProcess) {
  const auto e = sq::read_dist_env(env({}));
  EXPECT_FALSE(e.distributed());
  EXPECT_EQ(e.launcher, "none");
  EXPECT_EQ(e.world_size, 1);
}

TEST(DistEnv, TorchrunVariables) {
  const auto e = sq::read_dist_env(
      env({{"RANK", "3"}, {"WORLD_SIZE", "4"}, {"LOCAL_RANK", "1"}, {"MASTER_ADDR", "10.0.0.2"}, {"MASTER_PORT", "29511"}}));
  EXPECT_TRUE(e.distributed());
  EXPECT_EQ(e.launcher, "torchrun");
  EXPECT_EQ(e.rank, 3);
  EXPECT_EQ(e.world_size, 4);
  EXPECT_EQ(e.local_rank, 1);
  EXPECT_EQ(e.local_world_size, 4);  // no LOCAL_WORLD_SIZE: all on one node
  EXPECT_EQ(e.master_addr, "10.0.0.2");
  EXPECT_EQ(e.master_port, 29511);
  EXPECT_FALSE(e.agent_store);
  // Under torchrun's agent the store is the agent's: every rank is its client.
  const auto agent = sq::read_dist_env(env({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"TORCHELASTIC_USE_AGENT_STORE", "True"},
                                            {"TORCHELASTIC_RESTART_COUNT", "3"}}));
  EXPECT_TRUE(agent.agent_store);
  EXPECT_EQ(agent.restart_count, 3);
}

TEST(DistEnv, SlurmVariablesWithTheMasterFromTheNodeList) {
  const auto e = sq::read_dist_env(env({{"SLURM_PROCID", "5"},
                                        {"SLURM_NTASKS", "8"},
                                        {"SLURM_LOCALID", "1"},
                                        {"SLURM_NTASKS_PER_NODE", "2(x4)"},
                                        {"SLURM_JOB_NODELIST", "gpu[007-010,012],cpu1"}}));
  EXPECT_EQ(e.launcher, "slurm");
  EXPECT_EQ(e.rank, 5);
  EXPECT_EQ(e.world_size, 8);
  EXPECT_EQ(e.local_rank, 1);
  EXPECT_EQ(e.local_world_size, 2);
  EXPECT_EQ(e.master_addr, "gpu007");
  EXPECT_EQ(e.master_port, 29500);
  EXPECT_EQ(sq::first_slurm_host("a,b"), "a");
  EXPECT_EQ(sq::first_slurm_host("n[5-9]"), "n5");
  EXPECT_EQ(sq::first_slurm_host("rack[3]-node"), "rack3-node");
  // torchrun's variables win over SLURM's.
  const auto both = sq::read_dist_env(env({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"SLURM_PROCID", "1"}, {"SLURM_NTASKS", "4"}}));
  EXPECT_EQ(both.launcher, "torchrun");
  EXPECT_EQ(both.world_size, 2);
}

TEST(DistEnv, BadValuesNameTheVariable) {
  using sq::test::error_of;
  EXPECT_THAT(error_of([] { sq::read_dist_env(env({{"RANK", "2"}, {"WORLD_SIZE", "2"}})); }),
              ::testing::HasSubstr("RANK='2' is not an integer in 0..1"));
  EXPECT_THAT(error_of([] { sq::read_dist_env(env({{"RANK", "x"}, {"WORLD_SIZE", "2"}})); }),
              ::testing::HasSubstr("RANK='x'"));
  EXPECT_THAT(error_of([] { sq::read_dist_env(env({{"WORLD_SIZE", "2"}})); }),
              ::testing::HasSubstr("RANK and WORLD_SIZE must both be set"));
  EXPECT_THAT(error_of([] { sq::read_dist_env(env({{"RANK", "0"}, {"WORLD_SIZE", "2"}, {"MASTER_PORT", "70000"}})); }),
              ::testing::HasSubstr("MASTER_PORT='70000'"));
  EXPECT_THAT(error_of([] { sq::first_slurm_host("node[01-"); }), ::testing::HasSubstr("node[01-"));
}

// Gloo binds to the address the routing table picks towards the master.
TEST(DistEnv, TheLocalAddressTowardsTheMasterIsTheRoutesSource) {
  EXPECT_EQ(sq::local_address_towards("127.0.0.1", 29500), "127.0.0.1");
  EXPECT_EQ(sq::local_address_towards("127.0.0.5", 29500), "127.0.0.1");  // lo holds all of 127/8; the source is .1
  EXPECT_EQ(sq::local_address_towards("localhost", 29500), "127.0.0.1");   // IPv4 first
  using sq::test::error_of;
  EXPECT_THAT(error_of([] { sq::local_address_towards("no-such-master.invalid", 29500); }),
              ::testing::HasSubstr("the master address 'no-such-master.invalid' does not resolve"));
}

}  // namespace
