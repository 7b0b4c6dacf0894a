// Stream plumbing of the dataflow pipeline (finn-hlslib's streamtools): width
// conversion between a producer's PE and a consumer's SIMD, duplication of a stream
// read by two units (a residual block's input) and the integer add joining them.
#pragma once

#include <hls_stream.h>

#include "sq_hls/cycles.h"
#include "sq_hls/packing.h"

namespace sqhls {

// C++11 constexpr: Vitis HLS documents C++14 for its front end, whose <numeric> has no lcm.
constexpr unsigned gcd_of(unsigned a, unsigned b) { return b == 0 ? a : gcd_of(b, a % b); }
constexpr unsigned lcm_of(unsigned a, unsigned b) { return a / gcd_of(a, b) * b; }

// IN_W-bit words to OUT_W-bit words, TOTAL_BITS per frame; both widths are whole
// elements of the same datatype. One pipelined loop over lcm(IN_W, OUT_W)-bit chunks,
// max(reads, writes) steps a chunk: step t reads word t while t < READS and writes word
// t - (STEPS - WRITES) once t >= STEPS - WRITES. Every write's bits have been read by
// then (a step reads before it writes), so the clocks counted are the loop's at II=1.
template <unsigned IN_W, unsigned OUT_W, uint64_t TOTAL_BITS>
void StreamingDataWidthConverter(hls::stream<ap_uint<IN_W>>& in, hls::stream<ap_uint<OUT_W>>& out, const char* unit) {
  constexpr unsigned CHUNK = lcm_of(IN_W, OUT_W);
  static_assert(TOTAL_BITS % CHUNK == 0, "width converter: a frame is not a whole number of chunks");
  constexpr unsigned READS = CHUNK / IN_W, WRITES = CHUNK / OUT_W;
  constexpr unsigned STEPS = READS > WRITES ? READS : WRITES;
  constexpr uint64_t ITERATIONS = TOTAL_BITS / CHUNK * STEPS;
  ap_uint<CHUNK> buffer = 0;
  unsigned t = 0;  // step within the chunk
  for (uint64_t i = 0; i < ITERATIONS; ++i) {
#pragma HLS PIPELINE II=1
    if (t < READS) copy_bits<IN_W>(buffer, t * IN_W, in.read(), 0);
    if (t >= STEPS - WRITES) {
      ap_uint<OUT_W> word;
      copy_bits<OUT_W>(word, 0, buffer, (t - (STEPS - WRITES)) * OUT_W);
      out.write(word);
    }
    t = t + 1 == STEPS ? 0 : t + 1;
  }
  record_cycles(unit, ITERATIONS);
}

template <unsigned W, uint64_t WORDS>
void DuplicateStreams(hls::stream<ap_uint<W>>& in, hls::stream<ap_uint<W>>& out0, hls::stream<ap_uint<W>>& out1,
                      const char* unit) {
  for (uint64_t i = 0; i < WORDS; ++i) {
#pragma HLS PIPELINE II=1
    const ap_uint<W> v = in.read();
    out0.write(v);
    out1.write(v);
  }
  record_cycles(unit, WORDS);
}

// out = a + b element-wise, PE elements per word.
template <unsigned PE, int A_BITS, bool A_SIGNED, int B_BITS, bool B_SIGNED, int OUT_BITS, uint64_t WORDS>
void AddStreams(hls::stream<ap_uint<PE * A_BITS>>& a, hls::stream<ap_uint<PE * B_BITS>>& b,
                hls::stream<ap_uint<PE * OUT_BITS>>& out, const char* unit) {
  for (uint64_t i = 0; i < WORDS; ++i) {
#pragma HLS PIPELINE II=1
    const ap_uint<PE * A_BITS> x = a.read();
    const ap_uint<PE * B_BITS> y = b.read();
    ap_uint<PE * OUT_BITS> z;
    for (unsigned p = 0; p < PE; ++p) {
#pragma HLS UNROLL
      set_element<OUT_BITS>(z, p, element<A_BITS, A_SIGNED>(x, p) + element<B_BITS, B_SIGNED>(y, p));
    }
    out.write(z);
  }
  record_cycles(unit, WORDS);
}

}  // namespace sqhls
