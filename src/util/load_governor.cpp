#include "util/load_governor.h"

#include <ATen/Parallel.h>
#include <sys/resource.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <set>
#include <sstream>

#include "util/fs.h"
#include "util/openmp_wait.h"

namespace sq {

namespace {

using Clock = std::chrono::steady_clock;
constexpr double kInterval = 1.0;  // seconds between measurements

struct Governor {
  bool active = false;
  int base = 1, current = 1;
  std::vector<int> cpus;
  Clock::time_point last;
  long long last_busy = -1;
  double last_own = 0;
  int raise_votes = 0;  // consecutive measurements that would raise
};

Governor& governor() {
  static Governor g;
  return g;
}

double own_cpu_seconds() {
  rusage u{};
  ::getrusage(RUSAGE_SELF, &u);
  return u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec);
}

}  // namespace

long long busy_ticks(const std::string& proc_stat, const std::vector<int>& cpus) {
  const std::set<int> wanted(cpus.begin(), cpus.end());
  std::istringstream in(proc_stat);
  long long busy = 0;
  for (std::string line; std::getline(in, line);) {
    if (line.rfind("cpu", 0) != 0 || line.size() < 4 || !std::isdigit(static_cast<unsigned char>(line[3]))) continue;
    std::istringstream fields(line.substr(3));
    int id = -1;
    long long user = 0, nice = 0, system = 0, idle = 0, iowait = 0, irq = 0, softirq = 0, steal = 0;
    fields >> id >> user >> nice >> system >> idle >> iowait >> irq >> softirq >> steal;
    // guest time is already inside user and nice; idle and iowait are not busy.
    if (wanted.count(id)) busy += user + nice + system + irq + softirq + steal;
  }
  return busy;
}

int threads_beside(double others, int cpus, int base) {
  // A core others hold for a third of the time already stalls a team's barriers.
  const int left = static_cast<int>(std::floor(cpus - others + 0.3));
  return std::clamp(left, 1, std::max(1, base));
}

void govern_threads(const ThreadChoice& base) {
  Governor& g = governor();
  g = Governor{};
  g.base = g.current = base.threads;
  g.active = base.threads > 1 &&
             (base.from == "affinity" || base.from == "cgroup quota" || base.from == "SLURM_CPUS_PER_TASK") &&
             !omp_defaults_off();
  if (g.active) g.cpus = affinity_cpu_list();
}

void adapt_threads() {
  Governor& g = governor();
  if (!g.active) return;
  const auto now = Clock::now();
  if (g.last_busy >= 0 && std::chrono::duration<double>(now - g.last).count() < kInterval) return;
  const long long busy = busy_ticks(read_text_file_or_empty("/proc/stat"), g.cpus);
  const double own = own_cpu_seconds();
  if (g.last_busy >= 0) {
    const double dt = std::chrono::duration<double>(now - g.last).count();
    const double busy_s = static_cast<double>(busy - g.last_busy) / static_cast<double>(sysconf(_SC_CLK_TCK));
    const double others = std::max(0.0, busy_s - (own - g.last_own)) / dt;
    const int target = threads_beside(others, static_cast<int>(g.cpus.size()), g.base);
    g.raise_votes = target > g.current ? g.raise_votes + 1 : 0;
    if (target < g.current || g.raise_votes >= 2) {
      std::fprintf(stderr, "threads: %d -> %d (other processes used %.1f of this process's %zu CPUs)\n", g.current,
                   target, others, g.cpus.size());
      g.current = target;
      g.raise_votes = 0;
      at::set_num_threads(target);
    }
  }
  g.last = now;
  g.last_busy = busy;
  g.last_own = own;
}

FixedThreads::FixedThreads() : was_active_(governor().active) {
  Governor& g = governor();
  g.active = false;
  if (was_active_ && g.current != g.base) at::set_num_threads(g.base);
}

FixedThreads::~FixedThreads() {
  Governor& g = governor();
  g.active = was_active_;
  if (was_active_ && g.current != g.base) at::set_num_threads(g.current);
}

bool threads_adapt() { return governor().active; }
int governed_threads() { return governor().current; }

}  // namespace sq
