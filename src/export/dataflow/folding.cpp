#include "export/dataflow/folding.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <set>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <sstream>

#include "export/dataflow/fifo_sim.h"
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
      // SIMD 1: the depthwise sliding window writes one kernel position of PE channels a
      // clock, so a VVAU reading SIMD > 1 positions a clock could not run at II=1 (FINN
      // needs its parallel-window generator for that, which is not generated here).
      for (int64_t pe : divisors(u.channels)) pe_simd.emplace_back(pe, 1);
      break;
    default:
      for (int64_t pe : divisors(u.channels)) pe_simd.emplace_back(pe, 1);
  }
  const bool weights = u.kind == UnitKind::MVAU || u.kind == UnitKind::VVAU;
  // Thresholds in block RAM are one word of all levels: kept within ap_int.h's default
  // 1,024 bits (a threshold may need two bits more than the accumulator).
  const bool packable_thresholds =
      u.has_thresholds() && ((int64_t(1) << u.output_bits) - 1) * (u.acc_bits + 2) <= 1024;
  std::vector<Folding> out;
  for (const auto& [pe, simd] : pe_simd)
    for (int dsp = 0; dsp <= (weights && dsp_multiplies(u) ? 1 : 0); ++dsp)
      for (int bram = 0; bram <= (weights ? 1 : 0); ++bram)
        for (int thr = 0; thr <= (packable_thresholds ? 1 : 0); ++thr) {
          const Folding f{pe, simd, dsp == 1, bram == 1, thr == 1};
          const bool too_deep = (weights && !f.block_ram && weight_mem_depth(u, f) > kMaxDistributedDepth) ||
                                (packable_thresholds && !f.thresholds_block_ram &&
                                 threshold_mem_depth(u, f) > kMaxDistributedDepth);
          if (!too_deep) out.push_back(f);
        }
  return out;
}

double resource_cost(const Resources& r, const Board& b) {
  return r.lut / b.capacity.lut + r.bram18 / b.capacity.bram18 + r.dsp / b.capacity.dsp;
}

