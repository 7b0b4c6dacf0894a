#include "sensitivity/allocate.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>
#include <numeric>
#include <sstream>

#include "sensitivity/ranking.h"
#include "util/error.h"

namespace sq {

namespace {

double mean_of(const std::vector<double>& v) { return std::accumulate(v.begin(), v.end(), 0.0) / v.size(); }

double sample_std(const std::vector<double>& v) {
  if (v.size() < 2) return 0.0;
  const double m = mean_of(v);
  double s = 0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / (v.size() - 1));
}

// A delta not above its sigma is noise.
void put(std::map<int, double>& delta_at, std::map<int, double>& sigma_at, int bits, double delta, double sigma) {
  delta_at[bits] = delta > sigma ? delta : 0.0;
  sigma_at[bits] = sigma;
}

// The value at `bits`: measured, or scaled from the nearest lower probe (the lowest above
// when none is below) by the quantization-noise model; 0 at 8 bits (the int8 base).
double extrapolate(const std::map<int, double>& at, int bits) {
  if (bits >= 8 || at.empty()) return 0.0;
  if (auto it = at.find(bits); it != at.end()) return it->second;
  auto it = at.lower_bound(bits);
  const auto& [p, value] = it == at.begin() ? *it : *std::prev(it);
  auto noise = [](int b) { return std::pow(4.0, -b) - std::pow(4.0, -8); };
  return value * noise(bits) / noise(p);
}

}  // namespace

std::vector<LayerCost> layer_costs(const std::vector<SweepRow>& rows, const LayerTable& table, SweepMethod method,
                                   double* noise) {
  const std::string name = sweep_method_name(method);
  std::map<std::string, std::vector<double>> baselines;
  for (const auto& r : rows)
    if (r.method == name && r.is_baseline()) baselines[r.base].push_back(r.esa_score);
  std::vector<LayerCost> costs(table.layers().size());
  for (const auto& l : table.layers()) costs[l.index].params = l.params;
  if (noise) *noise = baselines.empty() ? 0.0 : sample_std(baselines.begin()->second);
  // Repeats of a layer's measurement (a test-retest) count as their mean.
  for (const auto& r : mean_over_repeats(rows)) {
    if (r.method != name || r.is_baseline()) continue;
    SQ_CHECK(r.layer < static_cast<int>(costs.size()),
             "sweep row for layer " << r.layer << " is outside the model's " << costs.size() << " layers");
    SQ_CHECK(r.params == costs[r.layer].params,
             "sweep row for layer " << r.layer << " has " << r.params << " params, this model " << costs[r.layer].params
                                    << " (another width?)");
    const Probe probe = Probe::parse(r.probe);
    LayerCost& c = costs[r.layer];
    if (predicts_loss(method)) {
      SQ_CHECK(!r.predicted_delta.empty(), name << " sweep row for layer " << r.layer << " has no predicted_delta");
      const double at_probe = r.predicted_delta.count(probe.bits) ? r.predicted_delta.at(probe.bits) : 0.0;
      for (const auto& [bits, d] : r.predicted_delta)
        put(c.delta_at, c.sigma_at, bits, d, at_probe > 0 ? r.delta_std * d / at_probe : r.delta_std);
      continue;
    }
    SQ_CHECK(baselines.count(r.base), "the " << name << " sweep has no baseline row for base '" << r.base
                                             << "' (run sensitivity run --method " << name << " on shard 0)");
    const auto& b = baselines.at(r.base);
    // The mean of R runs against the mean of B baselines: sigma sqrt(1/R + 1/B).
    const double sigma = sample_std(b) * std::sqrt(1.0 / r.merged_repeats + 1.0 / b.size());
    const double delta = std::max(0.0, r.esa_score - mean_of(b));
    if (probe.kind == Probe::Kind::Weight) put(c.delta_at, c.sigma_at, probe.bits, delta, sigma);
    else put(c.act_delta_at, c.act_sigma_at, probe.bits, delta, sigma);
  }
  return costs;
}

