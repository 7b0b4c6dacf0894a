// Folding: for a target frame rate at a clock, each unit's PE / SIMD (and resType,
// ram_style) that meets the cycle budget clock / fps with the least estimated
// resources, under FINN's rules:
//   MVAU:  MH % PE == 0, MW % SIMD == 0 (and C % SIMD == 0 behind a sliding window),
//          cycles = (MH/PE)(MW/SIMD) OFM_H OFM_W;
//   VVAU:  C % PE == 0, SIMD 1 (see legal_foldings), cycles = C k^2 / PE OFM_H OFM_W, and
//          its sliding-window generator's SIMD equals the VVAU's PE;
//   sliding window: OFM_H max(OFM_W k^2 C, stride IFM_W C)/SIMD + IFM_W k C/SIMD;
//   Thresholding, AddStreams, DuplicateStreams: C % PE == 0, cycles = (C/PE) H W.
// The folding is chosen against the board, for the whole design at once: among every
// unit's foldings that meet the budget (PE, SIMD, resType, weights in LUTRAM or block
// RAM), the combination whose totals (units, the width converters between them and the
// FIFOs the simulation sizes) have the smallest largest utilization of LUT, BRAM18, URAM
// and DSP. It is found by weighting each resource by how full it is and re-choosing each
// unit's cheapest weighted folding (multiplicative weights), keeping the best design
// seen. A design above `max_utilization` of any resource does not fit; a unit that
// cannot meet the budget gets its fastest folding. In either case the plan reports the
// highest frame rate at which the design fits and meets its budget (bisection), and why.
// Padding costs nothing: the sliding window pads in place.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "export/dataflow/cost_model.h"
#include "export/dataflow/units.h"

namespace sq {

// Cycles per frame of a unit (its sliding window included).
int64_t unit_cycles(const Unit& u, const Folding& f);
// Every legal folding of a unit (PE, SIMD, resType, ram_style, ram_style_thresholds);
// LUT memories no deeper than kMaxDistributedDepth.
std::vector<Folding> legal_foldings(const Unit& u);
// Least cost under the board's capacities.
double resource_cost(const Resources& r, const Board& b);

struct FoldedUnit {
  Unit unit;
  Folding folding;
  int64_t cycles = 0;
  Resources resources;
  bool meets_budget = true;
};

struct FoldingPlan {
  double target_fps = 250, clock_mhz = 187.5;
  Board board;
  int64_t budget_cycles = 0;       // clock / target fps
  std::vector<FoldedUnit> units;
  int64_t cycles_per_frame = 0;    // the slowest unit's cycles
  std::string bottleneck;          // its name
  double fps = 0;                  // clock / cycles_per_frame
  bool meets_target = true;
  double max_utilization = 0.85;  // the limit, per resource
  Resources units_total, converters, fifos;  // total = their sum
  Resources total;
  int converter_count = 0, fifo_count = 0;
  double utilization = 0;      // the largest fraction of the board any resource takes
  std::string binding;         // that resource: "LUT", "BRAM18", "URAM" or "DSP"
  bool fits = true;            // utilization <= max_utilization
  double max_fitting_fps = 0;  // the highest frame rate that fits and meets its budget
};

FoldingPlan solve_folding(const std::vector<Unit>& units, double target_fps, double clock_mhz, const Board& board,
                          double max_utilization = 0.85);

// The folding by spacequant unit, in FINN's attribute names (hls/folding.json):
// {"Defaults": {}, "<layer>": {"PE", "SIMD", "ram_style", "resType"}, ...}; sliding-
// window generators as "<conv>.swg" with their SIMD. FINN's own node names are in
// finn/folding_config.h's config.
nlohmann::json folding_config_json(const FoldingPlan& p);
// A Markdown table: unit, kind, PE, SIMD, cycles, LUT, BRAM18, DSP; then the totals
// against the board and the bottleneck.
std::string folding_report(const FoldingPlan& p);
// Its last lines: the target and bottleneck, the totals against the board, and what
// binds when the design does not fit.
std::string folding_totals_text(const FoldingPlan& p);
// The same numbers as JSON (export.json's "folding"): target_fps, clock_mhz, board,
// cycles_per_frame, fps, bottleneck, meets_target, total / units / converters / fifos
// {lut, bram18, uram, dsp}, utilization, binding, fits, max_utilization,
// max_fitting_fps, and "text" (folding_totals_text).
nlohmann::json folding_summary_json(const FoldingPlan& p);

}  // namespace sq