namespace {

// Fractions of the board: LUT, BRAM18, URAM, DSP (a resource the board lacks counts 0
// unless used).
constexpr int kResources = 4;
const char* const kResourceNames[kResources] = {"LUT", "BRAM18", "URAM", "DSP"};
std::array<double, kResources> fractions(const Resources& r, const Board& b) {
  const double used[kResources] = {r.lut, r.bram18, r.uram, r.dsp};
  const double cap[kResources] = {b.capacity.lut, b.capacity.bram18, b.capacity.uram, b.capacity.dsp};
  std::array<double, kResources> f{};
  for (int i = 0; i < kResources; ++i) f[i] = cap[i] > 0 ? used[i] / cap[i] : (used[i] > 0 ? INFINITY : 0);
  return f;
}

struct Candidate {
  Folding folding;
  int64_t cycles = 0;
  Resources resources;
  std::array<double, kResources> share{};  // of the board
};

// The foldings a unit may take at a budget: those that meet it, without the ones another
// candidate beats on every resource; else its fastest (the cheapest of those).
std::vector<Candidate> candidates(const Unit& u, int64_t budget, const Board& board) {
  std::vector<Candidate> all;
  for (const Folding& f : legal_foldings(u)) {
    Candidate c{f, unit_cycles(u, f), unit_resources(u, f), {}};
    c.share = fractions(c.resources, board);
    all.push_back(c);
  }
  SQ_CHECK(!all.empty(), "folding: unit '" << u.name << "' has no legal folding");
  std::vector<Candidate> meeting;
  for (const Candidate& c : all)
    if (c.cycles <= budget) meeting.push_back(c);
  if (meeting.empty()) {
    const Candidate* best = &all[0];
    for (const Candidate& c : all)
      if (c.cycles < best->cycles || (c.cycles == best->cycles && resource_cost(c.resources, board) <
                                                                    resource_cost(best->resources, board)))
        best = &c;
    return {*best};
  }
  std::vector<Candidate> front;
  for (const Candidate& c : meeting) {
    bool dominated = false;
    for (const Candidate& o : meeting) {
      bool no_worse = true, better = false;
      for (int i = 0; i < kResources; ++i) {
        no_worse = no_worse && o.share[i] <= c.share[i];
        better = better || o.share[i] < c.share[i];
      }
      if (no_worse && (better || (&o < &c && o.share == c.share))) {
        dominated = true;
        break;
      }
    }
    if (!dominated) front.push_back(c);
  }
  return front;
}

// The width converters between the chosen foldings: where a producer's PE differs from
// its reader's input elements (codegen inserts one there).
void add_converters(FoldingPlan& p) {
  std::map<std::string, const FoldedUnit*> by_name;
  for (const FoldedUnit& fu : p.units) by_name[fu.unit.name] = &fu;
  p.converters = {};
  p.converter_count = 0;
  for (const FoldedUnit& fu : p.units) {
    const int64_t reads = input_elements(fu.unit, fu.folding);
    for (const std::string& in : fu.unit.inputs) {
      if (in != "input" && !by_name.count(in)) continue;  // a unit costed on its own
      const int64_t writes = in == "input" ? fu.unit.channels : by_name.at(in)->folding.pe;
      const int bits = in == "input" ? fu.unit.input_bits : by_name.at(in)->unit.output_bits;
      if (writes == reads) continue;
      p.converters += converter_cost(writes * bits, reads * bits, converter_buffer_words(fu.unit, fu.folding));
      ++p.converter_count;
    }
  }
}

void summarize(FoldingPlan& p) {
  p.units_total = {};
  p.cycles_per_frame = 0;
  p.meets_target = true;
  for (const FoldedUnit& fu : p.units) {
    p.units_total += fu.resources;
    if (fu.cycles > p.cycles_per_frame) {
      p.cycles_per_frame = fu.cycles;
      p.bottleneck = fu.unit.name;
    }
    p.meets_target = p.meets_target && fu.meets_budget;
  }
  add_converters(p);
  p.total = p.units_total;
  p.total += p.converters;
  p.total += p.fifos;
  const auto f = fractions(p.total, p.board);
  p.utilization = 0;
  for (int i = 0; i < kResources; ++i)
    if (f[i] >= p.utilization) {
      p.utilization = f[i];
      p.binding = kResourceNames[i];
    }
  p.fits = p.utilization <= p.max_utilization;
  p.fps = p.cycles_per_frame ? p.clock_mhz * 1e6 / static_cast<double>(p.cycles_per_frame) : 0;
}

// The folding at one frame rate, without the fallback search.
FoldingPlan fold_at(const std::vector<Unit>& units, double target_fps, double clock_mhz, const Board& board,
                    double max_utilization) {
  FoldingPlan p;
  p.target_fps = target_fps;
  p.clock_mhz = clock_mhz;
  p.board = board;
  p.max_utilization = max_utilization;
  p.budget_cycles = static_cast<int64_t>(std::floor(clock_mhz * 1e6 / target_fps));
  std::vector<std::vector<Candidate>> options;
  for (const Unit& u : units) options.push_back(candidates(u, p.budget_cycles, board));
  auto with = [&](const std::array<double, kResources>& weight, const Resources& fifos) {
    FoldingPlan q = p;
    q.fifos = fifos;
    for (size_t k = 0; k < units.size(); ++k) {
      const Candidate* best = nullptr;
      double best_cost = INFINITY;
      for (const Candidate& c : options[k]) {
        double cost = 0;
        for (int i = 0; i < kResources; ++i) cost += weight[i] * c.share[i];
        if (cost < best_cost) best_cost = cost, best = &c;
      }
      q.units.push_back({units[k], best->folding, best->cycles, best->resources, best->cycles <= p.budget_cycles});
    }
    summarize(q);
    return q;
  };
  // Moves single units to another of their foldings while that lowers the largest share.
  auto improve = [&](FoldingPlan& q) {
    for (int pass = 0; pass < 20; ++pass) {
      bool moved = false;
      for (size_t k = 0; k < units.size(); ++k) {
        const Resources base = [&] {
          Resources r = q.total;
          r.lut -= q.units[k].resources.lut, r.bram18 -= q.units[k].resources.bram18;
          r.uram -= q.units[k].resources.uram, r.dsp -= q.units[k].resources.dsp;
          return r;
        }();
        const Candidate* best = nullptr;
        double best_top = q.utilization - 1e-12;
        for (const Candidate& c : options[k]) {
          Resources r = base;
          r += c.resources;
          const auto f = fractions(r, board);
          const double top = *std::max_element(f.begin(), f.end());
          if (top < best_top) best_top = top, best = &c;
        }
        if (!best) continue;
        q.units[k] = {units[k], best->folding, best->cycles, best->resources, best->cycles <= p.budget_cycles};
        summarize(q);
        moved = true;
      }
      if (!moved) break;
    }
  };
  // A pipeline (not units costed one by one) has FIFOs between its units.
  std::set<std::string> names;
  bool pipeline = true;
  for (const Unit& u : units) {
    pipeline = pipeline && !u.inputs.empty();
    for (const std::string& in : u.inputs) pipeline = pipeline && (in == "input" || names.count(in));
    names.insert(u.name);
  }
  // Two rounds: the second prices the FIFOs the first design needed.
  Resources fifos;
  FoldingPlan best;
  for (int round = 0; round < 2; ++round) {
    // Each unit's cheapest folding under weights over a grid of the LUT / BRAM18 / DSP
    // simplex (URAM holds no ROMs), the best of those, then single-unit moves.
    bool have = false;
    constexpr int kSteps = 20;
    for (int a = 0; a <= kSteps; ++a)
      for (int b = 0; a + b <= kSteps; ++b) {
        const std::array<double, kResources> weight{double(a) / kSteps, double(b) / kSteps, 0,
                                                    double(kSteps - a - b) / kSteps + 1e-3};
        FoldingPlan q = with(weight, fifos);
        if (!have || q.utilization < best.utilization) best = std::move(q), have = true;
      }
    improve(best);
    if (!pipeline) break;
    const FifoSimulation sim = simulate_fifos(best);
    fifos = {};
    for (const FifoDepth& d : sim.fifos) fifos += fifo_cost(d.width_bits, d.depth_words);
    best.fifos = fifos;
    best.fifo_count = static_cast<int>(sim.fifos.size());
    summarize(best);
  }
  return best;
}

}  // namespace