double sweep_width_mult(const std::vector<SweepRow>& rows, const ModelConfig& model, const std::string& sweep) {
  std::map<int, int64_t> measured;  // layer -> params
  for (const auto& r : rows)
    if (r.layer >= 0) measured[r.layer] = r.params;
  SQ_CHECK(!measured.empty(), "'" << sweep << "' has no layer rows to read the model's width from");
  std::vector<double> widths{1.0, 0.75, 0.5, 0.35, 0.25, 1.3, 1.4};
  for (int k = 2; k <= 40; ++k) widths.push_back(0.05 * k);
  for (double w : widths) {
    ModelConfig m = model;
    m.width_mult = w;
    const LayerTable table = LayerTable::build(m);
    bool same = true;
    for (const auto& [layer, params] : measured)
      same = same && layer < static_cast<int>(table.layers().size()) && table.layers()[layer].params == params;
    if (same) return w;
  }
  SQ_FAIL("'" << sweep << "': no width multiplier gives the sweep's parameter counts (layer "
              << measured.begin()->first << ": " << measured.begin()->second << " params); pass --width-mult");
}

double predicted_loss(const LayerCost& c, int bits) { return extrapolate(c.delta_at, bits); }
double predicted_sigma(const LayerCost& c, int bits) { return extrapolate(c.sigma_at, bits); }
double predicted_act_loss(const LayerCost& c, int bits) { return extrapolate(c.act_delta_at, bits); }
double predicted_act_sigma(const LayerCost& c, int bits) { return extrapolate(c.act_sigma_at, bits); }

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

double layer_sigma2(const LayerCost& c, int w, int a) {
  const double sw = predicted_sigma(c, w), sa = predicted_act_sigma(c, a);
  return sw * sw + sa * sa;
}

}  // namespace

Allocation allocation_of(const std::vector<int>& wbits, const std::vector<int>& abits, int shared_act_bits,
                         const std::vector<LayerCost>& costs, const LayerTable& table) {
  Allocation a;
  a.weight_bits = wbits;
  a.act_bits = abits;
  nlohmann::json j = {{"format", BitWidthConfig::kFormat},
                      {"input_bits", 8},
                      {"shared_act_bits", shared_act_bits},
                      {"layers", nlohmann::json::object()}};
  double sigma2 = 0;
  for (size_t i = 0; i < wbits.size(); ++i) {
    a.predicted_loss += predicted_loss(costs[i], wbits[i]) + predicted_act_loss(costs[i], abits[i]);
    sigma2 += layer_sigma2(costs[i], wbits[i], abits[i]);
    a.weight_kbits += static_cast<double>(costs[i].params) * wbits[i] / 1000.0;
    j["layers"][table.at(static_cast<int>(i)).name] = {{"weight_bits", wbits[i]}, {"act_bits", abits[i]}};
  }
  a.predicted_sigma = std::sqrt(sigma2);
  a.config = BitWidthConfig::from_json(j, table, "allocation");
  return a;
}

