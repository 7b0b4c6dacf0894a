// Thresholding unit (finn-hlslib's Thresholding_Batch): a MultiThreshold on its own,
// here the shared quantizer requantizing a residual add's integer sum, PE channels
// per clock.  thresholds[PE][NF][LEVELS], increasing[PE][NF]: channel nf PE + pe.
// Clocks per frame: PIXELS C / PE.
#pragma once

#include <hls_stream.h>

#include "sq_hls/activation.h"
#include "sq_hls/cycles.h"
#include "sq_hls/packing.h"

namespace sqhls {

template <unsigned C, unsigned PE, uint64_t PIXELS, int IN_BITS, bool IN_SIGNED, int OUT_BITS, int LEVELS,
          int64_t OUT_OFFSET, class Thresholds>
void Thresholding(hls::stream<ap_uint<PE * IN_BITS>>& in, hls::stream<ap_uint<PE * OUT_BITS>>& out,
                  const Thresholds& thresholds, const bool (&increasing)[PE][C / PE],
                  const char* unit) {
  static_assert(C % PE == 0, "Thresholding: PE must divide the channels");
  constexpr unsigned NF = C / PE;
  uint64_t cycles = 0;
  for (uint64_t px = 0; px < PIXELS; ++px) {
    for (unsigned nf = 0; nf < NF; ++nf) {
#pragma HLS PIPELINE II=1
      ++cycles;
      const ap_uint<PE * IN_BITS> x = in.read();
      ap_int<IN_BITS + (IN_SIGNED ? 0 : 1)> values[PE];
#pragma HLS ARRAY_PARTITION variable=values complete
      for (unsigned pe = 0; pe < PE; ++pe) {
#pragma HLS UNROLL
        values[pe] = element<IN_BITS, IN_SIGNED>(x, pe);
      }
      write_activated<PE, OUT_BITS, LEVELS, OUT_OFFSET>(values, thresholds, increasing, nf, out);
    }
  }
  record_cycles(unit, cycles);
}

}  // namespace sqhls
