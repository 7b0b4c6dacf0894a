// A small mixed-precision design for the SEU tests: the real architecture at width 0.5
// and 64x80 input with weights of 1 to 8 bits (two binarized layers), folded for 20 FPS,
// its memories, 10 smooth random images and the fault simulator on them.
#pragma once

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <memory>
#include <set>

#include "export/ir/from_model.h"
#include "export/dataflow/folding.h"
#include "export/dataflow/units.h"
#include "export/ir/passes.h"
#include "seu/design_memories.h"
#include "seu/fault_simulator.h"
#include "seu/pose_readout.h"
#include "support/quant_models.h"

namespace sq::test {

inline sq::BitWidthConfig seu_bits(const sq::ModelConfig& c) {
  const auto table = sq::LayerTable::build(c);
  const int weight_bits[] = {2, 3, 4, 6, 8}, act_bits[] = {3, 4, 6, 8};
  nlohmann::json layers = nlohmann::json::object();
  for (const auto& l : table.layers())
    layers[std::to_string(l.index)] = {{"weight_bits", l.index == 4 || l.index == 5 ? 1 : weight_bits[l.index % 5]},
                                       {"act_bits", act_bits[l.index % 4]}};
  return sq::BitWidthConfig::from_json({{"format", sq::BitWidthConfig::kFormat},
                                        {"default", {{"weight_bits", 8}, {"act_bits", 8}}},
                                        {"layers", layers}},
                                       table, "seu test map");
}

struct SeuFixture {
  sq::ModelConfig config;
  sq::ExportGraph graph;
  sq::DesignMemories memories;
  torch::Tensor images;
  std::unique_ptr<sq::FaultSimulator> sim;
  std::unique_ptr<sq::PoseReadout> readout;
};

inline const SeuFixture& seu_fixture() {
  static const SeuFixture f = [] {
    SeuFixture f;
    f.config = small_config();
    auto m = trained_like(seu_bits(f.config), f.config);
    f.graph = sq::streamline(sq::build_export_graph(*m));
    const auto plan = sq::solve_folding(sq::dataflow_units(f.graph), 20, 187.5, sq::board_by_name("zcu104"));
    f.memories = sq::design_memories(f.graph, plan);
    f.images = blob_images(10, f.config, 5);
    f.sim = std::make_unique<sq::FaultSimulator>(f.graph, f.memories, f.images);
    f.readout = std::make_unique<sq::PoseReadout>(f.graph);
    return f;
  }();
  return f;
}

// The bit of `space` holding bit `b` of element `element` (no ECC).
inline int64_t bit_of(const sq::FaultSpace& s, int64_t element, int b) {
  const auto pos = std::find(s.order.begin(), s.order.end(), element) - s.order.begin();
  EXPECT_LT(pos, static_cast<int64_t>(s.order.size()));
  return (pos / s.word_elements) * s.word_bits() + (pos % s.word_elements) * s.element_bits + b;
}

inline size_t space_index(const sq::DesignMemories& mem, const std::string& unit, sq::FaultTarget t) {
  for (size_t i = 0; i < mem.spaces.size(); ++i)
    if (mem.spaces[i].unit == unit && mem.spaces[i].target == t) return i;
  ADD_FAILURE() << "no space " << unit << " " << sq::fault_target_name(t);
  return 0;
}

}  // namespace sq::test