namespace {

struct Choice {
  int w, a;
  double loss;
  std::vector<int64_t> cost;
};

// Exact for one resource: Pareto fronts (cost, loss) layer by layer.
std::vector<size_t> solve_one(const std::vector<std::vector<Choice>>& options, int64_t budget) {
  const size_t n = options.size();
  struct State {
    int64_t cost;
    double loss;
    int prev, choice;
  };
  std::vector<int64_t> min_rest(n + 1, 0);
  for (size_t i = n; i-- > 0;) {
    int64_t cheapest = std::numeric_limits<int64_t>::max();
    for (const auto& o : options[i]) cheapest = std::min(cheapest, o.cost[0]);
    min_rest[i] = min_rest[i + 1] + cheapest;
  }
  if (min_rest[0] > budget) return {};
  std::vector<std::vector<State>> fronts(n + 1);
  fronts[0] = {{0, 0.0, -1, -1}};
  for (size_t i = 0; i < n; ++i) {
    std::vector<State> next;
    for (size_t o = 0; o < options[i].size(); ++o)
      for (size_t k = 0; k < fronts[i].size(); ++k) {
        const int64_t cost = fronts[i][k].cost + options[i][o].cost[0];
        if (cost + min_rest[i + 1] > budget) continue;
        next.push_back({cost, fronts[i][k].loss + options[i][o].loss, static_cast<int>(k), static_cast<int>(o)});
      }
    std::sort(next.begin(), next.end(),
              [](const State& a, const State& b) { return a.cost != b.cost ? a.cost < b.cost : a.loss < b.loss; });
    std::vector<State> pruned;
    for (const auto& s : next)
      if (pruned.empty() || s.loss < pruned.back().loss - 1e-15) pruned.push_back(s);
    fronts[i + 1] = std::move(pruned);
  }
  const auto& last = fronts[n];
  size_t best = 0;  // the least loss; ties to the cheaper state (front order)
  for (size_t k = 1; k < last.size(); ++k)
    if (last[k].loss < last[best].loss - 1e-15) best = k;
  std::vector<size_t> pick(n);
  for (size_t i = n, k = best; i-- > 0;) {
    pick[i] = fronts[i + 1][k].choice;
    k = fronts[i + 1][k].prev;
  }
  return pick;
}

// Two resources: a knapsack on a kGrid x kGrid grid of the budgets (costs rounded down
// to cells, so every map within the budgets is on the grid), the exact sums checked
// after; a resource the solution exceeds is solved again with a slightly smaller share
// of its budget. Empty when no share gives a map within both budgets.
std::vector<size_t> solve_grid(const std::vector<std::vector<Choice>>& options, const std::vector<int64_t>& budget) {
  constexpr int kGrid = 400;
  const size_t n = options.size();
  double share[2] = {1.0, 1.0};
  for (int attempt = 0; attempt < 25; ++attempt) {
    const double cell[2] = {share[0] * budget[0] / kGrid, share[1] * budget[1] / kGrid};
    auto cells = [&](const Choice& o, int r) { return static_cast<int>(std::floor(o.cost[r] / std::max(cell[r], 1e-9))); };
    std::vector<std::vector<std::pair<int, int>>> step(n);  // each choice's cells
    for (size_t i = 0; i < n; ++i)
      for (const auto& o : options[i]) step[i].emplace_back(cells(o, 0), cells(o, 1));
    const int side = kGrid + 1;
    const double inf = std::numeric_limits<double>::infinity();
    std::vector<double> dp(side * side, inf), next(side * side);
    std::vector<std::vector<uint8_t>> choice(n, std::vector<uint8_t>(side * side, 0));
    dp[0] = 0;
    for (size_t i = 0; i < n; ++i) {
      std::fill(next.begin(), next.end(), inf);
      for (int x = 0; x < side; ++x)
        for (int y = 0; y < side; ++y) {
          const double here = dp[x * side + y];
          if (here == inf) continue;
          for (size_t o = 0; o < options[i].size(); ++o) {
            const int nx = x + step[i][o].first, ny = y + step[i][o].second;
            if (nx >= side || ny >= side) continue;
            const double loss = here + options[i][o].loss;
            if (loss < next[nx * side + ny] - 1e-15) {
              next[nx * side + ny] = loss;
              choice[i][nx * side + ny] = static_cast<uint8_t>(o);
            }
          }
        }
      std::swap(dp, next);
    }
    int best = -1;  // the least loss; ties to the fewest cells
    for (int k = 0; k < side * side; ++k)
      if (dp[k] < inf && (best < 0 || dp[k] < dp[best] - 1e-15 || (dp[k] <= dp[best] + 1e-15 && k / side + k % side < best / side + best % side)))
        best = k;
    if (best < 0) return {};
    std::vector<size_t> pick(n);
    int64_t sum[2] = {0, 0};
    for (size_t i = n, k = best; i-- > 0;) {
      pick[i] = choice[i][k];
      const Choice& o = options[i][pick[i]];
      k -= step[i][pick[i]].first * side + step[i][pick[i]].second;
      sum[0] += o.cost[0];
      sum[1] += o.cost[1];
    }
    if (sum[0] <= budget[0] && sum[1] <= budget[1]) return pick;
    for (int r = 0; r < 2; ++r)
      if (sum[r] > budget[r]) share[r] -= 0.02;
  }
  return {};
}

// The second resource as a price: the exact one-resource solution of loss + lambda x
// cost[1] for a range of lambdas; every answer is within the first budget by construction.
std::vector<std::vector<size_t>> solve_priced(const std::vector<std::vector<Choice>>& options,
                                              const std::vector<int64_t>& budget) {
  std::vector<std::vector<size_t>> out;
  double max_loss = 1e-12;
  for (const auto& o : options)
    for (const auto& c : o) max_loss = std::max(max_loss, c.loss);
  for (double lambda = 0; lambda < 1e9; lambda = lambda == 0 ? 1e-6 : lambda * 4) {
    auto priced = options;
    for (auto& o : priced)
      for (auto& c : o) c.loss += lambda * max_loss * static_cast<double>(c.cost[1]) / std::max<int64_t>(1, budget[1]);
    out.push_back(solve_one(priced, budget[0]));
  }
  return out;
}

// The least loss among the grid's and the priced solutions that fit both budgets.
std::vector<size_t> solve_two(const std::vector<std::vector<Choice>>& options, const std::vector<int64_t>& budget) {
  auto candidates = solve_priced(options, budget);
  candidates.push_back(solve_grid(options, budget));
  std::vector<size_t> best;
  double best_loss = std::numeric_limits<double>::infinity();
  for (const auto& pick : candidates) {
    if (pick.empty()) continue;
    double loss = 0;
    int64_t sum[2] = {0, 0};
    for (size_t i = 0; i < pick.size(); ++i) {
      loss += options[i][pick[i]].loss;
      sum[0] += options[i][pick[i]].cost[0];
      sum[1] += options[i][pick[i]].cost[1];
    }
    if (sum[0] <= budget[0] && sum[1] <= budget[1] && loss < best_loss - 1e-15) {
      best = pick;
      best_loss = loss;
    }
  }
  return best;
}

}  // namespace

