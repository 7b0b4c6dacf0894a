#include "export/hls/folding.h"

#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <sstream>

#include "util/error.h"

namespace sq {

namespace {

std::vector<int64_t> divisors(int64_t n) {
  std::vector<int64_t> d;
  for (int64_t i = 1; i <= n; ++i)
    if (n % i == 0) d.push_back(i);
  return d;
}

int64_t sliding_window_cycles(const Unit& u, int64_t simd) {
  const int64_t c = u.channels, k = u.kernel;
  const int64_t write = u.ofm_w * k * k * c / simd, read = u.stride * u.ifm_w * c / simd;
  return u.ofm_h * std::max(write, read) + u.ifm_w * k * c / simd;
}

}  // namespace

int64_t unit_cycles(const Unit& u, const Folding& f) {
  const int64_t pixels_out = u.ofm_h * u.ofm_w;
  switch (u.kind) {
    case UnitKind::MVAU: {
      const int64_t mvau = (u.mh() / f.pe) * (u.mw() / f.simd) * pixels_out;
      return u.sliding_window() ? std::max(mvau, sliding_window_cycles(u, f.simd)) : mvau;
    }
    case UnitKind::VVAU: {
      const int64_t vvau = u.channels * u.kernel * u.kernel / (f.pe * f.simd) * pixels_out;
      return u.sliding_window() ? std::max(vvau, sliding_window_cycles(u, f.pe)) : vvau;
    }
    default:
      return u.channels / f.pe * u.ifm_h * u.ifm_w;
  }
}

std::vector<Folding> legal_foldings(const Unit& u) {
  std::vector<std::pair<int64_t, int64_t>> pe_simd;
  switch (u.kind) {
    case UnitKind::MVAU:
      for (int64_t pe : divisors(u.mh()))
        for (int64_t simd : divisors(u.mw()))
          if (!u.sliding_window() || u.channels % simd == 0) pe_simd.emplace_back(pe, simd);
      break;
    case UnitKind::VVAU:
      for (int64_t pe : divisors(u.channels))
        for (int64_t simd : divisors(u.kernel * u.kernel)) pe_simd.emplace_back(pe, simd);
      break;
    default:
      for (int64_t pe : divisors(u.channels)) pe_simd.emplace_back(pe, 1);
  }
  const bool weights = u.kind == UnitKind::MVAU || u.kind == UnitKind::VVAU;
  std::vector<Folding> out;
  for (const auto& [pe, simd] : pe_simd)
    for (int dsp = 0; dsp <= (weights ? 1 : 0); ++dsp)
      for (int bram = 0; bram <= (weights ? 1 : 0); ++bram) out.push_back({pe, simd, dsp == 1, bram == 1});
  return out;
}

double resource_cost(const Resources& r, const Board& b) {
  return r.lut / b.capacity.lut + r.bram18 / b.capacity.bram18 + r.dsp / b.capacity.dsp;
}

FoldingPlan solve_folding(const std::vector<Unit>& units, double target_fps, double clock_mhz, const Board& board) {
  SQ_CHECK(target_fps > 0 && clock_mhz > 0, "folding: --target-fps " << target_fps << " and --clock-mhz " << clock_mhz
                                                                     << " must be positive");
  FoldingPlan p;
  p.target_fps = target_fps;
  p.clock_mhz = clock_mhz;
  p.board = board;
  p.budget_cycles = static_cast<int64_t>(std::floor(clock_mhz * 1e6 / target_fps));
  for (const Unit& u : units) {
    FoldedUnit best;
    best.unit = u;
    bool have = false;
    double best_cost = 0;
    for (const Folding& f : legal_foldings(u)) {
      const int64_t cycles = unit_cycles(u, f);
      const Resources r = unit_resources(u, f);
      const double cost = resource_cost(r, board);
      const bool meets = cycles <= p.budget_cycles;
      // Meeting the budget first; then the cheaper; among misses, the faster.
      bool better = !have;
      if (have) {
        if (meets != best.meets_budget) better = meets;
        else if (meets) better = cost < best_cost;
        else better = cycles < best.cycles || (cycles == best.cycles && cost < best_cost);
      }
      if (better) {
        best.folding = f;
        best.cycles = cycles;
        best.resources = r;
        best.meets_budget = meets;
        best_cost = cost;
        have = true;
      }
    }
    SQ_CHECK(have, "folding: unit '" << u.name << "' has no legal folding");
    p.total += best.resources;
    if (best.cycles > p.cycles_per_frame) {
      p.cycles_per_frame = best.cycles;
      p.bottleneck = u.name;
    }
    p.meets_target = p.meets_target && best.meets_budget;
    p.units.push_back(best);
  }
  p.fps = p.cycles_per_frame ? clock_mhz * 1e6 / static_cast<double>(p.cycles_per_frame) : 0;
  return p;
}

nlohmann::json folding_config_json(const FoldingPlan& p) {
  nlohmann::json j;
  j["Defaults"] = nlohmann::json::object();
  for (const FoldedUnit& fu : p.units) {
    const Unit& u = fu.unit;
    nlohmann::json e = {{"op_type", unit_kind_name(u.kind)}, {"PE", fu.folding.pe}};
    if (u.kind == UnitKind::MVAU || u.kind == UnitKind::VVAU) {
      e["SIMD"] = fu.folding.simd;
      e["ram_style"] = fu.folding.block_ram ? "block" : "distributed";
      e["resType"] = fu.folding.dsp ? "dsp" : "lut";
    }
    j[u.name] = e;
    if (u.sliding_window())
      j[u.name + ".swg"] = {{"op_type", "ConvolutionInputGenerator"},
                            {"SIMD", u.kind == UnitKind::MVAU ? fu.folding.simd : fu.folding.pe},
                            {"ram_style", "block"}};
  }
  return j;
}

std::string folding_report(const FoldingPlan& p) {
  std::ostringstream out;
  char line[320];
  out << "| unit | kind | PE | SIMD | resType | ram_style | cycles | LUT | BRAM18 | DSP |\n"
      << "|---|---|---|---|---|---|---|---|---|---|\n";
  for (const FoldedUnit& fu : p.units) {
    const bool w = fu.unit.kind == UnitKind::MVAU || fu.unit.kind == UnitKind::VVAU;
    std::snprintf(line, sizeof line, "| %s | %s | %lld | %lld | %s | %s | %lld%s | %.0f | %.0f | %.0f |\n",
                  fu.unit.name.c_str(), unit_kind_name(fu.unit.kind), static_cast<long long>(fu.folding.pe),
                  static_cast<long long>(fu.folding.simd), w ? (fu.folding.dsp ? "dsp" : "lut") : "-",
                  w ? (fu.folding.block_ram ? "block" : "distributed") : "-", static_cast<long long>(fu.cycles),
                  fu.meets_budget ? "" : " (over)", fu.resources.lut, fu.resources.bram18, fu.resources.dsp);
    out << line;
  }
  const Resources& c = p.board.capacity;
  std::snprintf(line, sizeof line,
                "\ntarget %.1f FPS at %.1f MHz: budget %lld cycles/frame; bottleneck %s, %lld cycles/frame = %.1f FPS "
                "(%s)\nestimated on %s: LUT %.0f (%.1f%%), BRAM18 %.0f (%.1f%%), DSP %.0f (%.1f%%)\n",
                p.target_fps, p.clock_mhz, static_cast<long long>(p.budget_cycles), p.bottleneck.c_str(),
                static_cast<long long>(p.cycles_per_frame), p.fps, p.meets_target ? "target met" : "TARGET NOT MET",
                p.board.name.c_str(), p.total.lut, 100 * p.total.lut / c.lut, p.total.bram18,
                100 * p.total.bram18 / c.bram18, p.total.dsp, 100 * p.total.dsp / c.dsp);
  out << line;
  return out.str();
}

}  // namespace sq
