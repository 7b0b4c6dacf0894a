// Reading numbers from JSON that came from elsewhere. nlohmann's get<int>() converts
// whatever number it finds: 4.5 becomes 4, and 1e30 (a double) has no int at all
// (undefined behaviour, found by the fuzzers). json_number<T> accepts for an integral T
// only an integer JSON number inside T's range, for double any finite number, and names
// `what` otherwise.
#pragma once

#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <string>
#include <type_traits>

#include "util/error.h"

namespace sq {

template <class T>
T json_number(const nlohmann::json& v, const std::string& what) {
  if constexpr (std::is_floating_point_v<T>) {
    SQ_CHECK(v.is_number() && std::isfinite(v.get<double>()), what << " must be a finite number, got " << v.dump());
    return static_cast<T>(v.get<double>());
  } else {
    static_assert(std::is_integral_v<T>);
    constexpr auto lo = std::numeric_limits<T>::min();
    constexpr auto hi = std::numeric_limits<T>::max();
    bool ok = false;
    if (v.is_number_unsigned()) {
      ok = v.get<uint64_t>() <= static_cast<uint64_t>(hi);
    } else if (v.is_number_integer()) {
      const int64_t x = v.get<int64_t>();
      ok = x >= 0 ? static_cast<uint64_t>(x) <= static_cast<uint64_t>(hi)
                  : std::is_signed_v<T> && x >= static_cast<int64_t>(lo);
    }
    SQ_CHECK(ok, what << " must be an integer in [" << +lo << ", " << +hi << "], got " << v.dump());
    return v.is_number_unsigned() ? static_cast<T>(v.get<uint64_t>()) : static_cast<T>(v.get<int64_t>());
  }
}

}  // namespace sq
