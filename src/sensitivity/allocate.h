// From a sensitivity sweep to a bit-width config.
//   paper:  activations and shared quantizers 4 bits, input 8; the most sensitive layer
//           gets 6-bit weights, the next two 4, every other layer 3 (on the paper's
//           sweep, where layers 1, 0, 2 lead, this is exactly the `paper` preset).
//   budget: per-layer weight (and, under an FPGA budget, activation) bits from candidate
//           sets minimizing the predicted loss under a budget, solved by dynamic
//           programming: exactly for one resource (weight memory, LUTs); for two (LUT and
//           BRAM18 on a board) the best of a 400 x 400 grid of the budgets and of exact
//           LUT solutions with BRAM18 priced in, each checked against the exact sums.
// Sensitivities come from one method's rows (qat, ptq, hessian; results.h):
//   qat, ptq  delta = run ESA - mean baseline ESA (floored at 0), uncertainty sigma = the
//             sample standard deviation of the baseline repeats (their seeds differ);
//   hessian   delta = the predicted loss increase at each bit width, sigma its
//             standard error (Hutchinson).
// A delta not above its sigma is noise and counts as 0: no bit moves on it. A bit width
// the sweep did not probe is extrapolated from the nearest lower probe p by the
// quantization-noise model (4^-b - 4^-8) / (4^-p - 4^-8), 1 at p and 0 at 8 bits (the
// int8 base); sigma scales alike. Activation probes (act:B) work the same way.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "sensitivity/results.h"

namespace sq {

struct LayerCost {
  int64_t params = 0;
  std::map<int, double> delta_at, sigma_at;          // weight probes: bits -> delta, its sigma
  std::map<int, double> act_delta_at, act_sigma_at;  // activation probes
};

// Per-layer deltas of one method's rows (the layers it did not measure have none);
// `noise` (optional) receives the method's baseline spread (qat, ptq; 0 with one baseline).
std::vector<LayerCost> layer_costs(const std::vector<SweepRow>& rows, const LayerTable& table,
                                   SweepMethod method = SweepMethod::Qat, double* noise = nullptr);
// The width multiplier of the model a sweep measured, from its rows' parameter counts
// (each layer row records its conv's): the first of the usual widths (1.0, 0.75, 0.5,
// 0.35, 0.25, 1.3, 1.4), else of 0.05..2.0 in steps of 0.05, whose layer table has the
// same count at every measured layer. `model` gives the rest (image size, bins). Errors
// name the sweep and its first layer's count when no width matches.
double sweep_width_mult(const std::vector<SweepRow>& rows, const ModelConfig& model, const std::string& sweep);

double predicted_loss(const LayerCost& c, int bits);
double predicted_sigma(const LayerCost& c, int bits);
double predicted_act_loss(const LayerCost& c, int bits);
double predicted_act_sigma(const LayerCost& c, int bits);

struct Allocation {
  std::vector<int> weight_bits, act_bits;  // per layer
  double predicted_loss = 0;
  double predicted_sigma = 0;  // sqrt of the summed squared sigmas of the layers' predictions
  double weight_kbits = 0;     // sum params * bits / 1000
  std::vector<double> budget_used;  // per resource, in the budget's units
  // Against the reference map (keep_reference_unless_better): its predicted loss, the
  // sigma of the difference over the layers whose bits differ, and whether the
  // reference was kept because the gain was inside that sigma.
  double reference_loss = 0, difference_sigma = 0;
  bool kept_reference = false;
  BitWidthConfig config;
};

// What a budget counts, per layer and (weight, act) bits: one resource (weight memory in
// bits, or LUTs) or two (LUT and BRAM18 of the layer's FPGA unit, sensitivity/fpga_budget.h).
struct BudgetCosts {
  std::vector<std::string> units{"kbits"};  // how each resource is named in messages
  std::vector<double> scale{1000};          // budget in units = cost / scale
  bool prices_activations = false;          // false: the act bits cost nothing (weight memory)
  std::function<std::vector<int64_t>(int layer, int weight_bits, int act_bits)> cost;
};
BudgetCosts weight_memory_costs(const LayerTable& table);

struct AllocationRequest {
  std::vector<int> weight_candidates{3, 4, 6, 8};
  std::vector<int> act_candidates{4};  // more than one needs a budget that prices activations
  int shared_act_bits = 4;
  std::vector<int> fixed;              // optional, per layer, 0 = free: pins the weight bits
};

// Minimizes the sum of predicted (weight + activation) losses with every resource's
// summed cost <= its budget (in the costs' units).
Allocation allocate_with_costs(const std::vector<LayerCost>& costs, const LayerTable& table, const BudgetCosts& budget_costs,
                               const std::vector<double>& budgets, const AllocationRequest& request);
// The same with the weight-memory costs: sum(params * bits) <= weight_kbits.
Allocation allocate_budget(const std::vector<LayerCost>& costs, const LayerTable& table, double weight_kbits,
                           const std::vector<int>& candidates, int act_bits = 4, const std::vector<int>& fixed = {});
Allocation allocate_paper(const std::vector<LayerCost>& costs, const LayerTable& table);

// The allocation of given per-layer bits: its predicted loss and sigma, weight memory
// and config (input 8 bits, the shared quantizers at shared_act_bits).
Allocation allocation_of(const std::vector<int>& weight_bits, const std::vector<int>& act_bits, int shared_act_bits,
                         const std::vector<LayerCost>& costs, const LayerTable& table);
// The predicted loss, sigma and weight memory of a given map.
Allocation evaluate_allocation(const std::vector<LayerCost>& costs, const LayerTable& table, const BitWidthConfig& bits);
// `best` unless its predicted gain over `reference` is within the sigma of the difference
// (over the layers whose bits differ), in which case `reference` with kept_reference set.
Allocation keep_reference_unless_better(const Allocation& best, const std::vector<LayerCost>& costs, const LayerTable& table,
                                        const BitWidthConfig& reference);

// Weight memory of a config: sum over layers of params * weight bits, in kbits.
double weight_kbits(const BitWidthConfig& bits, const LayerTable& table);

// Layers without a measured weight probe (an allocation needs all, unless allowed).
std::vector<int> unmeasured_layers(const std::vector<LayerCost>& costs);

}  // namespace sq
