// Packing of stream words and weight memories, as finn-hlslib packs them: element i
// of a word sits at bits [i B, (i + 1) B), least significant first, signed elements
// in two's complement. Weight and threshold memories are plain arrays in the
// generated params/*.h headers: a weight word is LIMBS 64-bit limbs, low limb first.
#pragma once

#include <ap_int.h>

#include <cstdint>

namespace sqhls {

constexpr int limbs_for(int bits) { return (bits + 63) / 64; }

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

// Weight element i of a packed weight word; BIPOLAR words hold one bit per weight,
// 1 for +1 and 0 for -1 (FINN's convention).
template <int B, bool BIPOLAR>
inline int64_t weight_element(const uint64_t* limbs, unsigned i) {
  if (BIPOLAR) return ((limbs[i / 64] >> (i % 64)) & 1) ? 1 : -1;
  const unsigned lo = i * B, hi = lo + B - 1;
  uint64_t raw = limbs[lo / 64] >> (lo % 64);
  if (hi / 64 != lo / 64) raw |= limbs[hi / 64] << (64 - lo % 64);
  raw &= B >= 64 ? ~uint64_t(0) : (uint64_t(1) << B) - 1;
  if (B < 64 && ((raw >> (B - 1)) & 1)) return static_cast<int64_t>(raw | (~uint64_t(0) << B));
  return static_cast<int64_t>(raw);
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
