#include "sensitivity/controls.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <random>
#include <set>

#include "util/error.h"

namespace sq {

namespace {

// The weight and activation bits a layer may take (a projection's activations are the
// shared quantizer's), smallest first.
struct LayerOptions {
  std::vector<int> weights, acts;
};

std::vector<LayerOptions> layer_options(const LayerTable& table, const AllocationRequest& req) {
  std::vector<LayerOptions> out;
  for (const LayerInfo& l : table.layers()) {
    LayerOptions o;
    const size_t i = static_cast<size_t>(l.index);
    o.weights = !req.fixed.empty() && req.fixed[i] > 0 ? std::vector<int>{req.fixed[i]} : req.weight_candidates;
    o.acts = l.role == LayerRole::Project ? std::vector<int>{req.shared_act_bits} : req.act_candidates;
    std::sort(o.weights.begin(), o.weights.end());
    std::sort(o.acts.begin(), o.acts.end());
    out.push_back(o);
  }
  return out;
}

// Budgets in the costs' integer units, as allocate_with_costs counts them.
std::vector<int64_t> raw_budgets(const BudgetCosts& bc, const std::vector<double>& budgets) {
  SQ_CHECK(budgets.size() == bc.units.size(), "controls: " << budgets.size() << " budgets for " << bc.units.size()
                                                            << " resources");
  std::vector<int64_t> out;
  for (size_t r = 0; r < budgets.size(); ++r) out.push_back(static_cast<int64_t>(std::floor(budgets[r] * bc.scale[r] + 1e-6)));
  return out;
}

ControlMap control_of(const std::string& name, const std::vector<int>& w, const std::vector<int>& a,
                      const std::vector<LayerCost>& costs, const LayerTable& table, const BudgetCosts& bc,
                      const AllocationRequest& req) {
  ControlMap m;
  m.name = name;
  m.allocation = allocation_of(w, a, req.shared_act_bits, costs, table);
  m.allocation.budget_used = budget_used(bc, w, a);
  return m;
}

}  // namespace

std::vector<double> budget_used(const BudgetCosts& bc, const std::vector<int>& weight_bits, const std::vector<int>& act_bits) {
  std::vector<double> used(bc.units.size(), 0);
  for (size_t i = 0; i < weight_bits.size(); ++i) {
    const auto c = bc.cost(static_cast<int>(i), weight_bits[i], act_bits[i]);
    for (size_t r = 0; r < used.size(); ++r) used[r] += c.at(r) / bc.scale[r];
  }
  return used;
}

std::vector<ControlMap> uniform_controls(const std::vector<LayerCost>& costs, const LayerTable& table,
                                         const BudgetCosts& bc, const std::vector<double>& budgets,
                                         const AllocationRequest& req) {
  const auto options = layer_options(table, req);
  const auto budget = raw_budgets(bc, budgets);
  std::vector<int> candidates = req.weight_candidates;
  std::sort(candidates.begin(), candidates.end());
  std::vector<ControlMap> out;
  for (int b : candidates) {
    std::vector<int> w, a;
    std::vector<int64_t> used(budget.size(), 0);
    for (size_t i = 0; i < options.size(); ++i) {
      w.push_back(options[i].weights.size() == 1 ? options[i].weights[0] : b);
      a.push_back(req.shared_act_bits);
      const auto c = bc.cost(static_cast<int>(i), w.back(), a.back());
      for (size_t r = 0; r < used.size(); ++r) used[r] += c.at(r);
    }
    bool fits = true;
    for (size_t r = 0; r < used.size(); ++r) fits = fits && used[r] <= budget[r];
    if (fits) out.push_back(control_of("uniform_w" + std::to_string(b), w, a, costs, table, bc, req));
  }
  return out;
}

std::vector<ControlMap> random_controls(const std::vector<LayerCost>& costs, const LayerTable& table,
                                        const BudgetCosts& bc, const std::vector<double>& budgets,
                                        const AllocationRequest& req, int count, uint64_t seed, double tolerance) {
  SQ_CHECK(count >= 0, "random controls: count " << count << " is negative");
  SQ_CHECK(tolerance > 0 && tolerance < 1, "random controls: tolerance " << tolerance << " is outside (0, 1)");
  const auto options = layer_options(table, req);
  const auto budget = raw_budgets(bc, budgets);
  const size_t n = options.size(), resources = budget.size();
  std::mt19937_64 rng(seed);
  // State: per layer, indices into its weight and activation options.
  std::vector<size_t> wi(n), ai(n);
  std::vector<int64_t> used(resources);
  auto cost_of = [&](size_t i, size_t w, size_t a) {
    return bc.cost(static_cast<int>(i), options[i].weights[w], options[i].acts[a]);
  };
  // Moves layer i to (w, a) if every resource stays within `limit` (0: no limit).
  auto move = [&](size_t i, size_t w, size_t a, bool check) {
    const auto before = cost_of(i, wi[i], ai[i]), after = cost_of(i, w, a);
    if (check)
      for (size_t r = 0; r < resources; ++r)
        if (used[r] - before[r] + after[r] > budget[r]) return false;
    for (size_t r = 0; r < resources; ++r) used[r] += after[r] - before[r];
    wi[i] = w;
    ai[i] = a;
    return true;
  };
  auto fullest = [&] {
    double f = 0;
    for (size_t r = 0; r < resources; ++r) f = std::max(f, static_cast<double>(used[r]) / static_cast<double>(budget[r]));
    return f;
  };
  std::vector<ControlMap> out;
  std::set<std::vector<size_t>> seen;
  const int attempts = 200 * std::max(count, 1);
  for (int attempt = 0; attempt < attempts && static_cast<int>(out.size()) < count; ++attempt) {
    std::fill(used.begin(), used.end(), 0);
    for (size_t i = 0; i < n; ++i) {
      wi[i] = std::uniform_int_distribution<size_t>(0, options[i].weights.size() - 1)(rng);
      ai[i] = std::uniform_int_distribution<size_t>(0, options[i].acts.size() - 1)(rng);
      const auto c = cost_of(i, wi[i], ai[i]);
      for (size_t r = 0; r < resources; ++r) used[r] += c[r];
    }
    // Down while over the budget: a random layer one step smaller (weights or activations).
    bool ok = true;
    for (;;) {
      bool over = false;
      for (size_t r = 0; r < resources; ++r) over = over || used[r] > budget[r];
      if (!over) break;
      std::vector<std::pair<size_t, bool>> down;  // (layer, weights?)
      for (size_t i = 0; i < n; ++i) {
        if (wi[i] > 0) down.push_back({i, true});
        if (ai[i] > 0) down.push_back({i, false});
      }
      if (down.empty()) {
        ok = false;
        break;
      }
      const auto [i, weights] = down[std::uniform_int_distribution<size_t>(0, down.size() - 1)(rng)];
      move(i, weights ? wi[i] - 1 : wi[i], weights ? ai[i] : ai[i] - 1, false);
    }
    // Up while under: a random step that keeps every resource within its budget.
    while (ok && fullest() < 1 - tolerance) {
      std::vector<std::pair<size_t, bool>> up;
      for (size_t i = 0; i < n; ++i) {
        if (wi[i] + 1 < options[i].weights.size()) up.push_back({i, true});
        if (ai[i] + 1 < options[i].acts.size()) up.push_back({i, false});
      }
      std::shuffle(up.begin(), up.end(), rng);
      bool moved = false;
      for (const auto& [i, weights] : up)
        if ((moved = move(i, weights ? wi[i] + 1 : wi[i], weights ? ai[i] : ai[i] + 1, true))) break;
      if (!moved) ok = false;
    }
    if (!ok) continue;
    std::vector<size_t> key = wi;
    key.insert(key.end(), ai.begin(), ai.end());
    if (!seen.insert(key).second) continue;
    std::vector<int> w(n), a(n);
    for (size_t i = 0; i < n; ++i) {
      w[i] = options[i].weights[wi[i]];
      a[i] = options[i].acts[ai[i]];
    }
    out.push_back(control_of("random_" + std::to_string(out.size() + 1), w, a, costs, table, bc, req));
  }
  SQ_CHECK(static_cast<int>(out.size()) == count,
           "random controls: found " << out.size() << " of " << count << " distinct maps using " << 100 * (1 - tolerance)
                                     << "-100% of the budget in " << attempts
                                     << " draws (the candidates cannot fill it that closely; widen the candidates)");
  return out;
}

std::vector<int> sensitivity_order(const std::vector<LayerCost>& costs, const AllocationRequest& req) {
  const int lowest = *std::min_element(req.weight_candidates.begin(), req.weight_candidates.end());
  std::vector<int> order(costs.size());
  std::iota(order.begin(), order.end(), 0);
  std::stable_sort(order.begin(), order.end(), [&](int x, int y) {
    return predicted_loss(costs[x], lowest) > predicted_loss(costs[y], lowest);
  });
  return order;
}

std::vector<LayerCost> permuted_costs(const std::vector<LayerCost>& costs, const std::vector<int>& perm) {
  SQ_CHECK(perm.size() == costs.size(), "controls: a permutation of " << perm.size() << " for " << costs.size() << " layers");
  std::vector<LayerCost> out = costs;
  for (size_t l = 0; l < costs.size(); ++l) {
    const LayerCost& from = costs.at(perm[l]);
    // The predictions move; the layer keeps its own size (its weight memory).
    out[l].delta_at = from.delta_at;
    out[l].sigma_at = from.sigma_at;
    out[l].act_delta_at = from.act_delta_at;
    out[l].act_sigma_at = from.act_sigma_at;
  }
  return out;
}

std::vector<LayerCost> reversed_costs(const std::vector<LayerCost>& costs, const AllocationRequest& req) {
  const std::vector<int> order = sensitivity_order(costs, req);
  std::vector<int> perm(costs.size());
  for (size_t k = 0; k < order.size(); ++k) perm[order[k]] = order[order.size() - 1 - k];
  return permuted_costs(costs, perm);
}

std::vector<ControlMap> shuffled_controls(const std::vector<LayerCost>& costs, const LayerTable& table,
                                          const BudgetCosts& bc, const std::vector<double>& budgets,
                                          const AllocationRequest& req, int count, uint64_t seed) {
  SQ_CHECK(count >= 0, "shuffled controls: count " << count << " is negative");
  std::mt19937_64 rng(seed);
  std::vector<ControlMap> out;
  for (int k = 1; k <= count; ++k) {
    std::vector<int> perm(costs.size());
    std::iota(perm.begin(), perm.end(), 0);
    std::shuffle(perm.begin(), perm.end(), rng);
    const Allocation a = allocate_with_costs(permuted_costs(costs, perm), table, bc, budgets, req);
    out.push_back(control_of("shuffled_" + std::to_string(k), a.weight_bits, a.act_bits, costs, table, bc, req));
  }
  return out;
}

ControlMap reversed_control(const std::vector<LayerCost>& costs, const LayerTable& table, const BudgetCosts& bc,
                            const std::vector<double>& budgets, const AllocationRequest& req) {
  const Allocation a = allocate_with_costs(reversed_costs(costs, req), table, bc, budgets, req);
  // Its predicted loss by the true sensitivities.
  return control_of("reversed", a.weight_bits, a.act_bits, costs, table, bc, req);
}

std::vector<ControlMap> control_maps(const std::vector<LayerCost>& costs, const LayerTable& table, const BudgetCosts& bc,
                                     const std::vector<double>& budgets, const AllocationRequest& request,
                                     const ControlRequest& which) {
  std::vector<ControlMap> out;
  if (which.uniform) out = uniform_controls(costs, table, bc, budgets, request);
  for (auto& m : random_controls(costs, table, bc, budgets, request, which.random, which.seed)) out.push_back(std::move(m));
  if (which.reversed) out.push_back(reversed_control(costs, table, bc, budgets, request));
  for (auto& m : shuffled_controls(costs, table, bc, budgets, request, which.shuffled, which.seed))
    out.push_back(std::move(m));
  return out;
}

}  // namespace sq
