#include "export/finn/folding_config.h"

#include <map>

#include "util/error.h"

namespace sq {

int64_t finn_fifo_depth(const FifoDepth& f, const FoldedUnit& consumer) {
  const int64_t elems = input_elements(consumer.unit, consumer.folding);
  return std::max<int64_t>(2, (f.depth_tokens * consumer.unit.channels + elems - 1) / elems);
}

nlohmann::json finn_in_fifo_depths(const FoldedUnit& fu, const FifoSimulation& fifos) {
  nlohmann::json depths = nlohmann::json::array();
  for (size_t k = 0; k < fu.unit.inputs.size(); ++k) depths.push_back(2);
  for (const FifoDepth& f : fifos.fifos)
    if (f.to == fu.unit.name) depths.at(f.input) = finn_fifo_depth(f, fu);
  return depths;
}

std::vector<FinnNode> finn_nodes(const FoldingPlan& plan, const FifoSimulation& fifos) {
  std::map<std::string, int> count;  // per op_type, as GiveUniqueNodeNames counts
  std::vector<FinnNode> nodes;
  auto add = [&](const std::string& op, const std::string& unit, nlohmann::json attributes) {
    nodes.push_back({op + "_" + std::to_string(count[op]++), op, unit, std::move(attributes)});
  };
  for (const FoldedUnit& fu : plan.units) {
    const Unit& u = fu.unit;
    // The unit's input FIFOs go on its first FINN node; the ones inside it stay shallow.
    const nlohmann::json in_depths = finn_in_fifo_depths(fu, fifos);
    const nlohmann::json shallow = nlohmann::json::array({2});
    bool first = true;
    auto depths = [&]() {
      const nlohmann::json d = first ? in_depths : shallow;
      first = false;
      return d;
    };
    const char* ram = fu.folding.block_ram ? "block" : "distributed";
    const char* res = fu.folding.dsp ? "dsp" : "lut";
    switch (u.kind) {
      case UnitKind::MVAU:
      case UnitKind::VVAU: {
        const bool vvau = u.kind == UnitKind::VVAU;
        const int64_t window_simd = input_elements(u, fu.folding);
        if (u.sliding_window()) {
          if (u.pad > 0) add("FMPadding_rtl", u.name, {{"SIMD", window_simd}, {"inFIFODepths", depths()}});
          add("ConvolutionInputGenerator_rtl", u.name,
              {{"SIMD", window_simd}, {"ram_style", "block"}, {"parallel_window", 0}, {"inFIFODepths", depths()}});
        }
        nlohmann::json a = {{"PE", fu.folding.pe},      {"SIMD", fu.folding.simd},  {"resType", res},
                            {"mem_mode", "internal_decoupled"}, {"ram_style", ram}, {"inFIFODepths", depths()}};
        if (!vvau) a["ram_style_thresholds"] = fu.folding.thresholds_block_ram ? "block" : "distributed";
        add(vvau ? "VVAU_hls" : "MVAU_hls", u.name, a);
        break;
      }
      case UnitKind::Thresholding:
        add("Thresholding_rtl", u.name, {{"PE", fu.folding.pe}, {"inFIFODepths", depths()}});
        break;
      case UnitKind::AddStreams:
        add("AddStreams_hls", u.name, {{"PE", fu.folding.pe}, {"inFIFODepths", depths()}});
        break;
      case UnitKind::DuplicateStreams:
        add("DuplicateStreams_hls", u.name, {{"PE", fu.folding.pe}, {"inFIFODepths", depths()}});
        break;
    }
  }
  return nodes;
}

nlohmann::json finn_folding_config(const std::vector<FinnNode>& nodes) {
  nlohmann::json j;
  j["Defaults"] = nlohmann::json::object();  // ApplyConfig reads it unconditionally
  for (const FinnNode& n : nodes) j[n.name] = n.attributes;
  return j;
}

void add_fifo_depths(nlohmann::json& config, const FifoSimulation& sim, const FoldingPlan& plan) {
  for (const FoldedUnit& fu : plan.units) {
    SQ_CHECK(config.contains(fu.unit.name), "FIFO depths: the folding config has no node '" << fu.unit.name << "'");
    config[fu.unit.name]["inFIFODepths"] = finn_in_fifo_depths(fu, sim);
  }
}

}  // namespace sq
