// One layer's batch norm, input and weight scales and the next quantizer as one
// monotone per-channel map of the integer accumulator:
//   out_c = clamp(round((acc * a_c + b_c) / out_scale), range), round half to even,
// in float64 with exactly this order of operations. The integer engine applies it
// directly; export turns it into MultiThreshold thresholds (export/thresholds.h).
#pragma once

#include <cstdint>
#include <vector>

#include "quant/int_range.h"

namespace sq {

struct Requantizer {
  std::vector<double> a, b;  // one per channel
  double out_scale = 1;
  IntRange range;

  int64_t apply_one(int c, double acc) const;
  int channels() const { return static_cast<int>(a.size()); }
};

}  // namespace sq
