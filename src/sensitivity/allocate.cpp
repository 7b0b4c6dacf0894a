#include "sensitivity/allocate.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <numeric>

#include "util/error.h"

namespace sq {

std::vector<LayerCost> layer_costs(const std::vector<SweepRow>& rows, const LayerTable& table) {
  std::map<std::string, double> baseline;
  for (const auto& r : rows)
    if (r.is_baseline() && !baseline.count(r.base)) baseline[r.base] = r.esa_score;
  std::vector<LayerCost> costs(table.layers().size());
  for (const auto& l : table.layers()) costs[l.index].params = l.params;
  for (const auto& r : rows) {
    if (r.is_baseline() || r.probe.rfind("weight:", 0) != 0) continue;
    SQ_CHECK(r.layer < static_cast<int>(costs.size()),
             "sweep row for layer " << r.layer << " is outside the model's " << costs.size() << " layers");
    SQ_CHECK(baseline.count(r.base), "the sweep has no baseline row for base '" << r.base
                                                                                 << "' (run sensitivity run on shard 0)");
    SQ_CHECK(r.params == costs[r.layer].params,
             "sweep row for layer " << r.layer << " has " << r.params << " params, this model " << costs[r.layer].params
                                    << " (another width?)");
    const int bits = Probe::parse(r.probe).bits;
    costs[r.layer].delta_at[bits] = std::max(0.0, r.esa_score - baseline[r.base]);
  }
  return costs;
}

double predicted_loss(const LayerCost& c, int bits) {
  if (bits >= 8 || c.delta_at.empty()) return 0.0;
  if (auto it = c.delta_at.find(bits); it != c.delta_at.end()) return it->second;
  // The nearest measured probe below `bits` (or the lowest above, if none is below).
  auto it = c.delta_at.lower_bound(bits);
  const auto& [p, delta] = it == c.delta_at.begin() ? *it : *std::prev(it);
  auto noise = [](int b) { return std::pow(4.0, -b) - std::pow(4.0, -8); };
  return delta * noise(bits) / noise(p);
}

double weight_kbits(const BitWidthConfig& bits, const LayerTable& table) {
  SQ_CHECK(!bits.is_float(), "the weight memory of a Float32 config is not a quantization budget");
  double sum = 0;
  for (const auto& l : table.layers()) sum += static_cast<double>(l.params) * bits.layer(l.index).weight_bits;
  return sum / 1000.0;
}

std::vector<int> unmeasured_layers(const std::vector<LayerCost>& costs) {
  std::vector<int> out;
  for (size_t i = 0; i < costs.size(); ++i)
    if (costs[i].delta_at.empty()) out.push_back(static_cast<int>(i));
  return out;
}

namespace {

Allocation finish(const std::vector<int>& bits, const std::vector<LayerCost>& costs, const LayerTable& table,
                  int act_bits) {
  Allocation a{bits, 0, 0, 0, BitWidthConfig::preset("int8", table)};
  nlohmann::json j = {{"format", BitWidthConfig::kFormat},
                      {"input_bits", 8},
                      {"default", {{"weight_bits", 8}, {"act_bits", act_bits}}},
                      {"shared_act_bits", act_bits},
                      {"layers", nlohmann::json::object()}};
  for (size_t i = 0; i < bits.size(); ++i) {
    a.predicted_loss += predicted_loss(costs[i], bits[i]);
    a.weight_kbits += static_cast<double>(costs[i].params) * bits[i] / 1000.0;
    j["layers"][table.at(static_cast<int>(i)).name] = {{"weight_bits", bits[i]}, {"act_bits", act_bits}};
  }
  a.config = BitWidthConfig::from_json(j, table, "allocation");
  return a;
}

}  // namespace

BudgetCosts weight_memory_costs(const LayerTable& table) {
  BudgetCosts c;
  for (const auto& l : table.layers()) {
    std::map<int, int64_t> per_bits;
    for (int b = 1; b <= 8; ++b) per_bits[b] = l.params * b;
    c.cost.push_back(per_bits);
  }
  return c;
}

Allocation allocate_budget(const std::vector<LayerCost>& costs, const LayerTable& table, double weight_kbits,
                           const std::vector<int>& candidates, int act_bits, const std::vector<int>& fixed) {
  return allocate_with_costs(costs, table, weight_memory_costs(table), weight_kbits, candidates, act_bits,
                             fixed);
}

Allocation allocate_with_costs(const std::vector<LayerCost>& costs, const LayerTable& table, const BudgetCosts& bc,
                               double budget_in_unit, const std::vector<int>& candidates, int act_bits,
                               const std::vector<int>& fixed) {
  SQ_CHECK(!candidates.empty(), "allocate: the candidate bit widths are empty");
  for (int b : candidates) SQ_CHECK(b >= 1 && b <= 8, "allocate: candidate bit width " << b << " is not in 1..8");
  SQ_CHECK(bc.cost.size() == costs.size(), "allocate: budget costs for " << bc.cost.size() << " layers, sweep has " << costs.size());
  const int64_t budget = static_cast<int64_t>(std::floor(budget_in_unit * bc.scale + 1e-6));
  auto cost_of = [&](size_t i, int b) {
    const auto it = bc.cost[i].find(b);
    SQ_CHECK(it != bc.cost[i].end(), "allocate: no " << bc.unit << " cost for layer " << i << " at " << b << " bits");
    return it->second;
  };
  const size_t n = costs.size();

  // Pareto dynamic program over layers: states (cost in bits, loss) where no state is
  // both costlier and no better than another. Exact for the discrete problem.
  struct State {
    int64_t cost;
    double loss;
    int prev;  // index into the previous layer's front
    int bits;
  };
  std::vector<std::vector<State>> fronts(n + 1);
  fronts[0] = {{0, 0.0, -1, 0}};
  // The cheapest completion of layers i.. bounds which states can still fit.
  std::vector<int64_t> min_rest(n + 1, 0);
  auto options = [&](size_t i) {
    if (!fixed.empty() && fixed[i] > 0) return std::vector<int>{fixed[i]};
    return candidates;
  };
  for (size_t i = n; i-- > 0;) {
    const auto o = options(i);
    int64_t cheapest = cost_of(i, o.front());
    for (int b : o) cheapest = std::min(cheapest, cost_of(i, b));
    min_rest[i] = min_rest[i + 1] + cheapest;
  }
  SQ_CHECK(min_rest[0] <= budget, "allocate: the budget of " << budget_in_unit << " " << bc.unit
                                                             << " is below the smallest possible ("
                                                             << min_rest[0] / bc.scale << " " << bc.unit << " with the candidates)");
  for (size_t i = 0; i < n; ++i) {
    std::vector<State> next;
    const auto& front = fronts[i];
    for (int b : options(i)) {
      const double loss = predicted_loss(costs[i], b);
      for (size_t k = 0; k < front.size(); ++k) {
        const int64_t cost = front[k].cost + cost_of(i, b);
        if (cost + min_rest[i + 1] > budget) continue;
        next.push_back({cost, front[k].loss + loss, static_cast<int>(k), b});
      }
    }
    std::sort(next.begin(), next.end(), [](const State& a, const State& b) {
      return a.cost != b.cost ? a.cost < b.cost : a.loss < b.loss;
    });
    std::vector<State> pruned;
    for (const auto& s : next)
      if (pruned.empty() || s.loss < pruned.back().loss - 1e-15) pruned.push_back(s);
    fronts[i + 1] = std::move(pruned);
  }
  // The least loss among the states that fit; ties to the cheaper one (front order).
  const auto& last = fronts[n];
  int best = 0;
  for (size_t k = 1; k < last.size(); ++k)
    if (last[k].loss < last[best].loss - 1e-15) best = static_cast<int>(k);
  std::vector<int> bits(n);
  for (size_t i = n, k = best; i-- > 0;) {
    bits[i] = fronts[i + 1][k].bits;
    k = fronts[i + 1][k].prev;
  }
  Allocation a = finish(bits, costs, table, act_bits);
  a.budget_used = static_cast<double>(last[best].cost) / bc.scale;
  return a;
}

Allocation allocate_paper(const std::vector<LayerCost>& costs, const LayerTable& table) {
  // Rank by the delta of the lowest-bit weight probe each layer has.
  auto sensitivity = [&](size_t i) { return costs[i].delta_at.empty() ? 0.0 : costs[i].delta_at.begin()->second; };
  std::vector<int> order(costs.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) { return sensitivity(a) > sensitivity(b); });
  std::vector<int> bits(costs.size(), 3);
  const int top[] = {6, 4, 4};
  for (size_t r = 0; r < 3 && r < order.size(); ++r) bits[order[r]] = top[r];
  return finish(bits, costs, table, 4);
}

}  // namespace sq
