// Controls an allocation must beat, at its own budget: if the sensitivities carry
// information, the allocated map scores better than maps of the same cost chosen
// without them (uniform, random) or against them (reversed).
//   uniform   every layer at one candidate weight bit width (activations at the shared
//             bits), for each candidate whose map fits the budget;
//   random    per-layer candidate bits drawn at random, then repaired (a random layer
//             down while over the budget, a random layer up while under) until the
//             fullest resource uses between 1 - tolerance and 1 of its budget; distinct
//             from each other, reproducible from the seed;
//   reversed  the allocation of the same budget with the sensitivity order inverted:
//             the i-th most sensitive layer takes the predicted losses of the i-th least
//             sensitive one, so the layers the sweep found fragile get the fewest bits;
//   shuffled  allocations with the sensitivities randomly permuted among the layers.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "sensitivity/allocate.h"

namespace sq {

struct ControlMap {
  std::string name;  // "uniform_w4", "random_3", "reversed"
  Allocation allocation;  // budget_used filled in
};

// Per resource, in the budget's units, of per-layer bits.
std::vector<double> budget_used(const BudgetCosts& bc, const std::vector<int>& weight_bits, const std::vector<int>& act_bits);

std::vector<ControlMap> uniform_controls(const std::vector<LayerCost>& costs, const LayerTable& table,
                                         const BudgetCosts& bc, const std::vector<double>& budgets,
                                         const AllocationRequest& request);

// An error when `count` distinct maps within the tolerance cannot be found.
std::vector<ControlMap> random_controls(const std::vector<LayerCost>& costs, const LayerTable& table,
                                        const BudgetCosts& bc, const std::vector<double>& budgets,
                                        const AllocationRequest& request, int count, uint64_t seed,
                                        double tolerance = 0.01);

// The layers by sensitivity, most sensitive first (predicted loss at the smallest
// weight candidate, ties by index), and the costs with that order inverted.
std::vector<int> sensitivity_order(const std::vector<LayerCost>& costs, const AllocationRequest& request);
std::vector<LayerCost> reversed_costs(const std::vector<LayerCost>& costs, const AllocationRequest& request);

// The costs with layer i taking the predictions of layer perm[i] (sizes stay).
std::vector<LayerCost> permuted_costs(const std::vector<LayerCost>& costs, const std::vector<int>& perm);

// `count` allocations of the same budget with the sensitivities randomly permuted among
// the layers ("shuffled_K"): the same solver and cost structure without the ranking, so
// beating them is what the ranking itself is worth. Reproducible from the seed.
std::vector<ControlMap> shuffled_controls(const std::vector<LayerCost>& costs, const LayerTable& table,
                                          const BudgetCosts& bc, const std::vector<double>& budgets,
                                          const AllocationRequest& request, int count, uint64_t seed);

ControlMap reversed_control(const std::vector<LayerCost>& costs, const LayerTable& table, const BudgetCosts& bc,
                            const std::vector<double>& budgets, const AllocationRequest& request);

// Which controls to make (allocate --uniform --random K --reversed --shuffled K).
struct ControlRequest {
  bool uniform = false, reversed = false;
  int random = 0, shuffled = 0;
  uint64_t seed = 1;  // of the random and shuffled maps
};
// The requested controls in the order uniform, random, reversed, shuffled.
std::vector<ControlMap> control_maps(const std::vector<LayerCost>& costs, const LayerTable& table, const BudgetCosts& bc,
                                     const std::vector<double>& budgets, const AllocationRequest& request,
                                     const ControlRequest& which);

}  // namespace sq
