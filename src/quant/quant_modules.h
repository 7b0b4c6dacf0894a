// The quantized twin of the MobileNetV2 backbone (docs/quantization.md), built by the same
// build_backbone() from the same LayerTable, with these parts:
//   conv  -> QuantConv2d (weight quantizer; features.0.0 also quantizes the input
//            pixels, features.18.0 its input with the last shared signed quantizer);
//   norm  -> BatchNorm2d, kept as its own layer (export folds it into thresholds);
//   act   -> ActQuantizer, unsigned: ReLU and the quantizer in one (ReLU, not ReLU6);
//   block -> QuantInvertedResidual with the block's shared signed quantizer.
// Names stay torchvision's (features.N.0.weight...), so Float32 weights load as they are;
// the quantizers add "...scale" entries.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>

#include <vector>

#include "models/backbone.h"
#include "models/state_dict.h"
#include "quant/act_quantizer.h"
#include "quant/bitwidth_config.h"
#include "quant/weight_quantizer.h"

namespace sq {

class QuantConv2dImpl : public torch::nn::Module {
 public:
  QuantConv2dImpl(const LayerInfo& layer, const WeightQuantOptions& wq, ActQuantizer input_quant = nullptr);
  torch::Tensor forward(torch::Tensor x);

  torch::Tensor weight;  // [cout, cin / groups, k, k], float
  WeightQuantizer weight_quant{nullptr};
  ActQuantizer input_quant{nullptr};  // only on the first and the last conv
  int64_t stride = 1, padding = 0, groups = 1;
};
TORCH_MODULE(QuantConv2d);

// FPGA-SpacePose's block: the shared quantizer quantizes the block input and, with a
// residual, the projection output too, so the add is an integer add on one scale.
// Without a residual the projection output goes on in float to the next quantizer.
class QuantInvertedResidualImpl : public torch::nn::Module {
 public:
  QuantInvertedResidualImpl(torch::nn::Sequential conv, bool residual, ActQuantizer shared);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::Sequential conv{nullptr};
  ActQuantizer shared_quant{nullptr};
  bool residual = false;
};
TORCH_MODULE(QuantInvertedResidual);

BackboneParts quant_backbone_parts(const BitWidthConfig& bits);

// Every activation quantizer of a module tree, in registration order.
std::vector<ActQuantizer> act_quantizers(torch::nn::Module& module);
void start_calibration(torch::nn::Module& module, Calibration how = Calibration::Mse);
// Returns how many quantizers got a calibrated scale.
int finish_calibration(torch::nn::Module& module);

// True for the parameter / buffer names that quantizers add (absent from Float32 models).
bool is_quantizer_state(const std::string& name);

// A state dict written before the log-domain activation scales holds a learned one as
// the raw float32 "X.scale" where `model` has "X.log_scale": each becomes log(scale) in
// float64 (exp of it rounds back to the same float32 scale). Returns the raw entries it
// replaced; errors name a raw scale that is not above 0 or not finite.
StateDict convert_raw_act_scales(torch::nn::Module& model, StateDict& sd);

}  // namespace sq
