#include "util/cpus.h"

#include <ATen/Parallel.h>
#include <sched.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <sstream>

#include "util/error.h"
#include "util/fs.h"
#include "util/load_governor.h"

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

// CPUs of one cgroup directory's quota, 0 when it has none (or one that does not parse:
// the kernel's files, not the user's input, so no error).
double quota_in(const std::string& dir) {
  try {
    std::istringstream v2(read_text_file_or_empty(dir + "/cpu.max"));  // "max 100000" or "200000 100000"
    std::string quota;
    double period = 0;
    if (v2 >> quota >> period && quota != "max" && period > 0) return std::max(0.0, std::stod(quota) / period);
    const std::string q1 = read_text_file_or_empty(dir + "/cpu.cfs_quota_us");
    const std::string p1 = read_text_file_or_empty(dir + "/cpu.cfs_period_us");
    if (!q1.empty() && !p1.empty() && std::stod(q1) > 0 && std::stod(p1) > 0) return std::stod(q1) / std::stod(p1);
  } catch (const std::exception&) {
  }
  return 0;
}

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

double cgroup_cpu_quota(const std::string& self_cgroup, const std::string& cgroup_root) {
  double least = 0;
  std::istringstream lines(self_cgroup);
  for (std::string line; std::getline(lines, line);) {
    // "0::/path" (v2) or "4:cpu,cpuacct:/path" (v1)
    const size_t a = line.find(':'), b = line.find(':', a + 1);
    if (a == std::string::npos || b == std::string::npos) continue;
    const std::string controllers = line.substr(a + 1, b - a - 1);
    std::string path = line.substr(b + 1);
    std::vector<std::string> bases;
    if (controllers.empty()) {
      bases = {cgroup_root, cgroup_root + "/unified"};  // v2, or v2 beside v1 (hybrid)
    } else {
      std::istringstream names(controllers);
      bool cpu = false;
      for (std::string n; std::getline(names, n, ',');) cpu = cpu || n == "cpu";
      if (!cpu) continue;
      bases = {cgroup_root + "/" + controllers, cgroup_root + "/cpu"};
    }
    for (const auto& base : bases)
      for (std::string p = path;; p = p.substr(0, p.rfind('/'))) {  // the cgroup, then each parent
        const double q = quota_in(base + (p == "/" ? "" : p));
        if (q > 0 && (least == 0 || q < least)) least = q;
        if (p.empty() || p == "/" || p.rfind('/') == std::string::npos) break;
      }
  }
  return least;
}

double cgroup_cpu_quota() { return cgroup_cpu_quota(read_text_file_or_empty("/proc/self/cgroup")); }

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
  const std::string shared = ", shared by " + std::to_string(sharers) + " process" + (sharers == 1 ? "" : "es");
  const double quota = cgroup_cpu_quota();
  if (quota > 0 && std::ceil(quota) < mask) {
    const int cpus = static_cast<int>(std::ceil(quota));
    char q[32];
    std::snprintf(q, sizeof q, "%.2f", quota);
    return {std::max(1, cpus / sharers), "cgroup quota",
            std::string("a cgroup CPU quota of ") + q + " CPUs (" + std::to_string(mask) + " in the affinity mask)" + shared};
  }
  c.threads = std::max(1, mask / sharers);
  c.from = "affinity";
  c.detail = std::to_string(mask) + " CPU" + (mask == 1 ? "" : "s") + " in the affinity mask (of " +
             std::to_string(online_cpus()) + " online)" + shared;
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