FoldingPlan solve_folding(const std::vector<Unit>& units, double target_fps, double clock_mhz, const Board& board,
                          double max_utilization) {
  SQ_CHECK(target_fps > 0 && clock_mhz > 0, "folding: --target-fps " << target_fps << " and --clock-mhz " << clock_mhz
                                                                     << " must be positive");
  SQ_CHECK(max_utilization > 0 && max_utilization <= 1,
           "folding: --max-utilization " << max_utilization << " is not a fraction of the board; allowed: (0, 1]");
  SQ_CHECK(!units.empty(), "folding: no units");
  FoldingPlan p = fold_at(units, target_fps, clock_mhz, board, max_utilization);
  if (p.fits && p.meets_target) {
    p.max_fitting_fps = target_fps;
    return p;
  }
  // The highest frame rate that fits and meets its budget: bisection on the rate.
  double lo = 0, hi = target_fps;
  for (int it = 0; it < 24 && hi - lo > 1e-3 * target_fps; ++it) {
    const double mid = 0.5 * (lo + hi);
    const FoldingPlan q = fold_at(units, mid, clock_mhz, board, max_utilization);
    (q.fits && q.meets_target ? lo : hi) = mid;
  }
  p.max_fitting_fps = lo;
  return p;
}

nlohmann::json folding_config_json(const FoldingPlan& p) {
  nlohmann::json j;
  j["Defaults"] = nlohmann::json::object();
  for (const FoldedUnit& fu : p.units) {
    const Unit& u = fu.unit;
    nlohmann::json e = {{"PE", fu.folding.pe}};
    if (u.kind == UnitKind::MVAU || u.kind == UnitKind::VVAU) {
      e["SIMD"] = fu.folding.simd;
      e["ram_style"] = fu.folding.block_ram ? "block" : "distributed";
      e["resType"] = fu.folding.dsp ? "dsp" : "lut";
      if (u.kind == UnitKind::MVAU) e["ram_style_thresholds"] = fu.folding.thresholds_block_ram ? "block" : "distributed";
    }
    j[u.name] = e;
    if (u.sliding_window())
      j[u.name + ".swg"] = {{"SIMD", input_elements(u, fu.folding)},
                            {"ram_style", "block"}};
  }
  return j;
}

