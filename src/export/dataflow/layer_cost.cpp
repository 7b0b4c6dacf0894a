#include "export/dataflow/layer_cost.h"

#include <cmath>

#include "export/dataflow/folding.h"
#include "util/error.h"

#include <memory>

namespace sq {

Unit layer_unit(const LayerInfo& l, int weight_bits, int act_bits) {
  Unit u;
  u.name = l.name;
  u.kind = l.role == LayerRole::Depthwise ? UnitKind::VVAU : UnitKind::MVAU;
  u.channels = l.cin;
  u.out_channels = l.cout;
  u.kernel = l.k;
  u.stride = l.stride;
  u.pad = l.k / 2;
  u.ifm_h = l.in_h;
  u.ifm_w = l.in_w;
  u.ofm_h = l.out_h;
  u.ofm_w = l.out_w;
  u.weight_bits = weight_bits;
  u.input_bits = l.role == LayerRole::First ? 8 : act_bits;
  const int64_t mw = u.kind == UnitKind::VVAU ? u.kernel * u.kernel : u.mw();
  u.acc_bits = weight_bits + u.input_bits + static_cast<int>(std::ceil(std::log2(static_cast<double>(mw))));
  u.output_bits = act_bits;
  return u;
}

BudgetCosts fpga_costs(const LayerTable& table, const std::vector<int>& weight_candidates,
                       const std::vector<int>& act_candidates, double target_fps, double clock_mhz, const Board& board) {
  BudgetCosts c;
  c.units = {"LUT", "BRAM18"};
  c.scale = {1, 1};
  c.prices_activations = true;
  // [layer][(w, a)] -> {LUT, BRAM18}, every pair folded once here.
  auto table_of = std::make_shared<std::vector<std::map<std::pair<int, int>, std::vector<int64_t>>>>();
  for (const auto& l : table.layers()) {
    std::map<std::pair<int, int>, std::vector<int64_t>> per_bits;
    for (int w : weight_candidates)
      for (int a : act_candidates) {
        const FoldingPlan p = solve_folding({layer_unit(l, w, a)}, target_fps, clock_mhz, board);
        per_bits[{w, a}] = {static_cast<int64_t>(std::ceil(p.total.lut)), static_cast<int64_t>(std::ceil(p.total.bram18))};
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

}  // namespace sq
