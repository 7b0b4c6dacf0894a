// A sum over every process of a data-parallel job that autograd sees through (forward
// sums the tensor over the ranks, backward sums the gradients): batch norm statistics
// of the global batch (--sync-bn) and the loss terms that are not per-image means.
// Provided by the trainer (train/distributed.h); empty = this process alone.
#pragma once

#include <torch/types.h>

#include <functional>

namespace sq {

using CrossProcessSum = std::function<torch::Tensor(const torch::Tensor&)>;

}  // namespace sq