BudgetCosts weight_memory_costs(const LayerTable& table) {
  BudgetCosts c;
  std::vector<int64_t> params;
  for (const auto& l : table.layers()) params.push_back(l.params);
  c.cost = [params](int layer, int w, int) { return std::vector<int64_t>{params.at(layer) * w}; };
  return c;
}

Allocation allocate_with_costs(const std::vector<LayerCost>& costs, const LayerTable& table, const BudgetCosts& bc,
                               const std::vector<double>& budgets, const AllocationRequest& req) {
  SQ_CHECK(!req.weight_candidates.empty() && !req.act_candidates.empty(), "allocate: the candidate bit widths are empty");
  for (int b : req.weight_candidates) SQ_CHECK(b >= 1 && b <= 8, "allocate: candidate weight bits " << b << " not in 1..8");
  for (int b : req.act_candidates)
    SQ_CHECK(b >= 4 && b <= 8, "allocate: candidate activation bits " << b
                                   << " not in 4..8 (below 4 bits QAT breaks, as the paper found)");
  SQ_CHECK(req.act_candidates.size() == 1 || bc.prices_activations,
           "allocate: activation candidates need a budget that prices activations (an FPGA budget); "
           "under weight memory activation bits cost nothing");
  SQ_CHECK(budgets.size() == bc.units.size() && (budgets.size() == 1 || budgets.size() == 2),
           "allocate: " << budgets.size() << " budgets for " << bc.units.size() << " resources");
  SQ_CHECK(costs.size() == table.layers().size(), "allocate: sweep costs for " << costs.size() << " layers, the model has "
                                                                               << table.layers().size());
  const size_t n = costs.size();
  std::vector<int64_t> budget;
  for (size_t r = 0; r < budgets.size(); ++r)
    budget.push_back(static_cast<int64_t>(std::floor(budgets[r] * bc.scale[r] + 1e-6)));
  std::vector<std::vector<Choice>> options(n);
  for (size_t i = 0; i < n; ++i) {
    const LayerInfo& l = table.at(static_cast<int>(i));
    const std::vector<int> ws = !req.fixed.empty() && req.fixed[i] > 0 ? std::vector<int>{req.fixed[i]} : req.weight_candidates;
    // A projection's output is the shared quantizer's: its act bits are not its own.
    const std::vector<int> as = l.role == LayerRole::Project ? std::vector<int>{req.shared_act_bits} : req.act_candidates;
    for (int w : ws)
      for (int a : as) {
        Choice c{w, a, predicted_loss(costs[i], w) + predicted_act_loss(costs[i], a), bc.cost(static_cast<int>(i), w, a)};
        SQ_CHECK(c.cost.size() == budget.size(), "allocate: layer " << i << " has " << c.cost.size() << " costs");
        options[i].push_back(c);
      }
  }
  const std::vector<size_t> pick = budget.size() == 1 ? solve_one(options, budget[0]) : solve_two(options, budget);
  if (pick.empty()) {
    std::vector<double> least(budget.size(), 0);
    for (const auto& o : options)
      for (size_t r = 0; r < budget.size(); ++r) {
        int64_t m = std::numeric_limits<int64_t>::max();
        for (const auto& c : o) m = std::min(m, c.cost[r]);
        least[r] += m / bc.scale[r];
      }
    std::ostringstream os;
    for (size_t r = 0; r < budget.size(); ++r)
      os << (r ? ", " : "") << budgets[r] << " " << bc.units[r] << " (the cheapest map alone needs " << least[r] << ")";
    SQ_FAIL("allocate: no map with the candidates fits the budget of " << os.str());
  }
  std::vector<int> w(n), a(n);
  Allocation out;
  std::vector<double> used(budget.size(), 0);
  for (size_t i = 0; i < n; ++i) {
    const Choice& c = options[i][pick[i]];
    w[i] = c.w;
    a[i] = c.a;
    for (size_t r = 0; r < budget.size(); ++r) used[r] += c.cost[r] / bc.scale[r];
  }
  out = allocation_of(w, a, req.shared_act_bits, costs, table);
  out.budget_used = used;
  return out;
}

