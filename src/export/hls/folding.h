// Folding: for a target frame rate at a clock, each unit's PE / SIMD (and resType,
// ram_style) that meets the cycle budget clock / fps with the least estimated
// resources, under FINN's rules:
//   MVAU:  MH % PE == 0, MW % SIMD == 0 (and C % SIMD == 0 behind a sliding window),
//          cycles = (MH/PE)(MW/SIMD) OFM_H OFM_W;
//   VVAU:  C % PE == 0, k^2 % SIMD == 0, cycles = (C k^2)/(PE SIMD) OFM_H OFM_W, and
//          its sliding-window generator's SIMD equals the VVAU's PE;
//   sliding window: OFM_H max(OFM_W k^2 C, stride IFM_W C)/SIMD + IFM_W k C/SIMD;
//   Thresholding, AddStreams, DuplicateStreams: C % PE == 0, cycles = (C/PE) H W.
// "Least resources" is the sum of LUT, BRAM18 and DSP as fractions of the board. A unit
// that cannot meet the budget gets its fastest folding and the plan says the target is
// not met, with the frame rate the slowest unit allows.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "export/hls/cost_model.h"
#include "export/hls/units.h"

namespace sq {

// Cycles per frame of a unit (its sliding window included).
int64_t unit_cycles(const Unit& u, const Folding& f);
// Every legal folding of a unit (PE, SIMD, resType, ram_style).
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
  Resources total;
};

FoldingPlan solve_folding(const std::vector<Unit>& units, double target_fps, double clock_mhz, const Board& board);

// FINN's folding-config JSON: {"Defaults": {...}, "<node>": {"PE", "SIMD", "ram_style",
// "resType"}, ...}; sliding-window generators as "<conv>.swg" with their SIMD.
nlohmann::json folding_config_json(const FoldingPlan& p);
// A Markdown table: unit, kind, PE, SIMD, cycles, LUT, BRAM18, DSP; then the totals
// against the board and the bottleneck.
std::string folding_report(const FoldingPlan& p);

}  // namespace sq
