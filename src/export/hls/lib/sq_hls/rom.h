// The C simulation's copy of a unit's ROMs (params/<unit>.h): loaded once from
// constant-initialized integer arrays into the exact-width types the synthesized ROMs
// have, every value checked to fit (a threshold too wide for its ap_int would otherwise
// wrap in csim and not show). Synthesis never sees this: it takes the read-only ROMs.
#pragma once

#include <ap_int.h>

#include <cassert>
#include <cstdint>

namespace sqhls {

// Weight words from 64-bit limbs, low limb first; bits above W must be 0.
template <int W, unsigned PE, unsigned TILES, unsigned LIMBS>
bool load_rom(ap_uint<W> (&rom)[PE][TILES], const uint64_t (&limbs)[PE][TILES][LIMBS]) {
  static_assert(LIMBS == (W + 63) / 64, "ROM: limbs do not match the word width");
  for (unsigned p = 0; p < PE; ++p)
    for (unsigned t = 0; t < TILES; ++t)
      for (unsigned l = 0; l < LIMBS; ++l) {
        const int lo = 64 * l, n = W - lo < 64 ? W - lo : 64;
        assert((n == 64 || (limbs[p][t][l] >> n) == 0) && "ROM: a weight word wider than its type");
        rom[p][t].range(lo + n - 1, lo) = limbs[p][t][l];
      }
  return true;
}

// Signed values (thresholds); each must fit B bits.
template <int B, unsigned D0, unsigned D1, unsigned D2>
bool load_rom(ap_int<B> (&rom)[D0][D1][D2], const int64_t (&values)[D0][D1][D2]) {
  for (unsigned i = 0; i < D0; ++i)
    for (unsigned j = 0; j < D1; ++j)
      for (unsigned k = 0; k < D2; ++k) {
        rom[i][j][k] = values[i][j][k];
        assert(int64_t(rom[i][j][k]) == values[i][j][k] && "ROM: a threshold wider than its type");
      }
  return true;
}

}  // namespace sqhls
