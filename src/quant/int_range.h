// Integer range of a b-bit code (no libtorch: the export and the integer engine use it).
#pragma once

#include <cstdint>

namespace sq {

// Signed narrow range is symmetric (weights: -(2^(b-1)-1)..2^(b-1)-1); signed full
// range is -2^(b-1)..2^(b-1)-1; unsigned 0..2^b-1.
struct IntRange {
  int64_t qmin = 0, qmax = 0;
};
IntRange int_range(int bits, bool is_signed, bool narrow);

}  // namespace sq
