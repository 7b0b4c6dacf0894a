// Threads from the process's real CPUs (util/cpus.h), the OpenMP waiting the CLI sets by
// re-executing itself (util/openmp_wait.h), and sweep shards dividing a node's CPUs
// (util/shard_registry.h): the rules directly, then what `spacequant info` reports under
// taskset, OMP_NUM_THREADS, SLURM_CPUS_PER_TASK and --threads.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <ATen/Parallel.h>
#include <sched.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <map>
#include <nlohmann/json.hpp>
#include <thread>

#include "support/test_support.h"
#include "util/shard_registry.h"
#include "util/cpus.h"
#include "util/fs.h"
#include "util/load_governor.h"

namespace fs = std::filesystem;

namespace {

sq::EnvLookup env(const std::map<std::string, std::string>& vars) {
  return [vars](const char* name) -> const char* {
    auto it = vars.find(name);
    return it == vars.end() ? nullptr : it->second.c_str();
  };
}

// `spacequant info --json` with the launcher variables cleared, then `vars` set.
nlohmann::json info(const std::string& vars, const std::string& prefix = "", const std::string& args = "") {
  const auto r = sq::test::run_shell(prefix + " env -u OMP_NUM_THREADS -u SLURM_CPUS_PER_TASK -u OMP_WAIT_POLICY " +
                                     "-u GOMP_SPINCOUNT -u SPACEQUANT_OMP_DEFAULTS -u SPACEQUANT_OMP_DEFAULTS_SET " +
                                     vars + " " + SPACEQUANT_CLI_PATH + " info --json " + args);
  EXPECT_EQ(r.rc, 0) << r.output;
  return nlohmann::json::parse(r.output.substr(r.output.find('{')));
}

}  // namespace

TEST(Cpus, TheAffinityMaskIsWhatSchedGetaffinitySays) {
  cpu_set_t set;
  CPU_ZERO(&set);
  ASSERT_EQ(sched_getaffinity(0, sizeof set, &set), 0);
  EXPECT_EQ(sq::affinity_cpus(), CPU_COUNT(&set));
  EXPECT_LE(sq::affinity_cpus(), sq::online_cpus());
  const auto c = sq::choose_threads(0, 1, env({}));
  if (c.from == "cgroup quota") {  // a container with --cpus below its mask: the quota's CPUs
    EXPECT_EQ(c.threads, static_cast<int>(std::ceil(sq::cgroup_cpu_quota())));
    EXPECT_LT(c.threads, CPU_COUNT(&set));
  } else {
    EXPECT_EQ(c.threads, CPU_COUNT(&set));
    EXPECT_EQ(c.from, "affinity");
  }
}

TEST(Cpus, PrecedenceFlagThenOmpNumThreadsThenSlurmThenAffinity) {
  const auto all = env({{"OMP_NUM_THREADS", "3"}, {"SLURM_CPUS_PER_TASK", "1"}});
  EXPECT_EQ(sq::choose_threads(5, 1, all).threads, 5);
  EXPECT_EQ(sq::choose_threads(5, 1, all).from, "--threads");
  EXPECT_EQ(sq::choose_threads(0, 1, all).threads, 3);
  EXPECT_EQ(sq::choose_threads(0, 1, all).from, "OMP_NUM_THREADS");
  // Nested levels: the outer team's count.
  EXPECT_EQ(sq::choose_threads(0, 1, env({{"OMP_NUM_THREADS", "4,2"}})).threads, 4);
  const auto slurm = sq::choose_threads(0, 4, env({{"SLURM_CPUS_PER_TASK", "1"}}));
  EXPECT_EQ(slurm.threads, 1);
  EXPECT_EQ(slurm.from, "SLURM_CPUS_PER_TASK");
  // SLURM's grant is capped by the mask; it is per task, so sharers do not divide it.
  const auto big = sq::choose_threads(0, 4, env({{"SLURM_CPUS_PER_TASK", "4096"}}));
  EXPECT_EQ(big.threads, sq::affinity_cpus());
  EXPECT_THAT(big.detail, ::testing::HasSubstr("capped at the"));
  // OMP_NUM_THREADS is the user's word: not capped, not divided.
  EXPECT_EQ(sq::choose_threads(0, 8, env({{"OMP_NUM_THREADS", "64"}})).threads, 64);
}

