#include "models/ursonet.h"

#include <torch/torch.h>

#include "util/error.h"

namespace sq {

MobileURSONetImpl::MobileURSONetImpl(const ModelConfig& config)
    : MobileURSONetImpl(config, float_backbone_parts(), std::any()) {}

MobileURSONetImpl::MobileURSONetImpl(const ModelConfig& config, const BackboneParts& parts, std::any variant)
    : config_(config), table_(LayerTable::build(config)), variant_(std::move(variant)) {
  features = register_module("features", build_backbone(table_, parts));
  const int c = table_.feature_channels();
  const int n = config_.ori_bins;
  pos = register_module("pos", torch::nn::Sequential(torch::nn::Linear(c, 3)));
  ori = register_module("ori", torch::nn::Sequential(torch::nn::Dropout(config_.dropout),
                                                     torch::nn::Linear(c, n * n * n)));

  // torchvision's initialization; the heads' Linear layers as torchvision's classifier.
  init_backbone_weights(*this, table_);
  torch::NoGradGuard no_grad;
  for (auto* head : {&pos, &ori}) {
    for (auto& p : (*head)->named_parameters()) {
      if (p.key().size() >= 6 && p.key().compare(p.key().size() - 6, 6, "weight") == 0)
        torch::nn::init::normal_(p.value(), 0.0, 0.01);
      else
        torch::nn::init::zeros_(p.value());
    }
  }
}

torch::Tensor MobileURSONetImpl::backbone(const torch::Tensor& x) {
  SQ_CHECK(x.dim() == 4 && x.size(1) == 3,
           "Mobile-URSONet expects input [batch, 3, H, W], got " << x.sizes());
  return features->forward(x);
}

std::tuple<torch::Tensor, torch::Tensor> MobileURSONetImpl::forward(const torch::Tensor& x) {
  return heads(backbone(x));
}

std::tuple<torch::Tensor, torch::Tensor> MobileURSONetImpl::heads(const torch::Tensor& features_out) {
  auto f = torch::adaptive_avg_pool2d(features_out, {1, 1}).flatten(1);
  return {ori->forward(f), pos->forward(f)};
}

}  // namespace sq