Allocation allocate_budget(const std::vector<LayerCost>& costs, const LayerTable& table, double weight_kbits,
                           const std::vector<int>& candidates, int act_bits, const std::vector<int>& fixed) {
  AllocationRequest req;
  req.weight_candidates = candidates;
  req.act_candidates = {act_bits};
  req.shared_act_bits = act_bits;
  req.fixed = fixed;
  return allocate_with_costs(costs, table, weight_memory_costs(table), {weight_kbits}, req);
}

Allocation evaluate_allocation(const std::vector<LayerCost>& costs, const LayerTable& table, const BitWidthConfig& bits) {
  std::vector<int> w, a;
  for (const auto& l : table.layers()) {
    w.push_back(bits.layer(l.index).weight_bits);
    a.push_back(bits.layer(l.index).act_bits);
  }
  Allocation out = allocation_of(w, a, bits.shared_act_bits(), costs, table);
  out.config = bits;
  return out;
}

Allocation keep_reference_unless_better(const Allocation& best, const std::vector<LayerCost>& costs, const LayerTable& table,
                                        const BitWidthConfig& reference) {
  Allocation ref = evaluate_allocation(costs, table, reference);
  double sigma2 = 0;
  for (size_t i = 0; i < costs.size(); ++i)
    if (best.weight_bits[i] != ref.weight_bits[i] || best.act_bits[i] != ref.act_bits[i])
      sigma2 += layer_sigma2(costs[i], best.weight_bits[i], best.act_bits[i]) +
                layer_sigma2(costs[i], ref.weight_bits[i], ref.act_bits[i]);
  const double sigma = std::sqrt(sigma2);
  const bool better = ref.predicted_loss - best.predicted_loss > sigma;
  Allocation out = better ? best : ref;
  out.reference_loss = ref.predicted_loss;
  out.difference_sigma = sigma;
  out.kept_reference = !better;
  if (!better) out.budget_used = {};
  return out;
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
  return allocation_of(bits, std::vector<int>(costs.size(), 4), 4, costs, table);
}

}  // namespace sq