TEST(Cpus, SharersDivideTheAffinityRuleNeverBelowOne) {
  const int mask = sq::affinity_cpus();
  const int cpus = sq::choose_threads(0, 1, env({})).threads;  // the mask, or a smaller cgroup quota
  EXPECT_LE(cpus, mask);
  EXPECT_EQ(sq::choose_threads(0, 2, env({})).threads, std::max(1, cpus / 2));
  EXPECT_EQ(sq::choose_threads(0, 1000, env({})).threads, 1);
  EXPECT_THAT(sq::choose_threads(0, 3, env({})).detail, ::testing::HasSubstr("shared by 3 processes"));
}

TEST(Cpus, WorkersFollowTheSameCpus) {
  EXPECT_EQ(sq::choose_workers(3, 1, env({})), 3);
  EXPECT_EQ(sq::choose_workers(0, 1, env({})), 0);  // decode in the calling thread
  EXPECT_EQ(sq::choose_workers(-1, 1, env({{"OMP_NUM_THREADS", "1"}})), 1);
  EXPECT_EQ(sq::choose_workers(-1, 1, env({{"OMP_NUM_THREADS", "2"}})), 2);
  EXPECT_EQ(sq::choose_workers(-1, 1, env({{"OMP_NUM_THREADS", "5"}})), 2);
  EXPECT_EQ(sq::choose_workers(-1, 1, env({{"OMP_NUM_THREADS", "12"}})), 6);
  EXPECT_EQ(sq::choose_workers(-1, 1, env({{"OMP_NUM_THREADS", "64"}})), 8);
  EXPECT_THAT(sq::test::error_of([] { sq::choose_workers(-2, 1, env({})); }), ::testing::HasSubstr("--workers -2"));
}

TEST(Cpus, MalformedVariablesAreNamedErrors) {
  EXPECT_THAT(sq::test::error_of([] { sq::choose_threads(0, 1, env({{"OMP_NUM_THREADS", "many"}})); }),
              ::testing::HasSubstr("OMP_NUM_THREADS='many' is not a positive thread count"));
  EXPECT_THAT(sq::test::error_of([] { sq::choose_threads(0, 1, env({{"OMP_NUM_THREADS", "0"}})); }),
              ::testing::HasSubstr("OMP_NUM_THREADS='0'"));
  EXPECT_THAT(sq::test::error_of([] { sq::choose_threads(0, 1, env({{"SLURM_CPUS_PER_TASK", "-2"}})); }),
              ::testing::HasSubstr("SLURM_CPUS_PER_TASK='-2' is not an integer in 1.."));
  EXPECT_THAT(sq::test::error_of([] { sq::choose_threads(-1, 1, env({})); }), ::testing::HasSubstr("--threads -1"));
}

TEST(Cpus, InfoReportsTheChoiceUnderTasksetAndTheVariables) {
  const auto free = info("");
  const auto expected = sq::choose_threads(0, 1, env({}));  // the mask, or a smaller cgroup quota
  EXPECT_EQ(free["threads"], expected.threads);
  EXPECT_EQ(free["threads_from"], expected.from);
  EXPECT_EQ(free["affinity_cpus"], sq::affinity_cpus());
  // One CPU of the mask: one thread, one loader worker, whatever the machine has.
  const auto pinned = info("", "taskset -c " + std::to_string(sq::affinity_cpu_list().front()));
  EXPECT_EQ(pinned["threads"], 1);
  EXPECT_EQ(pinned["threads_from"], "affinity");
  EXPECT_EQ(pinned["affinity_cpus"], 1);
  EXPECT_EQ(pinned["online_cpus"], sq::online_cpus());
  EXPECT_EQ(pinned["workers"], 1);
  EXPECT_EQ(info("OMP_NUM_THREADS=3")["threads"], 3);
  EXPECT_EQ(info("OMP_NUM_THREADS=3")["threads_from"], "OMP_NUM_THREADS");
  EXPECT_EQ(info("SLURM_CPUS_PER_TASK=1")["threads"], 1);
  EXPECT_EQ(info("SLURM_CPUS_PER_TASK=1")["threads_from"], "SLURM_CPUS_PER_TASK");
  const auto flag = info("OMP_NUM_THREADS=3 SLURM_CPUS_PER_TASK=1", "", "--threads 5");
  EXPECT_EQ(flag["threads"], 5);
  EXPECT_EQ(flag["threads_from"], "--threads");
  const auto bad = sq::test::run_shell("env OMP_NUM_THREADS=lots " + std::string(SPACEQUANT_CLI_PATH) + " info");
  EXPECT_NE(bad.rc, 0);
  EXPECT_THAT(bad.output, ::testing::HasSubstr("OMP_NUM_THREADS='lots'"));
  const auto workers = sq::test::run_cli("info --workers lots");
  EXPECT_NE(workers.rc, 0);
  EXPECT_THAT(workers.output, ::testing::HasSubstr("--workers 'lots': allowed: auto or an integer 0..1024"));
  const auto threads = sq::test::run_cli("info --threads -2");
  EXPECT_NE(threads.rc, 0);
  EXPECT_THAT(threads.output, ::testing::HasSubstr("--threads -2 must be >= 0"));
}

