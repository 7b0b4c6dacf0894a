// FNV-1a (64-bit): the integrity checksum of what spacequant writes and reads back
// (checkpoint weights, the integer graph and its arrays). It detects bytes changed after
// writing; it is not a cryptographic signature.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>

namespace sq {

class Fnv1a {
 public:
  void add(const void* data, size_t n) {
    const auto* p = static_cast<const unsigned char*>(data);
    for (size_t i = 0; i < n; ++i) h_ = (h_ ^ p[i]) * 1099511628211ULL;
  }
  void add(const std::string& s) { add(s.data(), s.size()); }
  uint64_t value() const { return h_; }
  std::string hex() const;  // 16 lower-case hex digits

 private:
  uint64_t h_ = 1469598103934665603ULL;
};

std::string fnv1a_hex(const std::string& bytes);
std::string hex64(uint64_t v);  // 16 lower-case hex digits

}  // namespace sq
