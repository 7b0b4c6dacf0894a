// The thresholds of the matrix, vector and thresholding units (FINN MultiThreshold):
// a value's activation is the number of its channel's LEVELS sorted thresholds that
// fire (acc >= t for an increasing channel, acc <= t for a decreasing one, i.e. a
// negative batch-norm gamma), plus the output offset (the quantizer's qmin).
// Threshold memories are either [PE][NF][LEVELS] of the unit's exact threshold type,
// read PE x LEVELS at a time (LUTRAM: the generated params partition dimensions 1 and
// 3), or [PE][NF] words of LEVELS packed T-bit thresholds (block RAM: one word per PE
// a clock, dimension 1 partitioned).
#pragma once

#include <hls_stream.h>

#include "sq_hls/packing.h"

namespace sqhls {

// Threshold l of PE pe, channel fold nf, in either layout.
template <int LEVELS, class T, unsigned PE, unsigned NF>
inline const T& threshold_at(const T (&t)[PE][NF][LEVELS], unsigned pe, unsigned nf, int l) {
  return t[pe][nf][l];
}
template <int LEVELS, int W, unsigned PE, unsigned NF>
inline ap_int<W / LEVELS> threshold_at(const ap_uint<W> (&t)[PE][NF], unsigned pe, unsigned nf, int l) {
  static_assert(W % LEVELS == 0, "packed thresholds: the word is not LEVELS whole thresholds");
  return ap_int<W / LEVELS>(element<W / LEVELS, true>(t[pe][nf], l));
}

// Activates PE values of channel fold nf (channels nf PE + pe) into one output word.
template <unsigned PE, int OUT_BITS, int LEVELS, int64_t OUT_OFFSET, unsigned NF, class Value, class Thresholds>
inline void write_activated(const Value (&values)[PE], const Thresholds& thresholds, const bool (&increasing)[PE][NF],
                            unsigned nf, hls::stream<ap_uint<PE * OUT_BITS>>& out) {
  ap_uint<PE * OUT_BITS> y;
  for (unsigned pe = 0; pe < PE; ++pe) {
#pragma HLS UNROLL
    int64_t fired = 0;
    for (int l = 0; l < LEVELS; ++l) {
#pragma HLS UNROLL
      const auto t = threshold_at<LEVELS>(thresholds, pe, nf, l);
      fired += increasing[pe][nf] ? (values[pe] >= t) : (values[pe] <= t);
    }
    set_element<OUT_BITS>(y, pe, OUT_OFFSET + fired);
  }
  out.write(y);
}

}  // namespace sqhls
