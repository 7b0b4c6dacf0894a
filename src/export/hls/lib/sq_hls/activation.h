// The thresholds of the matrix, vector and thresholding units (FINN MultiThreshold):
// a value's activation is the number of its channel's LEVELS sorted thresholds that
// fire (acc >= t for an increasing channel, acc <= t for a decreasing one, i.e. a
// negative batch-norm gamma), plus the output offset (the quantizer's qmin).
#pragma once

#include <hls_stream.h>

#include "sq_hls/packing.h"

namespace sqhls {

template <int LEVELS>
inline int64_t activate(int64_t acc, const int64_t (&thresholds)[LEVELS], bool increasing, int64_t offset) {
  int64_t fired = 0;
  for (int l = 0; l < LEVELS; ++l) {
#pragma HLS UNROLL
    fired += increasing ? (acc >= thresholds[l]) : (acc <= thresholds[l]);
  }
  return offset + fired;
}

// Activates PE values of channel fold nf (channels nf PE + pe) into one output word.
template <unsigned PE, int OUT_BITS, int LEVELS, int64_t OUT_OFFSET, unsigned NF, class Value>
inline void write_activated(const Value (&values)[PE], const int64_t (&thresholds)[PE][NF][LEVELS],
                            const bool (&increasing)[PE][NF], unsigned nf, hls::stream<ap_uint<PE * OUT_BITS>>& out) {
  ap_uint<PE * OUT_BITS> y;
  for (unsigned pe = 0; pe < PE; ++pe) {
#pragma HLS UNROLL
    set_element<OUT_BITS>(y, pe, activate<LEVELS>(values[pe], thresholds[pe][nf], increasing[pe][nf], OUT_OFFSET));
  }
  out.write(y);
}

}  // namespace sqhls
