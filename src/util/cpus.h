// How many threads a process runs, chosen from the CPUs it may really use. In order:
//   1. --threads N (N > 0): the user's flag;
//   2. OMP_NUM_THREADS (its first entry): PyTorch's convention, which torchrun sets to 1
//      per process when it starts several on a node;
//   3. SLURM_CPUS_PER_TASK: what srun / sbatch --cpus-per-task granted (at most the CPUs
//      of the affinity mask);
//   4. the CPUs of the process's affinity mask (sched_getaffinity: taskset, cgroup
//      cpusets, SLURM's task binding, `docker --cpuset-cpus`), or fewer where a cgroup
//      CPU quota allows fewer (`docker --cpus 2`: cpu.max, cpu.cfs_quota_us), divided
//      among the processes that share them (local data-parallel ranks, sweep shards).
// std::thread::hardware_concurrency() counts the machine's CPUs, not the process's: under
// `taskset -c 0` or a 4-CPU container on a 64-core host it says 64. No torch here.
#pragma once

#include <string>
#include <vector>

#include "util/env.h"

namespace sq {

struct ThreadChoice {
  int threads = 1;
  std::string from;    // which rule chose: "--threads", "OMP_NUM_THREADS", "SLURM_CPUS_PER_TASK", "affinity",
                       // "cgroup quota"
  std::string detail;  // why, in words ("2 CPUs in the affinity mask, shared by 1 process")
};

// The CPU numbers of this process's affinity mask (at least one entry).
std::vector<int> affinity_cpu_list();
int affinity_cpus();
int online_cpus();

// The CPUs a cgroup CPU quota grants (quota / period; cgroup v2 `cpu.max`, v1
// `cpu.cfs_quota_us` and `cpu.cfs_period_us`), the smallest along the process's cgroup
// path from `cgroup_root`; 0 when there is none. `self_cgroup` is /proc/self/cgroup's text.
double cgroup_cpu_quota(const std::string& self_cgroup, const std::string& cgroup_root = "/sys/fs/cgroup");
double cgroup_cpu_quota();  // this process's

// `requested` > 0 wins; `sharers` processes divide the affinity rule's CPUs. Errors name
// a malformed variable and what is allowed.
ThreadChoice choose_threads(int requested, int sharers = 1, const EnvLookup& lookup = process_env);

// Loader (decoding) threads: `requested` >= 0 as given (0 = decode in the calling
// thread); -1 = from the CPUs the thread rule gives this process: 1 on one CPU, 2 on two
// to five, CPUs / 2 beyond, at most 8.
int choose_workers(int requested, int sharers = 1, const EnvLookup& lookup = process_env);

// libtorch's intra-op threads: choose_threads(n, sharers).threads (Debian's libtorch
// starts with one), lowered while other processes use the CPUs when spacequant chose
// the count (util/load_governor.h). Returns the choice.
ThreadChoice set_threads(int requested, int sharers = 1);

// The rules' names and the thread count for a user to read: "2 (affinity: ...)".
std::string describe(const ThreadChoice& c);

}  // namespace sq
