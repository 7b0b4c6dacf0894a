// Mobile-URSONet: torchvision's MobileNetV2 `features` (same names, shapes, ReLU6),
// global average pooling, `pos` = Sequential(Linear(C, 3)) and
// `ori` = Sequential(Dropout(p), Linear(C, N^3)). forward returns (ori_logits, pos).
// The backbone is built from BackboneParts (models/backbone.h): the float parts by
// default, or another set under the same names. The model knows nothing of what the
// other parts are: quantization wraps it (quant/quantized_ursonet.h builds the quantized
// twin and keeps its bit widths in the model's `variant`); the heads stay Float32.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>

#include <any>
#include <tuple>

#include "models/backbone.h"
#include "models/layer_table.h"
#include "models/model_config.h"

namespace sq {

class MobileURSONetImpl : public torch::nn::Module {
 public:
  explicit MobileURSONetImpl(const ModelConfig& config);  // Float32
  // The backbone from `parts`; `variant` is what the builder of those parts keeps with
  // the model (empty: the float parts).
  MobileURSONetImpl(const ModelConfig& config, const BackboneParts& parts, std::any variant);
  std::tuple<torch::Tensor, torch::Tensor> forward(const torch::Tensor& x);
  // Backbone only: [B, C, h, w] before pooling.
  torch::Tensor backbone(const torch::Tensor& x);
  // Global average pooling and the two heads over a backbone output.
  std::tuple<torch::Tensor, torch::Tensor> heads(const torch::Tensor& features_out);

  // Built from other parts than the float ones (for spacequant: quantized).
  bool quantized() const { return variant_.has_value(); }
  const std::any& variant() const { return variant_; }

  const ModelConfig& config() const { return config_; }
  const LayerTable& table() const { return table_; }

  torch::nn::Sequential features{nullptr}, pos{nullptr}, ori{nullptr};

 private:
  ModelConfig config_;
  LayerTable table_;
  std::any variant_;
};
TORCH_MODULE(MobileURSONet);

}  // namespace sq
