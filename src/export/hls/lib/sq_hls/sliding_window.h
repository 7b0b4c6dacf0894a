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
  // The line buffer belongs to this call (one frame), not to the template instance:
  // units of the same shape are concurrent processes of the dataflow region.
  ap_uint<SIMD * BITS> buffer[ROWS][IFM_W][CF];
  // One block RAM per row (the cost model's K + stride line buffers): a clock writes one
  // row and reads another.
#pragma HLS ARRAY_PARTITION variable=buffer complete dim=1
#pragma HLS BIND_STORAGE variable=buffer type=ram_s2p impl=bram
#pragma HLS DEPENDENCE variable=buffer inter false
  // Write side: output pixel (oy, ox) and window position (ky, kx, cf); base is
  // (oy STRIDE - PAD) mod ROWS, the buffer slot of the window's first row. Read side:
  // input row, column and channel fold, and the row's slot. All advance by increments
  // and compare-and-reset, so no division sits in the loop's recurrence.
  unsigned oy = 0, ox = 0, ky = 0, kx = 0, cf = 0, base = (ROWS - PAD % ROWS) % ROWS;
  unsigned ry = 0, rx = 0, rcf = 0, rslot = 0;
  uint64_t rd = 0, wr = 0, cycles = 0;
  while (wr < WRITES || rd < READS) {
#pragma HLS PIPELINE II=1
    ++cycles;
    if (wr < WRITES) {
      const long iy = long(oy) * STRIDE + ky - long(PAD), ix = long(ox) * STRIDE + kx - long(PAD);
      const bool padding = iy < 0 || iy >= long(IFM_H) || ix < 0 || ix >= long(IFM_W);
      const uint64_t index = padding ? 0 : (uint64_t(iy) * IFM_W + uint64_t(ix)) * CF + cf;
      bool wrote = false;
      if (padding) {
        out.write(ap_uint<SIMD * BITS>(0));
        wrote = true;
      } else if (index < rd) {
        const unsigned slot = base + ky >= ROWS ? base + ky - ROWS : base + ky;
        out.write(buffer[slot][ix][cf]);
        wrote = true;
      }
      if (wrote) {
        ++wr;
        bool next_pixel = false;
        if (DEPTHWISE) {  // kx, ky, then the channel fold
          if (++kx == K) {
            kx = 0;
            if (++ky == K) {
              ky = 0;
              if (++cf == CF) {
                cf = 0;
                next_pixel = true;
              }
            }
          }
        } else if (++cf == CF) {  // the channel fold, then kx, ky
          cf = 0;
          if (++kx == K) {
            kx = 0;
            if (++ky == K) {
              ky = 0;
              next_pixel = true;
            }
          }
        }
        if (next_pixel && ++ox == OFM_W) {
          ox = 0;
          ++oy;
          base = base + STRIDE >= ROWS ? base + STRIDE - ROWS : base + STRIDE;
        }
      }
    }
    if (rd < READS) {
      // The lowest input row the current output row still reads: rows below it are free.
      const long first = (wr < WRITES ? long(oy) : long(OFM_H)) * long(STRIDE) - long(PAD);
      const long lowest = first < 0 ? 0 : first;
      if (long(ry) < lowest + long(ROWS)) {
        buffer[rslot][rx][rcf] = in.read();
        ++rd;
        if (++rcf == CF) {
          rcf = 0;
          if (++rx == IFM_W) {
            rx = 0;
            ++ry;
            if (++rslot == ROWS) rslot = 0;
          }
        }
      }
    }
  }
  record_cycles(unit, cycles);
}

}  // namespace sqhls
