// Mobile-URSONet: torchvision's MobileNetV2 `features` (same names, shapes, ReLU6),
// global average pooling, `pos` = Sequential(Linear(C, 3)) and
// `ori` = Sequential(Dropout(p), Linear(C, N^3)). forward returns (ori_logits, pos).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>

#include <tuple>

#include "models/layer_table.h"
#include "models/model_config.h"

namespace sq {

class MobileURSONetImpl : public torch::nn::Module {
 public:
  explicit MobileURSONetImpl(const ModelConfig& config);
  std::tuple<torch::Tensor, torch::Tensor> forward(const torch::Tensor& x);
  // Backbone only: [B, C, h, w] before pooling.
  torch::Tensor backbone(const torch::Tensor& x);

  const ModelConfig& config() const { return config_; }
  const LayerTable& table() const { return table_; }

  torch::nn::Sequential features{nullptr}, pos{nullptr}, ori{nullptr};

 private:
  ModelConfig config_;
  LayerTable table_;
};
TORCH_MODULE(MobileURSONet);

}  // namespace sq
