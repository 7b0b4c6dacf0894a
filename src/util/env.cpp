#include "util/env.h"

#include <string>

#include "util/error.h"

namespace sq {

int env_int(const EnvLookup& lookup, const char* name, int lo, int hi, int fallback) {
  const char* v = lookup(name);
  if (!v) return fallback;
  const std::string s = v;
  size_t pos = 0;
  long value = -1;
  try {
    value = std::stol(s, &pos);
  } catch (const std::exception&) {
    pos = 0;
  }
  SQ_CHECK(!s.empty() && pos == s.size() && value >= lo && value <= hi,
           "environment variable " << name << "='" << s << "' is not an integer in " << lo << ".." << hi);
  return static_cast<int>(value);
}

}  // namespace sq
