#include "export/hls/cost_model.h"

#include <cmath>

#include "util/error.h"

namespace sq {

namespace {

int64_t ceil_div(int64_t a, int64_t b) { return (a + b - 1) / b; }

// Weights deeper than this go to block RAM when block_ram is chosen; FINN keeps smaller
// memories in LUTs in any case.
constexpr int64_t kLutramDepth = 128;

// The memory of `width` x `depth` bits: BRAM18s, or LUTs when in LUTRAM.
Resources memory(int64_t width, int64_t depth, bool block_ram) {
  Resources r;
  if (width == 0 || depth == 0) return r;
  if (block_ram && depth > kLutramDepth)
    r.bram18 = static_cast<double>(bram18_for(width, depth));
  else
    r.lut = static_cast<double>(width * ceil_div(depth, 64));
  return r;
}

}  // namespace

Board board_by_name(const std::string& name) {
  if (name == "zcu104") return {"zcu104", {230400, 624, 1728}};
  if (name == "ultra96") return {"ultra96", {70560, 432, 360}};
  SQ_FAIL("--board '" << name << "' is not a known board; allowed: zcu104 (230,400 LUT, 624 BRAM18, 1,728 DSP), "
                         "ultra96 (70,560 LUT, 432 BRAM18, 360 DSP)");
}

int64_t bram18_for(int64_t width, int64_t depth) {
  if (width == 1) return ceil_div(depth, 16384);
  if (width == 2) return ceil_div(depth, 8192);
  if (width <= 4) return ceil_div(depth, 4096) * ceil_div(width, 4);
  if (width <= 9) return ceil_div(depth, 2048) * ceil_div(width, 9);
  if (width <= 18 || depth > 512) return ceil_div(depth, 1024) * ceil_div(width, 18);
  return ceil_div(depth, 512) * ceil_div(width, 36);
}

int64_t weight_mem_depth(const Unit& u, const Folding& f) {
  if (u.kind == UnitKind::MVAU) return u.mw() * u.mh() / (f.pe * f.simd);
  if (u.kind == UnitKind::VVAU) return u.channels * u.kernel * u.kernel / (f.pe * f.simd);
  return 0;
}

int64_t threshold_mem_depth(const Unit& u, const Folding& f) {
  if (!u.has_thresholds()) return 0;
  return (u.kind == UnitKind::MVAU ? u.mh() : u.channels) / f.pe;
}

Resources unit_resources(const Unit& u, const Folding& f) {
  const double P = static_cast<double>(f.pe), Q = static_cast<double>(f.simd);
  const double W = u.weight_bits, A = u.input_bits, B = u.output_bits, acc = u.acc_bits;
  Resources r;
  // Thresholds and comparators (FINN's thr_luts + comp_luts per PE).
  const double levels = std::pow(2.0, B) - 1;
  const double thr = u.has_thresholds() ? levels * acc * std::ceil(threshold_mem_depth(u, f) / 64.0) : 0;
  const double comp = u.has_thresholds() ? levels * acc : 0;
  switch (u.kind) {
    case UnitKind::MVAU:
    case UnitKind::VVAU: {
      const double mult = f.dsp ? 0 : Q * (2 * std::ceil((W + A) / 6) - 1) * (W + A);
      const double addertree = (W + A) * (2 * Q - 1);
      r.lut = 300 + 1.1 * P * (mult + addertree + acc + thr + comp);
      const Resources wmem = memory(f.pe * f.simd * u.weight_bits, weight_mem_depth(u, f), f.block_ram);
      r.lut += wmem.lut;  // FINN's c2 for LUTRAM weights
      r.bram18 = wmem.bram18;
      if (f.dsp) r.dsp = (u.kind == UnitKind::MVAU ? P * Q : P) * std::ceil((W + A) / 48);
      if (u.sliding_window()) {
        // The sliding-window generator's line buffer: k rows of the input, SIMD wide.
        const int64_t simd = u.kind == UnitKind::MVAU ? f.simd : f.pe;
        const Resources line = memory(simd * u.input_bits, u.kernel * u.ifm_w * u.channels / simd, true);
        r.lut += 300 + line.lut;
        r.bram18 += line.bram18;
      }
      break;
    }
    case UnitKind::Thresholding:
      r.lut = 300 + 1.1 * P * (thr + comp);
      break;
    case UnitKind::AddStreams:
      r.lut = 50 + 1.1 * P * B;
      break;
    case UnitKind::DuplicateStreams:
      r.lut = 50 + 1.1 * P * A;
      break;
  }
  return r;
}

}  // namespace sq
