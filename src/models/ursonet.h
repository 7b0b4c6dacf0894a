// Mobile-URSONet: torchvision's MobileNetV2 `features` (same names, shapes, ReLU6),
// global average pooling, `pos` = Sequential(Linear(C, 3)) and
// `ori` = Sequential(Dropout(p), Linear(C, N^3)). forward returns (ori_logits, pos).
// With a (non-float) BitWidthConfig the backbone is the quantized twin
// (quant/quant_backbone.h) under the same names; the heads stay Float32.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>

#include <tuple>

#include "models/layer_table.h"
#include "models/model_config.h"
#include "quant/bitwidth_config.h"

namespace sq {

class MobileURSONetImpl : public torch::nn::Module {
 public:
  explicit MobileURSONetImpl(const ModelConfig& config);
  MobileURSONetImpl(const ModelConfig& config, const BitWidthConfig& bits);
  std::tuple<torch::Tensor, torch::Tensor> forward(const torch::Tensor& x);
  // Backbone only: [B, C, h, w] before pooling.
  torch::Tensor backbone(const torch::Tensor& x);
  // Global average pooling and the two heads over a backbone output.
  std::tuple<torch::Tensor, torch::Tensor> heads(const torch::Tensor& features_out);

  bool quantized() const { return !bits_.is_float(); }
  const BitWidthConfig& bits() const { return bits_; }

  const ModelConfig& config() const { return config_; }
  const LayerTable& table() const { return table_; }

  torch::nn::Sequential features{nullptr}, pos{nullptr}, ori{nullptr};

 private:
  ModelConfig config_;
  LayerTable table_;
  BitWidthConfig bits_;
};
TORCH_MODULE(MobileURSONet);

}  // namespace sq
