#include "util/checksum.h"

#include <cstdio>

namespace sq {

std::string hex64(uint64_t v) {
  char buf[17];
  std::snprintf(buf, sizeof buf, "%016llx", static_cast<unsigned long long>(v));
  return buf;
}

std::string Fnv1a::hex() const { return hex64(h_); }

std::string fnv1a_hex(const std::string& bytes) {
  Fnv1a h;
  h.add(bytes);
  return h.hex();
}

}  // namespace sq
