// The FPGA cost of a bit-width choice before any model exists: each layer of the layer
// table as its dataflow unit (MVAU, VVAU for depthwise; thresholds and sliding window
// included) at (weight, act) bits, folded alone for the target frame rate, priced in LUTs
// and BRAM18 by the cost model (sensitivity/fpga_budget.h turns these prices into the
// allocation's budget). Width converters and FIFOs between units are not in it: they are
// the board's headroom.
// Accumulator widths use FINN's bound W + A + ceil(log2(MW)) (no weights yet); inputs
// are the activation bits (8-bit pixels for the first conv).
#pragma once

#include <vector>

#include "export/dataflow/cost_model.h"
#include "models/layer_table.h"

namespace sq {

Unit layer_unit(const LayerInfo& l, int weight_bits, int act_bits);

// The layer's unit at (weight, act) bits folded alone for the frame rate on the board.
Resources layer_unit_resources(const LayerInfo& l, int weight_bits, int act_bits, double target_fps, double clock_mhz,
                               const Board& board);

}  // namespace sq
