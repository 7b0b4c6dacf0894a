// Matrix-vector-activation unit (finn-hlslib's Matrix_Vector_Activate_Batch): for each
// input vector (a pixel, or a sliding window of MW = k^2 C elements) computes MH dot
// products, PE rows at a time, SIMD columns per clock, then thresholds them.
//   weights[PE][TILES] : TILES = (MH / PE)(MW / SIMD) words of SIMD weights; row
//                        nf PE + pe, columns sf SIMD .. sf SIMD + SIMD - 1 in tile
//                        nf (MW / SIMD) + sf; one ROM per PE (dimension 1 partitioned)
//   thresholds[PE][NF][LEVELS], increasing[PE][NF]: output channel nf PE + pe
//   DSP: the folding's resType (multiply in DSP slices, else in fabric)
// Clocks per frame: PIXELS (MH / PE)(MW / SIMD).
#pragma once

#include <hls_stream.h>

#include "sq_hls/activation.h"
#include "sq_hls/cycles.h"
#include "sq_hls/packing.h"

namespace sqhls {

template <unsigned MW, unsigned MH, unsigned SIMD, unsigned PE, uint64_t PIXELS, int IN_BITS, bool IN_SIGNED,
          int W_BITS, bool BIPOLAR, bool DSP, int ACC_BITS, int OUT_BITS, int LEVELS, int64_t OUT_OFFSET, class Thresholds>
void MatrixVectorActivate(hls::stream<ap_uint<SIMD * IN_BITS>>& in, hls::stream<ap_uint<PE * OUT_BITS>>& out,
                          const ap_uint<SIMD * W_BITS> (&weights)[PE][(MH / PE) * (MW / SIMD)],
                          const Thresholds& thresholds, const bool (&increasing)[PE][MH / PE],
                          const char* unit) {
  static_assert(MH % PE == 0 && MW % SIMD == 0, "MVAU: PE must divide MH and SIMD must divide MW");
  constexpr unsigned NF = MH / PE, SF = MW / SIMD;
  ap_uint<SIMD * IN_BITS> input[SF];  // the current vector, read once, reused by every row fold
  ap_int<ACC_BITS> acc[PE];
#pragma HLS ARRAY_PARTITION variable=acc complete
  uint64_t cycles = 0;
  for (uint64_t px = 0; px < PIXELS; ++px) {
    for (unsigned nf = 0; nf < NF; ++nf) {
      for (unsigned sf = 0; sf < SF; ++sf) {
#pragma HLS PIPELINE II=1
        ++cycles;
        if (nf == 0) input[sf] = in.read();
        for (unsigned pe = 0; pe < PE; ++pe) {
#pragma HLS UNROLL
          if (sf == 0) acc[pe] = 0;
          const ap_uint<SIMD * W_BITS> w = weights[pe][nf * SF + sf];
          for (unsigned s = 0; s < SIMD; ++s) {
#pragma HLS UNROLL
            acc[pe] += multiply<W_BITS, IN_BITS, IN_SIGNED>(weight_element<W_BITS, BIPOLAR>(w, s),
                                                            element<IN_BITS, IN_SIGNED>(input[sf], s),
                                                            std::integral_constant<bool, DSP>());
          }
        }
        if (sf == SF - 1) write_activated<PE, OUT_BITS, LEVELS, OUT_OFFSET>(acc, thresholds, increasing, nf, out);
      }
    }
  }
  record_cycles(unit, cycles);
}

}  // namespace sqhls
