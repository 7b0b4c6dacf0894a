// Which malloc this process runs on. The product links tcmalloc (CMake option
// SPACEQUANT_ALLOCATOR): glibc's malloc returns every large tensor to the OS, and the
// page faults of the next allocation then dominate libtorch's element-wise ops.
#pragma once

#include <string>

namespace sq {

// "tcmalloc (gperftools 2.10)" when tcmalloc's malloc is the one the process calls,
// else "glibc malloc".
std::string active_allocator();

}  // namespace sq
