#include "models/backbone.h"

#include <torch/torch.h>

#include "util/error.h"

namespace sq {

torch::Tensor ConvNormActImpl::forward(torch::Tensor x) {
  return SequentialImpl::forward<torch::Tensor>(std::move(x));
}

InvertedResidualImpl::InvertedResidualImpl(torch::nn::Sequential conv_, bool residual_)
    : conv(register_module("conv", std::move(conv_))), residual(residual_) {}

torch::Tensor InvertedResidualImpl::forward(const torch::Tensor& x) {
  auto y = conv->forward(x);
  return residual ? x + y : y;
}

bool BlockLayers::is_inverted_residual() const {
  return !layers.empty() && layers.front()->role != LayerRole::First &&
         layers.front()->role != LayerRole::Last;
}

std::vector<BlockLayers> group_blocks(const LayerTable& table) {
  std::vector<BlockLayers> blocks;
  for (const auto& l : table.layers()) {
    if (blocks.empty() || blocks.back().block != l.block) blocks.push_back({l.block, {}});
    blocks.back().layers.push_back(&l);
  }
  return blocks;
}

BackboneParts float_backbone_parts() {
  BackboneParts p;
  p.conv = [](const LayerInfo& l) {
    return torch::nn::AnyModule(torch::nn::Conv2d(torch::nn::Conv2dOptions(l.cin, l.cout, l.k)
                                                      .stride(l.stride)
                                                      .padding(l.k / 2)
                                                      .groups(l.groups)
                                                      .bias(false)));
  };
  p.norm = [](const LayerInfo& l) {
    return torch::nn::AnyModule(
        torch::nn::BatchNorm2d(torch::nn::BatchNorm2dOptions(l.cout).eps(1e-5).momentum(0.1)));
  };
  p.act = [](const LayerInfo&) { return torch::nn::AnyModule(torch::nn::ReLU6()); };
  p.block = [](const BlockLayers& b, torch::nn::Sequential conv) {
    return torch::nn::AnyModule(InvertedResidual(std::move(conv), b.residual()));
  };
  return p;
}

namespace {

ConvNormAct conv_norm_act(const LayerInfo& l, const BackboneParts& parts) {
  ConvNormAct s;
  s->push_back(parts.conv(l));
  s->push_back(parts.norm(l));
  s->push_back(parts.act(l));
  return s;
}

}  // namespace

torch::nn::Sequential build_backbone(const LayerTable& table, const BackboneParts& parts) {
  torch::nn::Sequential features;
  for (const auto& b : group_blocks(table)) {
    SQ_CHECK(b.block == static_cast<int>(features->size()),
             "layer table: block " << b.block << " out of order");
    if (!b.is_inverted_residual()) {
      SQ_CHECK(b.layers.size() == 1, "layer table: block " << b.block << " should hold one conv");
      features->push_back(conv_norm_act(*b.layers[0], parts));
      continue;
    }
    torch::nn::Sequential conv;
    for (const LayerInfo* l : b.layers) {
      if (l->role == LayerRole::Project) {
        conv->push_back(parts.conv(*l));  // linear bottleneck: conv, then its BN, no act
        conv->push_back(parts.norm(*l));
      } else {
        conv->push_back(conv_norm_act(*l, parts));
      }
    }
    features->push_back(parts.block(b, std::move(conv)));
  }

  // The table's names are the only place names are written; check the tree matches them.
  const auto params = features->named_parameters();
  for (const auto& l : table.layers()) {
    for (const std::string& name : {l.name + ".weight", l.bn_name + ".weight"}) {
      const std::string local = name.substr(std::string("features.").size());
      SQ_CHECK(params.contains(local), "backbone builder: '" << name
                                                             << "' from the layer table is not a "
                                                                "parameter of the built module");
    }
  }
  return features;
}

void init_backbone_weights(torch::nn::Module& module, const LayerTable& table,
                           const std::string& strip_prefix) {
  torch::NoGradGuard no_grad;
  auto params = module.named_parameters();
  auto get = [&](const std::string& name) -> torch::Tensor& {
    SQ_CHECK(name.compare(0, strip_prefix.size(), strip_prefix) == 0,
             "init: '" << name << "' does not start with '" << strip_prefix << "'");
    const std::string local = name.substr(strip_prefix.size());
    auto* t = params.find(local);
    SQ_CHECK(t != nullptr, "init: the module has no parameter '" << local << "'");
    return *t;
  };
  for (const auto& l : table.layers()) {
    torch::nn::init::kaiming_normal_(get(l.name + ".weight"), 0.0, torch::kFanOut);
    get(l.bn_name + ".weight").fill_(1.0);
    get(l.bn_name + ".bias").zero_();
  }
}

}  // namespace sq
