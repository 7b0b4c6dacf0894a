// Finding the quantized backbone's modules by the layer table's names, and the one walk
// of its dataflow that the exact evaluation and the exporter both follow.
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
// A parameter or buffer as float64 values on the host (batch norm, weight scales).
std::vector<double> to_doubles(const torch::Tensor& t);

// An inverted residual block's shared signed quantizer: "features.N.shared_quant".
std::string shared_quant_name(int block);

// Where block `bi`'s projection output is quantized: its own shared quantizer with a
// residual, else the input quantizer of the next block (shared, or the last conv's).
// `name` receives that quantizer's module name.
ActQuantizerImpl& projection_output_quantizer(ModuleIndex& idx, const std::vector<BlockLayers>& blocks, size_t bi,
                                              std::string* name = nullptr);

// The quantized backbone's dataflow, written once: which value goes through which
// quantizer, conv and add, in order. Values are named as the export graph names them:
// a quantizer's module name, ".proj" for a residual block's shared quantizer on its
// projection output, "features.N.add". The exact evaluation (quant/exact_evaluator.h)
// and the export graph (export/ir/from_model.h) are two walkers of it.
class BackboneWalker {
 public:
  virtual ~BackboneWalker() = default;
  // Value `from` (the input pixels, or codes) through quantizer q: value `name`.
  virtual void quantize(const std::string& name, ActQuantizerImpl& q, const std::string& from) = 0;
  // Layer l's conv and batch norm on value `from`, then quantizer q: value `name`.
  virtual void layer(const LayerInfo& l, ActQuantizerImpl& q, const std::string& name, const std::string& from) = 0;
  // a + b, both on a's scale: value `name`.
  virtual void add(const std::string& name, const std::string& a, const std::string& b) = 0;
};
// Walks `model` from the value `input` (the pixels); returns the output value's name.
std::string walk_quantized_backbone(torch::nn::Module& model, const LayerTable& table, BackboneWalker& w,
                                    const std::string& input);

}  // namespace sq
