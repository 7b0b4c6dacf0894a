#include "quant/module_index.h"

#include "quant/quant_backbone.h"

namespace sq {

std::string act_quant_name(const LayerInfo& l) { return l.name.substr(0, l.name.rfind('.')) + ".2"; }

std::string shared_quant_name(int block) { return "features." + std::to_string(block) + ".shared_quant"; }

ActQuantizerImpl& projection_output_quantizer(ModuleIndex& idx, const std::vector<BlockLayers>& blocks, size_t bi,
                                              std::string* name) {
  const BlockLayers& block = blocks.at(bi);
  std::string n;
  if (block.residual()) {
    n = shared_quant_name(block.block);
  } else {
    const BlockLayers& next = blocks.at(bi + 1);
    n = next.is_inverted_residual() ? shared_quant_name(next.block) : next.layers[0]->name + ".input_quant";
  }
  if (name) *name = n;
  return idx.get<ActQuantizerImpl>(n);
}

}  // namespace sq
