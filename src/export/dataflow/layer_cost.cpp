#include "export/dataflow/layer_cost.h"

#include <cmath>

#include "export/dataflow/folding.h"
#include "util/error.h"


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

Resources layer_unit_resources(const LayerInfo& l, int weight_bits, int act_bits, double target_fps, double clock_mhz,
                               const Board& board) {
  return solve_folding({layer_unit(l, weight_bits, act_bits)}, target_fps, clock_mhz, board).total;
}

}  // namespace sq
