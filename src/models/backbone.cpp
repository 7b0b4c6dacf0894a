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

SyncableBatchNorm2dImpl::SyncableBatchNorm2dImpl(const torch::nn::BatchNorm2dOptions& options_)
    : options(options_) {
  reset();
}

void SyncableBatchNorm2dImpl::reset() {
  SQ_CHECK(options.affine() && options.track_running_stats(), "batch norm: affine with running statistics only");
  const int64_t c = options.num_features();
  weight = register_parameter("weight", torch::ones({c}));
  bias = register_parameter("bias", torch::zeros({c}));
  running_mean = register_buffer("running_mean", torch::zeros({c}));
  running_var = register_buffer("running_var", torch::ones({c}));
  num_batches_tracked = register_buffer("num_batches_tracked", torch::tensor(0, torch::kLong));
}

void SyncableBatchNorm2dImpl::reset_running_stats() {
  torch::NoGradGuard g;
  running_mean.zero_();
  running_var.fill_(1);
  num_batches_tracked.zero_();
}

void SyncableBatchNorm2dImpl::pretty_print(std::ostream& stream) const {
  stream << "sq::SyncableBatchNorm2d(" << options.num_features() << ", eps=" << options.eps() << ")";
}

torch::Tensor SyncableBatchNorm2dImpl::forward(const torch::Tensor& x) {
  if (!sync || !is_training()) {
    // torch's BatchNorm2d: momentum, or the cumulative average when it is unset.
    double factor = 0.0;
    if (is_training()) {
      num_batches_tracked.add_(1);
      factor = options.momentum() ? *options.momentum() : 1.0 / num_batches_tracked.item<double>();
    }
    return torch::batch_norm(x, weight, bias, running_mean, running_var, is_training(), factor, options.eps(), true);
  }
  SQ_CHECK(x.dim() == 4, "batch norm: expected a [N, C, H, W] input, got " << x.sizes());
  const int64_t c = x.size(1);
  const auto xd = x.to(torch::kFloat64);
  const auto local = torch::cat({xd.sum({0, 2, 3}), (xd * xd).sum({0, 2, 3}),
                                 torch::full({1}, static_cast<double>(x.numel() / c), xd.options())});
  const auto global = sync(local);
  const double n = global[2 * c].item<double>();
  SQ_CHECK(n > 1, "batch norm: " << n << " values per channel over all processes; need more than 1");
  const auto mean = global.slice(0, 0, c) / n;
  const auto var = (global.slice(0, c, 2 * c) / n - mean * mean).clamp_min(0);
  {
    torch::NoGradGuard g;
    const double m = options.momentum() ? *options.momentum() : 1.0 / (num_batches_tracked.item<double>() + 1);
    running_mean.mul_(1 - m).add_(mean.detach().to(running_mean.dtype()), m);
    running_var.mul_(1 - m).add_((var.detach() * (n / (n - 1))).to(running_var.dtype()), m);
    num_batches_tracked.add_(1);
  }
  const auto shape = std::vector<int64_t>{1, c, 1, 1};
  const auto normalized = ((xd - mean.view(shape)) * (var + options.eps()).rsqrt().view(shape)).to(x.dtype());
  return normalized * weight.view(shape) + bias.view(shape);
}

int set_batch_norm_sync(torch::nn::Module& module, const CrossProcessSum& sum) {
  int n = 0;
  for (const auto& m : module.modules(/*include_self=*/true))
    if (auto* bn = dynamic_cast<SyncableBatchNorm2dImpl*>(m.get())) {
      bn->sync = sum;
      ++n;
    }
  return n;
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
        SyncableBatchNorm2d(torch::nn::BatchNorm2dOptions(l.cout).eps(1e-5).momentum(0.1)));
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
