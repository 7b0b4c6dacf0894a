#include "quant/module_index.h"

#include <torch/torch.h>

#include "quant/quant_modules.h"

namespace sq {

std::string act_quant_name(const LayerInfo& l) { return l.name.substr(0, l.name.rfind('.')) + ".2"; }

std::vector<double> to_doubles(const torch::Tensor& t) {
  const auto d = t.detach().to(torch::kCPU, torch::kFloat64).contiguous();
  return {d.data_ptr<double>(), d.data_ptr<double>() + d.numel()};
}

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

std::string walk_quantized_backbone(torch::nn::Module& model, const LayerTable& table, BackboneWalker& w,
                                    const std::string& input) {
  ModuleIndex idx(model);
  const auto blocks = group_blocks(table);
  std::string x = input;
  std::string pending;  // the quantizer whose codes x already is
  for (size_t bi = 0; bi < blocks.size(); ++bi) {
    const BlockLayers& block = blocks[bi];
    if (!block.is_inverted_residual()) {  // the first and the last conv
      const LayerInfo& l = *block.layers[0];
      auto& conv = idx.get<QuantConv2dImpl>(l.name);
      const std::string qname = l.name + ".input_quant";
      if (conv.input_quant && pending != qname) {
        w.quantize(qname, *conv.input_quant, x);
        x = qname;
      }
      SQ_CHECK(x != input, "the quantized backbone's first layer '" << l.name << "' has no input quantizer");
      w.layer(l, idx.get<ActQuantizerImpl>(act_quant_name(l)), act_quant_name(l), x);
      x = act_quant_name(l);
      pending.clear();
      continue;
    }
    const std::string shared = shared_quant_name(block.block);
    std::string xin = x;
    if (pending != shared) {
      w.quantize(shared, idx.get<ActQuantizerImpl>(shared), x);
      xin = shared;
    }
    // Where the projection's output goes: this block's shared quantizer (residual) or
    // the input quantizer of whatever comes next.
    std::string next;
    ActQuantizerImpl& next_q = projection_output_quantizer(idx, blocks, bi, &next);
    if (block.residual()) next += ".proj";  // the block's shared quantizer, second use
    std::string h = xin;
    for (const LayerInfo* l : block.layers) {
      const bool project = l->role == LayerRole::Project;
      const std::string name = project ? next : act_quant_name(*l);
      w.layer(*l, project ? next_q : idx.get<ActQuantizerImpl>(name), name, h);
      h = name;
    }
    if (block.residual()) {
      x = "features." + std::to_string(block.block) + ".add";
      w.add(x, xin, h);  // an integer add on the shared scale
      pending.clear();
    } else {
      x = h;
      pending = next;
    }
  }
  return x;
}

}  // namespace sq
