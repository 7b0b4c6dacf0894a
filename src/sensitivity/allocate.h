// From a sensitivity sweep to a bit-width config (SPEC section 7).
//   paper:  activations and shared quantizers 4 bits, input 8; the most sensitive layer
//           gets 6-bit weights, the next two 4, every other layer 3 (on the paper's
//           sweep, where layers 1, 0, 2 lead, this is exactly the `paper` preset).
//   budget: per-layer weight bits from a candidate set minimizing the predicted ESA
//           loss under a weight-memory budget, solved exactly (Pareto dynamic program).
// Predicted loss of layer l at b bits: the measured delta (run ESA - baseline ESA,
// floored at 0) when the sweep probed b bits; otherwise the delta of the nearest
// lower probe scaled by the quantization-noise model (4^-b - 4^-8) / (4^-p - 4^-8),
// which is 1 at the probe p and 0 at 8 bits (the int8 base).
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "sensitivity/results.h"

namespace sq {

struct LayerCost {
  int64_t params = 0;
  std::map<int, double> delta_at;  // measured weight probes: bits -> ESA delta (>= 0)
};

// Per-layer measured weight-probe deltas; layers the sweep did not measure have none.
std::vector<LayerCost> layer_costs(const std::vector<SweepRow>& rows, const LayerTable& table);
double predicted_loss(const LayerCost& c, int bits);

struct Allocation {
  std::vector<int> weight_bits;  // per layer
  double predicted_loss = 0;
  double weight_kbits = 0;  // sum params * bits / 1000
  double budget_used = 0;   // in the budget's unit
  BitWidthConfig config;
};

// What a budget counts, per layer and candidate weight bits: weight memory in bits
// (params x bits), or the FPGA LUTs of the layer's unit (export/hls/layer_cost.h).
struct BudgetCosts {
  std::string unit = "kbits";  // how the budget is named in messages
  double scale = 1000;         // budget in `unit` = cost / scale
  std::vector<std::map<int, int64_t>> cost;  // [layer][bits]
};
BudgetCosts weight_memory_costs(const LayerTable& table);

// Exact: minimizes the sum of predicted losses with the summed cost <= budget (in the
// costs' unit). `fixed` (optional, per layer, 0 = free) pins a layer to given bits.
Allocation allocate_with_costs(const std::vector<LayerCost>& costs, const LayerTable& table, const BudgetCosts& budget_costs,
                               double budget, const std::vector<int>& candidates, int act_bits = 4,
                               const std::vector<int>& fixed = {});
// The same with the weight-memory costs: sum(params * bits) <= weight_kbits.
Allocation allocate_budget(const std::vector<LayerCost>& costs, const LayerTable& table, double weight_kbits,
                           const std::vector<int>& candidates, int act_bits = 4,
                           const std::vector<int>& fixed = {});
Allocation allocate_paper(const std::vector<LayerCost>& costs, const LayerTable& table);

// Weight memory of a config: sum over layers of params * weight bits, in kbits.
double weight_kbits(const BitWidthConfig& bits, const LayerTable& table);

// Layers without a measured weight probe (an allocation needs all, unless allowed).
std::vector<int> unmeasured_layers(const std::vector<LayerCost>& costs);

}  // namespace sq
