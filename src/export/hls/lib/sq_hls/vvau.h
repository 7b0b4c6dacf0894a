// Vector-vector-activation unit for depthwise convolutions (finn-hlslib's
// Vector_Vector_Activate_Batch): each of C channels is the dot product of its own
// K2 = k^2 window elements with its own k^2 weights; PE channels at a time, SIMD
// kernel positions per clock (SIMD window words of PE channels from the depthwise
// sliding-window generator), then thresholds.
//   weights[PE][TILES] : TILES = (C / PE)(K2 / SIMD) words of SIMD weights; channel
//                        nf PE + pe, kernel positions sf SIMD .. in tile nf (K2 / SIMD) + sf;
//                        one ROM per PE (dimension 1 partitioned)
//   thresholds[PE][NF][LEVELS], increasing[PE][NF]: channel nf PE + pe
// Clocks per frame: PIXELS (C / PE)(K2 / SIMD).
#pragma once

#include <hls_stream.h>

#include "sq_hls/activation.h"
#include "sq_hls/cycles.h"
#include "sq_hls/packing.h"

namespace sqhls {

template <unsigned C, unsigned K2, unsigned PE, unsigned SIMD, uint64_t PIXELS, int IN_BITS, bool IN_SIGNED,
          int W_BITS, bool BIPOLAR, bool DSP, int ACC_BITS, int OUT_BITS, int LEVELS, int64_t OUT_OFFSET, class Thresholds>
void VectorVectorActivate(hls::stream<ap_uint<PE * IN_BITS>>& in, hls::stream<ap_uint<PE * OUT_BITS>>& out,
                          const ap_uint<SIMD * W_BITS> (&weights)[PE][(C / PE) * (K2 / SIMD)],
                          const Thresholds& thresholds, const bool (&increasing)[PE][C / PE],
                          const char* unit) {
  static_assert(C % PE == 0 && K2 % SIMD == 0, "VVAU: PE must divide C and SIMD must divide k^2");
  constexpr unsigned NF = C / PE, SF = K2 / SIMD;
  ap_int<ACC_BITS> acc[PE];
#pragma HLS ARRAY_PARTITION variable=acc complete
  uint64_t cycles = 0;
  for (uint64_t px = 0; px < PIXELS; ++px) {
    for (unsigned nf = 0; nf < NF; ++nf) {
      for (unsigned sf = 0; sf < SF; ++sf) {
#pragma HLS PIPELINE II=1
        ++cycles;
        ap_uint<PE * IN_BITS> window[SIMD];
#pragma HLS ARRAY_PARTITION variable=window complete
        for (unsigned s = 0; s < SIMD; ++s) window[s] = in.read();
        for (unsigned pe = 0; pe < PE; ++pe) {
#pragma HLS UNROLL
          if (sf == 0) acc[pe] = 0;
          const ap_uint<SIMD * W_BITS> w = weights[pe][nf * SF + sf];
          for (unsigned s = 0; s < SIMD; ++s) {
#pragma HLS UNROLL
            acc[pe] += multiply<W_BITS, IN_BITS, IN_SIGNED>(weight_element<W_BITS, BIPOLAR>(w, s),
                                                            element<IN_BITS, IN_SIGNED>(window[s], pe),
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
