#include "sensitivity/fpga_budget.h"

#include <cmath>
#include <map>
#include <memory>
#include <set>

#include "export/dataflow/layer_cost.h"
#include "sensitivity/controls.h"
#include "util/error.h"

namespace sq {

BudgetCosts fpga_costs(const LayerTable& table, const std::vector<int>& weight_candidates,
                       const std::vector<int>& act_candidates, const FpgaTarget& target,
                       const std::vector<BitWidthConfig>& maps) {
  std::set<int> ws(weight_candidates.begin(), weight_candidates.end()), as(act_candidates.begin(), act_candidates.end());
  for (const BitWidthConfig& m : maps) {
    as.insert(m.shared_act_bits());  // projections take the shared quantizer's bits
    for (const auto& l : m.layers()) ws.insert(l.weight_bits), as.insert(l.act_bits);
  }
  BudgetCosts c;
  c.units = {"LUT", "BRAM18"};
  c.scale = {1, 1};
  c.prices_activations = true;
  // [layer][(w, a)] -> {LUT, BRAM18}, every pair folded once here.
  auto table_of = std::make_shared<std::vector<std::map<std::pair<int, int>, std::vector<int64_t>>>>();
  for (const auto& l : table.layers()) {
    std::map<std::pair<int, int>, std::vector<int64_t>> per_bits;
    for (int w : ws)
      for (int a : as) {
        const Resources r = layer_unit_resources(l, w, a, target.fps, target.clock_mhz, target.board);
        per_bits[{w, a}] = {static_cast<int64_t>(std::ceil(r.lut)), static_cast<int64_t>(std::ceil(r.bram18))};
      }
    table_of->push_back(per_bits);
  }
  c.cost = [table_of](int layer, int w, int a) {
    const auto& m = table_of->at(layer);
    const auto it = m.find({w, a});
    SQ_CHECK(it != m.end(), "allocate: no FPGA cost for layer " << layer << " at " << w << "/" << a << " bits");
    return it->second;
  };
  return c;
}

std::vector<double> map_fpga_cost(const BudgetCosts& fpga, const BitWidthConfig& map) {
  std::vector<int> w, a;
  for (const auto& l : map.layers()) w.push_back(l.weight_bits), a.push_back(l.act_bits);
  return budget_used(fpga, w, a);
}

}  // namespace sq