TEST(OpenMpWait, TheCliSetsItsSpinCountUnlessTheUserSetOneOrTurnedItOff) {
  // Fresh shell: spacequant re-executed itself with GOMP_SPINCOUNT set.
  const auto ours = info("")["openmp"];
  EXPECT_EQ(ours["set_by"], "spacequant");
  EXPECT_EQ(ours["GOMP_SPINCOUNT"], "10000");
  EXPECT_EQ(ours["OMP_WAIT_POLICY"], "");
  // The user's own settings are left alone, either variable.
  const auto passive = info("OMP_WAIT_POLICY=PASSIVE")["openmp"];
  EXPECT_EQ(passive["set_by"], "user");
  EXPECT_EQ(passive["OMP_WAIT_POLICY"], "PASSIVE");
  EXPECT_EQ(passive["GOMP_SPINCOUNT"], "");
  const auto spin = info("GOMP_SPINCOUNT=300000")["openmp"];
  EXPECT_EQ(spin["set_by"], "user");
  EXPECT_EQ(spin["GOMP_SPINCOUNT"], "300000");
  // The off switch: libgomp's defaults, as before.
  const auto off = info("SPACEQUANT_OMP_DEFAULTS=0")["openmp"];
  EXPECT_THAT(off["set_by"].get<std::string>(), ::testing::HasSubstr("libgomp defaults"));
  EXPECT_EQ(off["GOMP_SPINCOUNT"], "");
}

// What libgomp itself holds (it prints its settings at load with OMP_DISPLAY_ENV).
TEST(OpenMpWait, LibgompReadsTheSetting) {
  const auto gomp = [](const std::string& vars) {
    const auto r = sq::test::run_shell("env -u OMP_WAIT_POLICY -u GOMP_SPINCOUNT -u SPACEQUANT_OMP_DEFAULTS "
                                       "-u SPACEQUANT_OMP_DEFAULTS_SET OMP_DISPLAY_ENV=VERBOSE " + vars + " " +
                                       SPACEQUANT_CLI_PATH + " --version");
    EXPECT_EQ(r.rc, 0) << r.output;
    const size_t at = r.output.find("GOMP_SPINCOUNT = '");
    return at == std::string::npos ? std::string("(not printed)") : r.output.substr(at + 18, r.output.find('\'', at + 18) - at - 18);
  };
  EXPECT_EQ(gomp(""), "10000");
  EXPECT_EQ(gomp("GOMP_SPINCOUNT=2000"), "2000");
  EXPECT_EQ(gomp("SPACEQUANT_OMP_DEFAULTS=0"), "300000");  // libgomp's own default
  EXPECT_EQ(gomp("OMP_WAIT_POLICY=PASSIVE"), "0");         // passive: no spinning
}

TEST(OpenMpWait, TheReexecutedProcessKeepsItsArgumentsAndExitCode) {
  const std::string clean = "env -u OMP_WAIT_POLICY -u GOMP_SPINCOUNT -u SPACEQUANT_OMP_DEFAULTS_SET ";
  const auto bad = sq::test::run_shell(clean + SPACEQUANT_CLI_PATH + " info --bits w4a9");
  EXPECT_EQ(bad.rc, 1);
  EXPECT_THAT(bad.output, ::testing::HasSubstr("w4a9"));
  const auto usage = sq::test::run_shell(clean + SPACEQUANT_CLI_PATH + " no-such-command");
  EXPECT_EQ(usage.rc, 2);
  EXPECT_THAT(usage.output, ::testing::HasSubstr("unknown command 'no-such-command'"));
}

