// Fewer intra-op threads while other processes keep this process's CPUs busy. OpenMP's
// threads meet at a barrier after every parallel region, hundreds a training step; when
// another process holds one of the cores, the team waits for its descheduled member at
// each of them (measured on two cores: 2 threads beside two other CPU-bound processes
// kept 14-20% of their solo throughput, 1 thread kept 71%; bench/README.md). No spin
// setting fixes that without slowing the solo run (passive waiting: 2.6x slower alone).
// So at loop boundaries (each loader batch, each benchmark step) the process measures,
// at most once a second, the CPU time others used on the CPUs of its affinity mask
// (/proc/stat less its own getrusage) and runs on what is left: at least one thread,
// at most the count set_threads() chose. It lowers at once and raises only after two
// measurements agree. Only a count spacequant chose adapts (the affinity and SLURM
// rules), never one the user gave (--threads, OMP_NUM_THREADS); SPACEQUANT_OMP_DEFAULTS=0
// turns it off. No torch here.
#pragma once

#include <string>
#include <vector>

#include "util/cpus.h"

namespace sq {

// Called by set_threads(): the base count and whether it may adapt.
void govern_threads(const ThreadChoice& base);
// At a loop boundary, on the thread that set the threads.
void adapt_threads();
// While one is alive: the base count of threads and no adapting. For evaluations whose
// float results must be equal from one stage to the next (the study's Table I rows of
// one model through different engines): another thread count reorders the heads' sums.
class FixedThreads {
 public:
  FixedThreads();
  ~FixedThreads();
  FixedThreads(const FixedThreads&) = delete;
  FixedThreads& operator=(const FixedThreads&) = delete;

 private:
  bool was_active_;
};

// Whether the threads adapt now, and how many there are (for messages and tests).
bool threads_adapt();
int governed_threads();

// The pieces, for tests: the busy time (user, nice, system, irq, softirq, steal) in
// clock ticks of the listed CPUs of a /proc/stat text; the threads to run when others
// use `others` of `cpus` CPUs (at least 1, at most `base`).
long long busy_ticks(const std::string& proc_stat, const std::vector<int>& cpus);
int threads_beside(double others, int cpus, int base);

}  // namespace sq
