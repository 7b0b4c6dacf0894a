// Batch norm + scales + the next quantizer, folded into FINN MultiThreshold form.
// Per output channel c the requantizer f_c(acc) (quant/requantizer.h) is monotone in
// the integer accumulator, so with L = qmax - qmin levels it is exactly
//   increasing channel: f_c(acc) = qmin + #{k : acc >= t_ck}
//   decreasing channel (negative gamma): f_c(acc) = qmin + #{k : acc <= t_ck}
// for integer thresholds t_c1..t_cL, found by bisection over the accumulator's range.
// A constant channel (gamma 0) gets thresholds that always or never fire.
#pragma once

#include <cstdint>
#include <vector>

#include "export/ir/datatype.h"
#include "quant/requantizer.h"

namespace sq {

struct MultiThreshold {
  int64_t out_offset = 0;                       // qmin
  std::vector<bool> increasing;                 // per channel
  std::vector<std::vector<int64_t>> thresholds;  // [C][L], each row sorted ascending

  int64_t apply(int c, int64_t acc) const;
  int channels() const { return static_cast<int>(thresholds.size()); }
};

// The fewest bits of a signed type holding every threshold (at least 2): the width of
// a threshold in the HLS design's memories.
int threshold_bits(const MultiThreshold& mt);

// Thresholds of `r` over accumulators in [acc.lo, acc.hi] (values outside that range
// never occur). Always-firing thresholds are acc.lo, never-firing ones acc.hi + 1
// (increasing) or acc.lo - 1 (decreasing).
MultiThreshold fold_thresholds(const Requantizer& r, const AccRange& acc);
// The same with one accumulator range per channel (a conv's, from its weights).
MultiThreshold fold_thresholds(const Requantizer& r, const std::vector<AccRange>& acc);

}  // namespace sq
