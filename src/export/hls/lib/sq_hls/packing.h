// Packing of stream words and weight memories, as finn-hlslib packs them: element i
// of a word sits at bits [i B, (i + 1) B), least significant first, signed elements
// in two's complement. A weight memory word (params/<unit>.h) is SIMD weights packed
// the same way into one ap_uint<SIMD B>; bipolar weights take one bit each, 1 for +1.
#pragma once

#include <ap_int.h>

#include <cstdint>
#include <type_traits>

namespace sqhls {

// Element i (B bits) of a word, sign-extended when SIGNED.
template <int B, bool SIGNED, int W>
inline int64_t element(const ap_uint<W>& word, unsigned i) {
  const uint64_t raw = word((i + 1) * B - 1, i * B);
  if (SIGNED && B < 64 && ((raw >> (B - 1)) & 1)) return static_cast<int64_t>(raw | (~uint64_t(0) << B));
  return static_cast<int64_t>(raw);
}

template <int B, int W>
inline void set_element(ap_uint<W>& word, unsigned i, int64_t v) {
  word((i + 1) * B - 1, i * B) = static_cast<uint64_t>(v);
}

// Weight i of a packed weight word: B-bit two's complement, or BIPOLAR (B = 1: 1 for
// +1, 0 for -1, FINN's convention).
template <int B, bool BIPOLAR, int W>
inline int64_t weight_element(const ap_uint<W>& word, unsigned i) {
  if (BIPOLAR) return element<1, false>(word, i) ? 1 : -1;
  return element<B, true>(word, i);
}

// One product of a dot product at its exact width: a W_BITS weight times an input
// element, signed inputs of IN_BITS or unsigned ones (one bit more as signed). The
// folding's resType decides the multiplier: DSP slices or fabric (BIND_OP on the
// product); the tag picks the overload, so each function holds one fixed pragma.
template <int W_BITS, int IN_BITS, bool IN_SIGNED>
using product_t = ap_int<W_BITS + IN_BITS + (IN_SIGNED ? 0 : 1)>;

template <int W_BITS, int IN_BITS, bool IN_SIGNED>
inline product_t<W_BITS, IN_BITS, IN_SIGNED> multiply(int64_t w, int64_t x, std::true_type /*dsp*/) {
  const product_t<W_BITS, IN_BITS, IN_SIGNED> p = ap_int<W_BITS + 1>(w) * ap_int<IN_BITS + 1>(x);
#pragma HLS BIND_OP variable=p op=mul impl=dsp
  return p;
}

template <int W_BITS, int IN_BITS, bool IN_SIGNED>
inline product_t<W_BITS, IN_BITS, IN_SIGNED> multiply(int64_t w, int64_t x, std::false_type /*fabric*/) {
  const product_t<W_BITS, IN_BITS, IN_SIGNED> p = ap_int<W_BITS + 1>(w) * ap_int<IN_BITS + 1>(x);
#pragma HLS BIND_OP variable=p op=mul impl=fabric
  return p;
}

// Copies N bits of src from bit s_lo to dst from bit d_lo in slices of at most 64
// bits; N is a constant, so the slices are fixed when the loop is unrolled.
template <unsigned N, int WD, int WS>
inline void copy_bits(ap_uint<WD>& dst, unsigned d_lo, const ap_uint<WS>& src, unsigned s_lo) {
  for (unsigned done = 0; done < N; done += 64) {
#pragma HLS UNROLL
    const unsigned step = N - done < 64 ? N - done : 64;
    dst(d_lo + done + step - 1, d_lo + done) = src(s_lo + done + step - 1, s_lo + done);
  }
}

}  // namespace sqhls
