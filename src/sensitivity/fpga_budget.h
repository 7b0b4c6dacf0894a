// The FPGA price of bit-width maps, in the allocation's budget form: each layer's unit
// (export/dataflow/layer_cost.h) at its (weight, act) bits folded alone for a frame rate
// on a board, in LUT and BRAM18. One place for allocate --fpga-budget / --budget-of
// --fpga, the study's equal-resource allocation, compare-maps' table and codesign.
#pragma once

#include <vector>

#include "export/dataflow/cost_model.h"
#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "sensitivity/allocate.h"

namespace sq {

struct FpgaTarget {
  double fps = 250, clock_mhz = 187.5;
  Board board;
};

// Resources "LUT" and "BRAM18" for every (weight, act) pair of the candidates and of
// every bit width the `maps` use (so that each of them can be priced too).
BudgetCosts fpga_costs(const LayerTable& table, const std::vector<int>& weight_candidates,
                       const std::vector<int>& act_candidates, const FpgaTarget& target,
                       const std::vector<BitWidthConfig>& maps = {});

// The LUT and BRAM18 of a map's units: {LUT, BRAM18}.
std::vector<double> map_fpga_cost(const BudgetCosts& fpga, const BitWidthConfig& map);

}  // namespace sq