TEST(ShardRegistry, LiveNeighboursOnOverlappingCpusCountAndStaleOnesAreRemoved) {
  const std::string dir = (fs::temp_directory_path() / ("sq_cpu_share_" + std::to_string(::getpid()))).string();
  fs::remove_all(dir);
  sq::ShardRegistry mine(dir);
  EXPECT_EQ(mine.sharers(), 1);
  // A neighbour: a child process that registers and waits to be killed.
  int ready[2];
  ASSERT_EQ(::pipe(ready), 0);
  const pid_t child = ::fork();
  if (child == 0) {
    {
      sq::ShardRegistry theirs(dir);
      const char ok = 1;
      (void)!::write(ready[1], &ok, 1);
      ::pause();
    }
    ::_exit(0);
  }
  char ok = 0;
  ASSERT_EQ(::read(ready[0], &ok, 1), 1);
  EXPECT_EQ(mine.sharers(), 2);
  ::kill(child, SIGKILL);  // no destructor runs: its file stays, stale
  ::waitpid(child, nullptr, 0);
  int files = 0;
  for (const auto& e : fs::directory_iterator(dir)) files += e.path().extension() == ".json";
  EXPECT_EQ(files, 2);
  EXPECT_EQ(mine.sharers(), 1);
  files = 0;
  for (const auto& e : fs::directory_iterator(dir)) files += e.path().extension() == ".json";
  EXPECT_EQ(files, 1);  // the stale one was removed
  // A live registration (this process's pid and start time under another name) on
  // other CPUs does not share this process's; on the same, it does; one whose start time
  // is not its pid's (a recycled pid) is stale.
  const auto cpus = sq::affinity_cpu_list();
  nlohmann::json other = sq::read_json_file(mine.file());
  other["cpus"] = std::vector<int>{cpus.back() + 1000};
  sq::write_json_atomic(dir + "/elsewhere.json", other);
  EXPECT_EQ(mine.sharers(), 1);
  other["cpus"] = std::vector<int>{cpus.back()};
  sq::write_json_atomic(dir + "/elsewhere.json", other);
  EXPECT_EQ(mine.sharers(), 2);
  other["start_time"] = other["start_time"].get<long long>() - 1;
  sq::write_json_atomic(dir + "/elsewhere.json", other);
  EXPECT_EQ(mine.sharers(), 1);
  EXPECT_FALSE(fs::exists(dir + "/elsewhere.json"));
}

TEST(SharedCpus, BusyTicksOfTheListedCpus) {
  const std::string stat =
      "cpu  100 0 50 1000 10 2 3 4 0 0\n"
      "cpu0 10 1 5 500 5 2 3 4 7 0\n"  // guest (7) is inside user already
      "cpu1 90 0 45 500 5 0 0 0 0 0\n"
      "intr 12345 0 0\n";
  EXPECT_EQ(sq::busy_ticks(stat, {0}), 10 + 1 + 5 + 2 + 3 + 4);
  EXPECT_EQ(sq::busy_ticks(stat, {1}), 90 + 45);
  EXPECT_EQ(sq::busy_ticks(stat, {0, 1}), 25 + 135);
  EXPECT_EQ(sq::busy_ticks(stat, {7}), 0);
}

TEST(SharedCpus, ThreadsBesideOtherProcesses) {
  EXPECT_EQ(sq::threads_beside(0.0, 2, 2), 2);
  EXPECT_EQ(sq::threads_beside(0.25, 2, 2), 2);  // a little background work: keep the team
  EXPECT_EQ(sq::threads_beside(0.35, 2, 2), 1);  // a third of a core taken already stalls it
  EXPECT_EQ(sq::threads_beside(1.0, 2, 2), 1);
  EXPECT_EQ(sq::threads_beside(5.0, 2, 2), 1);  // never below one
  EXPECT_EQ(sq::threads_beside(0.0, 8, 4), 4);  // never above the chosen count
  EXPECT_EQ(sq::threads_beside(2.5, 8, 8), 5);
}

