#include "util/openmp_wait.h"

#include <alloca.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>

namespace sq {

namespace {

constexpr const char kMarker[] = "SPACEQUANT_OMP_DEFAULTS_SET";  // the process was re-executed with our setting
constexpr const char kSwitch[] = "SPACEQUANT_OMP_DEFAULTS";      // "0": leave libgomp's defaults

// The value of `name` in an environment array, or nullptr. Runs before libc is
// initialized (getenv would see an empty environment then): plain string functions only.
const char* find(char** envp, const char* name) {
  const size_t n = std::strlen(name);
  for (char** e = envp; e && *e; ++e)
    if (std::strncmp(*e, name, n) == 0 && (*e)[n] == '=') return *e + n + 1;
  return nullptr;
}

std::string env(const char* name) {
  const char* v = std::getenv(name);
  return v ? v : "";
}

}  // namespace

void apply_openmp_wait_defaults(char** argv, char** envp) {
  if (!argv || !envp || find(envp, "OMP_WAIT_POLICY") || find(envp, "GOMP_SPINCOUNT") || find(envp, kMarker))
    return;
  if (const char* off = find(envp, kSwitch); off && std::strcmp(off, "0") == 0) return;
  // valgrind's tools follow no exec by default; its preload library marks the process.
  if (const char* preload = find(envp, "LD_PRELOAD"); preload && std::strstr(preload, "vgpreload")) return;
  size_t n = 0;
  while (envp[n]) ++n;
  char** next = static_cast<char**>(alloca((n + 3) * sizeof(char*)));
  std::memcpy(next, envp, n * sizeof(char*));
  static char spin[] = "GOMP_SPINCOUNT=10000";
  static char marker[] = "SPACEQUANT_OMP_DEFAULTS_SET=1";
  static_assert(sizeof spin == sizeof "GOMP_SPINCOUNT=" + sizeof kSpinCountDefault - 1,
                "the spin count written here must be kSpinCountDefault");
  next[n] = spin;
  next[n + 1] = marker;
  next[n + 2] = nullptr;
  ::execve("/proc/self/exe", argv, next);
  // exec failed (no /proc): this process goes on with libgomp's defaults.
}

bool omp_defaults_off() { return env(kSwitch) == "0"; }

OpenMpWait openmp_wait() {
  OpenMpWait w{env("OMP_WAIT_POLICY"), env("GOMP_SPINCOUNT"), ""};
  if (!env(kMarker).empty() && w.spin_count == kSpinCountDefault && w.wait_policy.empty())
    w.set_by = "spacequant";
  else if (!w.wait_policy.empty() || !w.spin_count.empty())
    w.set_by = "user";
  else
    w.set_by = omp_defaults_off() ? "libgomp defaults (SPACEQUANT_OMP_DEFAULTS=0)" : "libgomp defaults";
  return w;
}

}  // namespace sq
