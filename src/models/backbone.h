// Builds MobileNetV2's `features` from the LayerTable with torchvision's module tree, so
// that parameter and buffer names are the table's names (features.N.0 conv / .1 batch
// norm / .2 activation; InvertedResidual blocks with a `conv` Sequential child).
//
// What a layer is made of comes from BackboneParts: the float model uses
// float_backbone_parts() (Conv2d, BatchNorm2d, ReLU6); a quantized twin swaps in its
// own conv / activation / block modules and keeps the names, the order and this builder.
#pragma once

#include <torch/nn/cloneable.h>
#include <torch/nn/module.h>
#include <torch/nn/options/batchnorm.h>
#include <torch/nn/modules/container/any.h>
#include <torch/nn/modules/container/sequential.h>

#include <functional>
#include <vector>

#include "models/cross_process.h"
#include "models/layer_table.h"

namespace sq {

// torchvision's Conv2dNormActivation: a Sequential (conv, norm, act as children 0, 1, 2)
// with a plain forward, so that it can sit inside another Sequential.
class ConvNormActImpl : public torch::nn::SequentialImpl {
 public:
  using SequentialImpl::SequentialImpl;
  torch::Tensor forward(torch::Tensor x);
};
TORCH_MODULE(ConvNormAct);

// One inverted residual block: forward(x) = conv(x) + x when `residual`, else conv(x).
class InvertedResidualImpl : public torch::nn::Module {
 public:
  InvertedResidualImpl(torch::nn::Sequential conv, bool residual);
  torch::Tensor forward(const torch::Tensor& x);

  torch::nn::Sequential conv{nullptr};
  bool residual = false;
};
TORCH_MODULE(InvertedResidual);

// The backbone's batch norm: torch's BatchNorm2d (the same parameters, buffers, names,
// options and arithmetic: weight, bias, running_mean, running_var, num_batches_tracked)
// whose training statistics can span the processes of a data-parallel job, as PyTorch's
// SyncBatchNorm: with `sync` set, mean and biased variance over the global batch (sums in
// float64) and the running variance unbiased over the global count. Its own class
// because Debian's libtorch does not export what a subclass of BatchNorm2dImpl needs.
class SyncableBatchNorm2dImpl : public torch::nn::Cloneable<SyncableBatchNorm2dImpl> {
 public:
  explicit SyncableBatchNorm2dImpl(const torch::nn::BatchNorm2dOptions& options);
  void reset() override;
  void reset_running_stats();
  torch::Tensor forward(const torch::Tensor& x);
  void pretty_print(std::ostream& stream) const override;

  torch::nn::BatchNorm2dOptions options;
  torch::Tensor weight, bias, running_mean, running_var, num_batches_tracked;
  CrossProcessSum sync;
};
TORCH_MODULE(SyncableBatchNorm2d);
// Sets (or clears, with an empty function) `sync` on every such batch norm; returns how many.
int set_batch_norm_sync(torch::nn::Module& module, const CrossProcessSum& sum);

// The layers of features.<block>, in forward order (pointers into the LayerTable).
struct BlockLayers {
  int block = 0;
  std::vector<const LayerInfo*> layers;
  bool residual() const { return !layers.empty() && layers.back()->residual_out; }
  bool is_inverted_residual() const;  // blocks 1..17 (not the first or last conv)
};
std::vector<BlockLayers> group_blocks(const LayerTable& table);

struct BackboneParts {
  using LayerFn = std::function<torch::nn::AnyModule(const LayerInfo&)>;
  // The convolution (cin -> cout, k, stride, padding k/2, groups, no bias).
  LayerFn conv;
  // Its batch norm (eps 1e-5, momentum 0.1).
  LayerFn norm;
  // The activation after the batch norm; not called for project convs (linear bottleneck).
  LayerFn act;
  // Wraps the `conv` Sequential of an inverted residual block into the block module.
  std::function<torch::nn::AnyModule(const BlockLayers&, torch::nn::Sequential)> block;
};

// Conv2d / BatchNorm2d (SyncableBatchNorm2d) / ReLU6 / InvertedResidual, as torchvision.
BackboneParts float_backbone_parts();

// features = Sequential(ConvBNAct, InvertedResidual x17, ConvBNAct). Checks that every
// layer's conv and batch norm ended up under the table's names.
torch::nn::Sequential build_backbone(const LayerTable& table, const BackboneParts& parts);

// torchvision's initialization, by name from the table: conv weights kaiming normal
// (fan_out), batch norm weight 1 / bias 0. `module`'s parameter names are the table's
// names less `strip_prefix` ("" for the whole model, "features." for the backbone alone).
void init_backbone_weights(torch::nn::Module& module, const LayerTable& table,
                           const std::string& strip_prefix = "");

}  // namespace sq
