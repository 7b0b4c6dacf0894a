// Finding the quantized backbone's modules by the layer table's names, shared by the
// integer engine and the exporter so both walk the model the same way.
#pragma once

#include <torch/nn/module.h>

#include <string>
#include <vector>

#include "models/backbone.h"
#include "quant/act_quantizer.h"
#include "util/error.h"

namespace sq {

class ModuleIndex {
 public:
  explicit ModuleIndex(torch::nn::Module& model) : modules_(model.named_modules()) {}
  template <class T>
  T& get(const std::string& name) {
    auto* m = modules_.find(name);
    SQ_CHECK(m != nullptr, "the model has no module '" << name << "'");
    auto* t = (*m)->as<T>();
    SQ_CHECK(t != nullptr, "module '" << name << "' is not of the expected type");
    return *t;
  }

 private:
  torch::OrderedDict<std::string, std::shared_ptr<torch::nn::Module>> modules_;
};

// The activation quantizer after a (non-projection) layer's batch norm: ".2" of its
// Conv2dNormActivation.
std::string act_quant_name(const LayerInfo& l);
// An inverted residual block's shared signed quantizer: "features.N.shared_quant".
std::string shared_quant_name(int block);

// Where block `bi`'s projection output is quantized: its own shared quantizer with a
// residual, else the input quantizer of the next block (shared, or the last conv's).
// `name` receives that quantizer's module name.
ActQuantizerImpl& projection_output_quantizer(ModuleIndex& idx, const std::vector<BlockLayers>& blocks, size_t bi,
                                              std::string* name = nullptr);

}  // namespace sq
