// Environment variables, read through a lookup that tests can replace.
#pragma once

#include <cstdlib>
#include <functional>

namespace sq {

// Returns a variable's value or nullptr.
using EnvLookup = std::function<const char*(const char*)>;

inline const char* process_env(const char* name) { return std::getenv(name); }

// The integer value of `name` in lo..hi, `fallback` when unset; an error naming the
// variable, its value and the range otherwise.
int env_int(const EnvLookup& lookup, const char* name, int lo, int hi, int fallback);

}  // namespace sq
