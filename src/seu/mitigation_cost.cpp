#include "seu/mitigation_cost.h"

#include <algorithm>
#include <cmath>

#include "seu/design_memories.h"
#include "seu/secded.h"
#include "util/error.h"
#include "util/strings.h"

namespace sq {

const char* mitigation_name(Mitigation m) {
  switch (m) {
    case Mitigation::None: return "none";
    case Mitigation::Ecc: return "ecc";
    case Mitigation::Tmr: return "tmr";
  }
  return "?";
}

Mitigation parse_mitigation(const std::string& name) {
  for (Mitigation m : {Mitigation::None, Mitigation::Ecc, Mitigation::Tmr})
    if (name == mitigation_name(m)) return m;
  SQ_FAIL("mitigation '" << name << "': allowed ecc, tmr (or none)");
}

int64_t secded_decoder_luts(int d) {
  const int c = secded_check_bits(d), n = d + c, r = c - 1;
  const int64_t tree = std::max<int64_t>(1, (n / 2 - 1 + 4) / 5);
  return c * tree + static_cast<int64_t>(d) * ((r + 1 + 4) / 5) + 2;
}

namespace {

int64_t ceil_div(int64_t a, int64_t b) { return (a + b - 1) / b; }

// A word of `bits` under ECC: its codeword bits and the LUTs of its chunks' decoders.
struct EccWordCost {
  int64_t bits = 0, decoder_luts = 0;
};
EccWordCost ecc_word(int64_t bits) {
  EccWordCost w;
  for (int d : ecc_chunks(bits)) {
    w.bits += d + secded_check_bits(d);
    w.decoder_luts += secded_decoder_luts(d);
  }
  return w;
}

Resources ecc_extra(const FoldedUnit& fu) {
  const Unit& u = fu.unit;
  const Folding& f = fu.folding;
  Resources extra;
  if (u.kind == UnitKind::MVAU || u.kind == UnitKind::VVAU) {
    // Weights: PE memories of SIMD x W bits, WMEM deep, read every cycle.
    const int64_t word = f.simd * u.weight_bits, depth = weight_mem_depth(u, f);
    const EccWordCost e = ecc_word(word);
    const int64_t width = f.pe * word, wide = f.pe * e.bits;
    if (f.block_ram) {
      auto table = [&](int64_t w) { return u.kind == UnitKind::VVAU ? bram18_for_vvau(w, depth) : bram18_for(w, depth); };
      extra.bram18 += static_cast<double>(table(wide) - table(width));
    } else {
      extra.lut += static_cast<double>((wide - width) * ceil_div(depth, 64));
    }
    extra.lut += static_cast<double>(f.pe * e.decoder_luts);
  }
  if (u.has_thresholds()) {
    // Thresholds: per PE, TMEM words of (2^B - 1) thresholds, priced at the accumulator width.
    const int64_t word = ((int64_t{1} << u.output_bits) - 1) * u.acc_bits, depth = threshold_mem_depth(u, f);
    const EccWordCost e = ecc_word(word);
    if (f.thresholds_block_ram)
      extra.bram18 += static_cast<double>(f.pe * (bram18_for(e.bits, depth) - bram18_for(word, depth)));
    else
      extra.lut += static_cast<double>(f.pe * (e.bits - word) * ceil_div(depth, 64));
    extra.lut += static_cast<double>(f.pe * e.decoder_luts);
  }
  return extra;
}

}  // namespace

Resources mitigated_resources(const FoldedUnit& fu, Mitigation m) {
  Resources r = unit_resources(fu.unit, fu.folding);
  switch (m) {
    case Mitigation::None:
      break;
    case Mitigation::Ecc:
      r += ecc_extra(fu);
      break;
    case Mitigation::Tmr: {
      const Resources one = r;
      r += one;
      r += one;
      r.lut += static_cast<double>(fu.folding.pe * fu.unit.output_bits);  // a majority LUT per output bit
      break;
    }
  }
  return r;
}

BudgetCheck check_budget(const FoldingPlan& plan, const std::vector<std::string>& units, Mitigation m) {
  BudgetCheck b;
  b.total = plan.total;
  for (const auto& name : units) {
    const auto it = std::find_if(plan.units.begin(), plan.units.end(), [&](const FoldedUnit& fu) { return fu.unit.name == name; });
    if (it == plan.units.end()) {
      std::vector<std::string> all;
      for (const auto& fu : plan.units) all.push_back(fu.unit.name);
      SQ_FAIL("seu: unit '" << name << "' is not in the folded design; its units: " << join_list(all));
    }
    const Resources base = unit_resources(it->unit, it->folding), with = mitigated_resources(*it, m);
    b.total.lut += with.lut - base.lut;
    b.total.bram18 += with.bram18 - base.bram18;
    b.total.dsp += with.dsp - base.dsp;
    b.total.uram += with.uram - base.uram;
  }
  const Resources& cap = plan.board.capacity;
  const std::pair<const char*, double> used[] = {{"LUT", cap.lut > 0 ? b.total.lut / cap.lut : 0},
                                                 {"BRAM18", cap.bram18 > 0 ? b.total.bram18 / cap.bram18 : 0},
                                                 {"URAM", cap.uram > 0 ? b.total.uram / cap.uram : 0},
                                                 {"DSP", cap.dsp > 0 ? b.total.dsp / cap.dsp : 0}};
  for (const auto& [name, frac] : used)
    if (frac > b.utilization || b.binding.empty()) {
      b.utilization = frac;
      b.binding = name;
    }
  b.fits = b.utilization <= plan.max_utilization;
  return b;
}

}  // namespace sq
