#include "util/allocator.h"

#include <dlfcn.h>

namespace sq {

std::string active_allocator() {
  // tcmalloc exports tc_malloc and tc_version; it is active when the malloc symbol the
  // process resolves is tcmalloc's own (linked first, or preloaded).
  using VersionFn = const char* (*)(int*, int*, const char**);
  void* tc_malloc = dlsym(RTLD_DEFAULT, "tc_malloc");
  void* malloc_fn = dlsym(RTLD_DEFAULT, "malloc");
  if (tc_malloc != nullptr && tc_malloc == malloc_fn) {
    const auto version = reinterpret_cast<VersionFn>(dlsym(RTLD_DEFAULT, "tc_version"));
    return version ? std::string("tcmalloc (") + version(nullptr, nullptr, nullptr) + ")" : "tcmalloc";
  }
  return "glibc malloc";
}

}  // namespace sq
