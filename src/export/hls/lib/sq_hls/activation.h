// The thresholds of the matrix, vector and thresholding units (FINN MultiThreshold):
// a value's activation is the number of its channel's LEVELS sorted thresholds that
// fire (acc >= t for an increasing channel, acc <= t for a decreasing one, i.e. a
// negative batch-norm gamma), plus the output offset (the quantizer's qmin).
// Threshold memories are [PE][NF][LEVELS] of the unit's exact threshold type, read
// PE x LEVELS at a time: the generated params partition dimensions 1 and 3.
#pragma once

#include <hls_stream.h>

#include "sq_hls/packing.h"

namespace sqhls {

template <int LEVELS, class Acc, class T>
inline int64_t activate(const Acc& acc, const T (&thresholds)[LEVELS], bool increasing, int64_t offset) {
  int64_t fired = 0;
  for (int l = 0; l < LEVELS; ++l) {
#pragma HLS UNROLL
    fired += increasing ? (acc >= thresholds[l]) : (acc <= thresholds[l]);
  }
  return offset + fired;
}

// Activates PE values of channel fold nf (channels nf PE + pe) into one output word.
template <unsigned PE, int OUT_BITS, int LEVELS, int64_t OUT_OFFSET, unsigned NF, class Value, class T>
inline void write_activated(const Value (&values)[PE], const T (&thresholds)[PE][NF][LEVELS],
                            const bool (&increasing)[PE][NF], unsigned nf, hls::stream<ap_uint<PE * OUT_BITS>>& out) {
  ap_uint<PE * OUT_BITS> y;
  for (unsigned pe = 0; pe < PE; ++pe) {
#pragma HLS UNROLL
    set_element<OUT_BITS>(y, pe, activate<LEVELS>(values[pe], thresholds[pe][nf], increasing[pe][nf], OUT_OFFSET));
  }
  out.write(y);
}

}  // namespace sqhls
