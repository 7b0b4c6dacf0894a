#include "util/cpus.h"

#include <ATen/Parallel.h>
#include <sched.h>
#include <unistd.h>

#include <algorithm>

#include "util/error.h"
#include "util/shared_cpus.h"

namespace sq {

std::vector<int> affinity_cpu_list() {
  std::vector<int> cpus;
  // A mask as large as the kernel's CPU count; CPU_SETSIZE (1024) is the usual bound.
  const int max_cpus = std::max<long>(CPU_SETSIZE, sysconf(_SC_NPROCESSORS_CONF));
  cpu_set_t* set = CPU_ALLOC(max_cpus);
  const size_t bytes = CPU_ALLOC_SIZE(max_cpus);
  CPU_ZERO_S(bytes, set);
  if (sched_getaffinity(0, bytes, set) == 0)
    for (int i = 0; i < max_cpus; ++i)
      if (CPU_ISSET_S(i, bytes, set)) cpus.push_back(i);
  CPU_FREE(set);
  if (cpus.empty()) cpus.push_back(0);  // no mask to read: one CPU, never zero
  return cpus;
}

int affinity_cpus() { return static_cast<int>(affinity_cpu_list().size()); }

int online_cpus() { return std::max(1L, sysconf(_SC_NPROCESSORS_ONLN)); }

namespace {

// OMP_NUM_THREADS is a list for nested levels ("4,2"): the first is the outer team.
int omp_num_threads(const EnvLookup& lookup) {
  const char* v = lookup("OMP_NUM_THREADS");
  if (!v) return 0;
  const std::string first = std::string(v).substr(0, std::string(v).find(','));
  const std::string value = v;
  try {
    return env_int([&](const char*) { return first.c_str(); }, "OMP_NUM_THREADS", 1, 1 << 16, 0);
  } catch (const Error&) {
    SQ_FAIL("environment variable OMP_NUM_THREADS='" << value
                                                     << "' is not a positive thread count (e.g. 4, or 4,2 for nested levels)");
  }
}

}  // namespace

ThreadChoice choose_threads(int requested, int sharers, const EnvLookup& lookup) {
  SQ_CHECK(requested >= 0, "--threads " << requested << " must be >= 0 (0 = from the process's CPUs)");
  ThreadChoice c;
  if (requested > 0) return {requested, "--threads", "--threads " + std::to_string(requested)};
  if (const int omp = omp_num_threads(lookup); omp > 0)
    return {omp, "OMP_NUM_THREADS", std::string("OMP_NUM_THREADS=") + lookup("OMP_NUM_THREADS")};
  const int mask = affinity_cpus();
  if (const int slurm = env_int(lookup, "SLURM_CPUS_PER_TASK", 1, 1 << 16, 0); slurm > 0) {
    const int n = std::min(slurm, mask);
    return {n, "SLURM_CPUS_PER_TASK",
            "SLURM_CPUS_PER_TASK=" + std::to_string(slurm) +
                (n < slurm ? ", capped at the " + std::to_string(mask) + " CPUs of the affinity mask" : "")};
  }
  sharers = std::max(1, sharers);
  c.threads = std::max(1, mask / sharers);
  c.from = "affinity";
  c.detail = std::to_string(mask) + " CPU" + (mask == 1 ? "" : "s") + " in the affinity mask (of " +
             std::to_string(online_cpus()) + " online), shared by " + std::to_string(sharers) + " process" +
             (sharers == 1 ? "" : "es");
  return c;
}

int choose_workers(int requested, int sharers, const EnvLookup& lookup) {
  SQ_CHECK(requested >= -1, "--workers " << requested << ": allowed: -1 (from the process's CPUs) or >= 0");
  if (requested >= 0) return requested;
  const int cpus = choose_threads(0, sharers, lookup).threads;
  return std::max(std::min(2, cpus), std::min(cpus / 2, 8));
}

ThreadChoice set_threads(int requested, int sharers) {
  ThreadChoice c = choose_threads(requested, sharers);
  at::set_num_threads(c.threads);
  govern_threads(c);
  return c;
}

std::string describe(const ThreadChoice& c) {
  return std::to_string(c.threads) + " (" + c.from + (c.from == "--threads" ? "" : ": " + c.detail) + ")";
}

}  // namespace sq