// A process that keeps one of this process's CPUs busy: the threads drop below the
// chosen count within a few measurements. (Other tests running beside this one only
// make the drop likelier; a measurement that saw nothing would fail it.)
TEST(SharedCpus, ABusyNeighbourLowersTheThreads) {
  const auto cpus = sq::affinity_cpu_list();
  if (cpus.size() < 2) GTEST_SKIP() << "one CPU: one thread, nothing to lower";
  ::unsetenv("OMP_NUM_THREADS");  // the suite fixes the count (tests/CMakeLists.txt); this tests the adapting one
  const sq::ThreadChoice base = sq::set_threads(0, 1);
  if (!sq::threads_adapt()) GTEST_SKIP() << "the count came from " << base.from << ", which does not adapt";
  const pid_t burner = ::fork();
  if (burner == 0) {
    cpu_set_t one;
    CPU_ZERO(&one);
    CPU_SET(cpus.front(), &one);
    sched_setaffinity(0, sizeof one, &one);
    for (volatile unsigned long i = 0;; ++i) {
    }
  }
  int lowest = sq::governed_threads();
  const auto t0 = std::chrono::steady_clock::now();
  while (std::chrono::steady_clock::now() - t0 < std::chrono::seconds(6) && lowest == base.threads) {
    sq::adapt_threads();
    lowest = std::min(lowest, sq::governed_threads());
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  if (lowest < base.threads) {
    {  // Evaluations that must agree to the last digit run on the chosen count, unadapted.
      const sq::FixedThreads fixed;
      EXPECT_EQ(at::get_num_threads(), base.threads);
      EXPECT_FALSE(sq::threads_adapt());
      std::this_thread::sleep_for(std::chrono::milliseconds(1100));
      sq::adapt_threads();
      EXPECT_EQ(at::get_num_threads(), base.threads);
    }
    EXPECT_TRUE(sq::threads_adapt());
    EXPECT_EQ(at::get_num_threads(), sq::governed_threads());
  }
  ::kill(burner, SIGKILL);
  ::waitpid(burner, nullptr, 0);
  EXPECT_LT(lowest, base.threads);
  EXPECT_GE(lowest, 1);
  sq::set_threads(1);
}

// `docker --cpus 1.5` and friends: a CPU quota in the process's cgroup or a parent.
TEST(Cpus, CgroupQuotaV2AndV1AlongThePath) {
  const std::string root = (fs::temp_directory_path() / ("sq_cgroup_" + std::to_string(::getpid()))).string();
  fs::remove_all(root);
  fs::create_directories(root + "/job/task");
  sq::write_file_atomic(root + "/cpu.max", "max 100000\n");
  sq::write_file_atomic(root + "/job/cpu.max", "150000 100000\n");  // 1.5 CPUs on the parent
  sq::write_file_atomic(root + "/job/task/cpu.max", "max 100000\n");
  EXPECT_DOUBLE_EQ(sq::cgroup_cpu_quota("0::/job/task\n", root), 1.5);
  EXPECT_DOUBLE_EQ(sq::cgroup_cpu_quota("0::/\n", root), 0.0);  // no quota at the root
  fs::create_directories(root + "/cpu,cpuacct/slurm");
  sq::write_file_atomic(root + "/cpu,cpuacct/slurm/cpu.cfs_quota_us", "400000\n");
  sq::write_file_atomic(root + "/cpu,cpuacct/slurm/cpu.cfs_period_us", "100000\n");
  EXPECT_DOUBLE_EQ(sq::cgroup_cpu_quota("4:cpu,cpuacct:/slurm\n3:memory:/slurm\n", root), 4.0);
  sq::write_file_atomic(root + "/cpu,cpuacct/slurm/cpu.cfs_quota_us", "-1\n");  // v1's "none"
  EXPECT_DOUBLE_EQ(sq::cgroup_cpu_quota("4:cpu,cpuacct:/slurm\n", root), 0.0);
  EXPECT_DOUBLE_EQ(sq::cgroup_cpu_quota("garbage\n", root), 0.0);
  sq::write_file_atomic(root + "/job/cpu.max", "lots 100000\n");  // unparsable: no quota, no exception
  EXPECT_DOUBLE_EQ(sq::cgroup_cpu_quota("0::/job/task\n", root), 0.0);
  fs::remove_all(root);
}
