// The top's AXI4-Stream ports, as a DMA (or FINN's IODMA) drives them: each beat an
// ap_axiu whose TDATA holds one internal stream word in its low bits (the width rounded
// up to whole bytes), TKEEP and TSTRB all ones, TLAST on the last beat of every frame.
// The input's TLAST is not needed: a frame is a fixed number of words.
#pragma once

#include <ap_axi_sdata.h>
#include <hls_stream.h>

#include "sq_hls/cycles.h"
#include "sq_hls/packing.h"

namespace sqhls {

template <unsigned W, unsigned AXIS_W, uint64_t WORDS>
void AxisToStream(hls::stream<ap_axiu<AXIS_W, 0, 0, 0>>& in, hls::stream<ap_uint<W>>& out, const char* unit) {
  static_assert(AXIS_W >= W && AXIS_W % 8 == 0, "AXI4-Stream: TDATA must hold the word in whole bytes");
  for (uint64_t i = 0; i < WORDS; ++i) {
#pragma HLS PIPELINE II=1
    const ap_axiu<AXIS_W, 0, 0, 0> beat = in.read();
    ap_uint<W> word;
    copy_bits<W>(word, 0, beat.data, 0);
    out.write(word);
  }
  record_cycles(unit, WORDS);
}

template <unsigned W, unsigned AXIS_W, uint64_t WORDS>
void StreamToAxis(hls::stream<ap_uint<W>>& in, hls::stream<ap_axiu<AXIS_W, 0, 0, 0>>& out, const char* unit) {
  static_assert(AXIS_W >= W && AXIS_W % 8 == 0, "AXI4-Stream: TDATA must hold the word in whole bytes");
  for (uint64_t i = 0; i < WORDS; ++i) {
#pragma HLS PIPELINE II=1
    ap_axiu<AXIS_W, 0, 0, 0> beat;
    beat.data = 0;
    copy_bits<W>(beat.data, 0, in.read(), 0);
    beat.keep = -1;
    beat.strb = -1;
    beat.last = i == WORDS - 1;
    out.write(beat);
  }
  record_cycles(unit, WORDS);
}

}  // namespace sqhls
