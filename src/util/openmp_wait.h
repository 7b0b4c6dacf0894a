// How libtorch's OpenMP threads wait at the end of a parallel region. libgomp spins for
// GOMP_SPINCOUNT iterations (300,000 by default, about a millisecond) before it sleeps;
// libtorch runs hundreds of small parallel regions a step, and when the process shares
// its cores with other work a thread that was descheduled stalls the others, which spin
// through their time slices waiting for it: a training step measured 0.1 s alone took
// 7.1 s beside two other CPU-bound processes on two cores (bench/README.md, contention).
//
// libgomp reads OMP_WAIT_POLICY and GOMP_SPINCOUNT once, in its initializer, from the
// environment the process started with; nothing can change them afterwards, and a
// setenv() even in the first initializer is lost (libc itself is initialized later and
// resets environ). So the CLI calls apply_openmp_wait_defaults() from the executable's
// .preinit_array, which runs before every library's initializer (libtorch's static
// registrations included): when the user set neither variable (nor
// SPACEQUANT_OMP_DEFAULTS=0), it re-executes the binary once (/proc/self/exe, the same
// argv, the environment plus spacequant's setting). That costs one more load of the
// shared libraries, no more. The user's own settings always win. Not under valgrind
// (its tools would not follow the exec): there, nothing changes.
#pragma once

#include <string>

namespace sq {

// spacequant's setting, chosen by measurement (bench/README.md, contention).
inline constexpr char kSpinCountDefault[] = "10000";  // GOMP_SPINCOUNT

// Re-executes the process with the defaults set, or returns (settings already given,
// turned off, re-executed already, valgrind, or an exec that failed). `envp` is the
// environment the process started with; safe to call before libc is initialized.
void apply_openmp_wait_defaults(char** argv, char** envp);

// SPACEQUANT_OMP_DEFAULTS=0: no spin setting and no threads that follow the load.
bool omp_defaults_off();

struct OpenMpWait {
  std::string wait_policy;  // OMP_WAIT_POLICY, "" when unset
  std::string spin_count;   // GOMP_SPINCOUNT, "" when unset
  std::string set_by;       // "spacequant", "user", "libgomp defaults (SPACEQUANT_OMP_DEFAULTS=0)" or "libgomp defaults"
};
// What the running process's libgomp read.
OpenMpWait openmp_wait();

}  // namespace sq
