// Sliding-window generator (finn-hlslib's ConvolutionInputGenerator, with the
// convolution's zero padding done in place instead of by a separate FMPadding unit).
// Input: the feature map row by row, pixel by pixel, C / SIMD words of SIMD channels.
// Output, per output pixel:
//   standard:  for ky, kx: for each channel fold: a word   (the MVAU's column order)
//   depthwise: for each channel fold: for ky, kx: a word   (the VVAU's order)
// A line buffer of K + STRIDE rows; each clock reads one word (while the buffer has a
// free row) and writes one window word (once the rows it needs are in), so reading
// the next rows overlaps writing the current windows, as FINN's generator does.
#pragma once

#include <hls_stream.h>

#include "sq_hls/cycles.h"
#include "sq_hls/packing.h"

namespace sqhls {

template <unsigned K, unsigned STRIDE, unsigned PAD, unsigned IFM_H, unsigned IFM_W, unsigned OFM_H, unsigned OFM_W,
          unsigned C, unsigned SIMD, unsigned BITS, bool DEPTHWISE>
void ConvolutionInputGenerator(hls::stream<ap_uint<SIMD * BITS>>& in, hls::stream<ap_uint<SIMD * BITS>>& out,
                               const char* unit) {
  static_assert(C % SIMD == 0, "sliding window: SIMD must divide the channels");
  constexpr unsigned CF = C / SIMD, ROWS = K + STRIDE, WINDOW = K * K * CF;
  constexpr uint64_t READS = uint64_t(IFM_H) * IFM_W * CF, WRITES = uint64_t(OFM_H) * OFM_W * WINDOW;
  static ap_uint<SIMD * BITS> buffer[ROWS][IFM_W][CF];
  uint64_t rd = 0, wr = 0, cycles = 0;
  while (wr < WRITES || rd < READS) {
#pragma HLS PIPELINE II=1
    ++cycles;
    if (wr < WRITES) {
      const uint64_t pixel = wr / WINDOW, r = wr % WINDOW;
      const unsigned kpos = DEPTHWISE ? r % (K * K) : r / CF, cf = DEPTHWISE ? r / (K * K) : r % CF;
      const long iy = long(pixel / OFM_W) * STRIDE + kpos / K - long(PAD);
      const long ix = long(pixel % OFM_W) * STRIDE + kpos % K - long(PAD);
      const bool padding = iy < 0 || iy >= long(IFM_H) || ix < 0 || ix >= long(IFM_W);
      const uint64_t index = padding ? 0 : (uint64_t(iy) * IFM_W + uint64_t(ix)) * CF + cf;
      if (padding) {
        out.write(ap_uint<SIMD * BITS>(0));
        ++wr;
      } else if (index < rd) {
        out.write(buffer[iy % ROWS][ix][cf]);
        ++wr;
      }
    }
    if (rd < READS) {
      // The lowest input row the current output row still reads: rows below it are free.
      const long oy = wr < WRITES ? long(wr / WINDOW / OFM_W) : long(OFM_H);
      const long lowest = oy * long(STRIDE) - long(PAD) < 0 ? 0 : oy * long(STRIDE) - long(PAD);
      const uint64_t row = rd / (uint64_t(IFM_W) * CF);
      if (long(row) < lowest + long(ROWS)) {
        buffer[row % ROWS][(rd / CF) % IFM_W][rd % CF] = in.read();
        ++rd;
      }
    }
  }
  record_cycles(unit, cycles);
}

}  // namespace sqhls
