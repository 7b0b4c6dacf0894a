// The FPGA cost of a bit-width choice before any model exists: each layer of the layer
// table as its dataflow unit (MVAU, VVAU for depthwise; thresholds and sliding window
// included) at b-bit weights, folded alone for the target frame rate, priced in LUTs by
// the cost model. `allocate --lut-budget` minimizes the predicted loss under the sum.
// Accumulator widths use FINN's bound W + A + ceil(log2(MW)) (no weights yet); inputs
// are the activation bits (8-bit pixels for the first conv).
#pragma once

#include <vector>

#include "export/hls/cost_model.h"
#include "models/layer_table.h"
#include "sensitivity/allocate.h"

namespace sq {

Unit layer_unit(const LayerInfo& l, int weight_bits, int act_bits);

BudgetCosts lut_costs(const LayerTable& table, const std::vector<int>& candidates, int act_bits, double target_fps,
                      double clock_mhz, const Board& board);

}  // namespace sq