std::string folding_report(const FoldingPlan& p) {
  std::ostringstream out;
  char line[640];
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
  // The totals by unit type, then the converters and FIFOs between the units.
  std::map<std::string, std::pair<int, Resources>> by_kind;
  for (const FoldedUnit& fu : p.units) {
    auto& k = by_kind[unit_kind_name(fu.unit.kind)];
    ++k.first;
    k.second += fu.resources;
  }
  by_kind["StreamingDataWidthConverter"] = {p.converter_count, p.converters};
  by_kind["StreamingFIFO"] = {p.fifo_count, p.fifos};
  out << "\n| unit type | count | LUT | BRAM18 | URAM | DSP |\n|---|---|---|---|---|---|\n";
  for (const auto& [kind, k] : by_kind) {
    std::snprintf(line, sizeof line, "| %s | %d | %.0f | %.0f | %.0f | %.0f |\n", kind.c_str(), k.first, k.second.lut,
                  k.second.bram18, k.second.uram, k.second.dsp);
    out << line;
  }
  std::snprintf(line, sizeof line, "| total | | %.0f | %.0f | %.0f | %.0f |\n", p.total.lut, p.total.bram18,
                p.total.uram, p.total.dsp);
  out << line;
  out << "\n" << folding_totals_text(p);
  return out.str();
}


std::string folding_totals_text(const FoldingPlan& p) {
  const Resources& c = p.board.capacity;
  std::ostringstream out;
  char line[1024];
  std::snprintf(line, sizeof line,
                "target %.1f FPS at %.1f MHz: budget %lld cycles/frame; bottleneck %s, %lld cycles/frame = %.1f FPS "
                "(%s)\nestimated on %s: LUT %.0f (%.1f%%), BRAM18 %.0f (%.1f%%), URAM %.0f (%.1f%%), DSP %.0f (%.1f%%); "
                "largest %s at %.1f%% of the %.0f%% limit: %s\n",
                p.target_fps, p.clock_mhz, static_cast<long long>(p.budget_cycles), p.bottleneck.c_str(),
                static_cast<long long>(p.cycles_per_frame), p.fps, p.meets_target ? "target met" : "TARGET NOT MET",
                p.board.name.c_str(), p.total.lut, 100 * p.total.lut / c.lut, p.total.bram18,
                100 * p.total.bram18 / c.bram18, p.total.uram, c.uram > 0 ? 100 * p.total.uram / c.uram : 0.0,
                p.total.dsp, 100 * p.total.dsp / c.dsp, p.binding.c_str(), 100 * p.utilization,
                100 * p.max_utilization, p.fits ? "fits" : "DOES NOT FIT");
  out << line;
  if ((!p.fits || !p.meets_target) && p.max_fitting_fps > 0) {
    std::snprintf(line, sizeof line, "highest frame rate that fits within %.0f%% and meets its budget: %.1f FPS (%s)\n",
                  100 * p.max_utilization, p.max_fitting_fps,
                  !p.meets_target ? ("unit " + p.bottleneck + " cannot fold faster").c_str()
                                  : (p.binding + " is over the limit at the target").c_str());
    out << line;
  } else if (!p.fits || !p.meets_target) {
    std::snprintf(line, sizeof line, "no frame rate fits within %.0f%%: even the slowest folding takes more %s\n",
                  100 * p.max_utilization, p.binding.c_str());
    out << line;
  }
  return out.str();
}

nlohmann::json folding_summary_json(const FoldingPlan& p) {
  const auto resources = [](const Resources& r) {
    return nlohmann::json{{"lut", r.lut}, {"bram18", r.bram18}, {"uram", r.uram}, {"dsp", r.dsp}};
  };
  return {{"target_fps", p.target_fps},     {"clock_mhz", p.clock_mhz},
          {"board", p.board.name},          {"cycles_per_frame", p.cycles_per_frame},
          {"fps", p.fps},                   {"bottleneck", p.bottleneck},
          {"meets_target", p.meets_target}, {"total", resources(p.total)},
          {"units", resources(p.units_total)}, {"converters", resources(p.converters)},
          {"fifos", resources(p.fifos)},    {"utilization", p.utilization},
          {"binding", p.binding},           {"fits", p.fits},
          {"max_utilization", p.max_utilization}, {"max_fitting_fps", p.max_fitting_fps},
          {"text", folding_totals_text(p)}};
}

}  // namespace sq
