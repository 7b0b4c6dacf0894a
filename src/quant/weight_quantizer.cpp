#include "quant/weight_quantizer.h"

#include <torch/torch.h>

#include <cmath>

#include "util/error.h"

namespace sq {

namespace {

// max|w_c| or mean|w_c| over all but the first dimension.
torch::Tensor per_channel_abs(const torch::Tensor& w, bool mean) {
  const auto a = w.abs().flatten(1);
  return mean ? a.mean(1) : std::get<0>(a.max(1));
}

constexpr double kMinScale = 1e-12;  // an all-zero channel quantizes to 0, not NaN

}  // namespace

WeightQuantizerImpl::WeightQuantizerImpl(const WeightQuantOptions& options, int64_t channels)
    : options_(options) {
  SQ_CHECK(options.bits >= 1 && options.bits <= 8, "weight bits " << options.bits << " not in 1..8");
  if (options.bits >= 2 && options.scale == WeightScaleMode::Learned)
    learned_ = register_parameter("scale", torch::zeros({channels}));
}

IntRange WeightQuantizerImpl::range() const {
  return binarized() ? IntRange{-1, 1} : int_range(options_.bits, true, true);
}

torch::Tensor WeightQuantizerImpl::scale(const torch::Tensor& w) {
  if (binarized()) {
    if (options_.binary == BinaryScaleMode::Const)
      return torch::full({w.size(0)}, options_.const_scale, w.options().requires_grad(false));
    return per_channel_abs(w, true).clamp_min(kMinScale);
  }
  const auto stats = per_channel_abs(w, false).clamp_min(kMinScale) / static_cast<double>(range().qmax);
  if (!learned_.defined()) return stats;
  if (!learned_checked_) {
    // First use after construction: a fresh learned scale starts from the stats; one
    // loaded from a checkpoint is kept.
    torch::NoGradGuard no_grad;
    if (learned_.abs().max().item<double>() == 0.0) learned_.copy_(stats.detach());
    learned_checked_ = true;
  }
  // LSQ gradient scale over the weights of one channel.
  const double per_channel = static_cast<double>(w.numel()) / static_cast<double>(w.size(0));
  return scale_gradient(learned_.clamp_min(kMinScale), 1.0 / std::sqrt(per_channel * range().qmax));
}

torch::Tensor WeightQuantizerImpl::forward(const torch::Tensor& w) {
  if (!binarized() && !learned_.defined()) return fake_quant_per_channel_stats(w, range(), kMinScale);
  const auto s = scale(w);
  return binarized() ? binarize_per_channel(w, s) : fake_quant_per_channel(w, s, range());
}

torch::Tensor WeightQuantizerImpl::codes(const torch::Tensor& w) {
  torch::NoGradGuard no_grad;
  return binarized() ? binary_codes(w) : quant_codes_per_channel(w, scale(w), range());
}

}  // namespace sq
