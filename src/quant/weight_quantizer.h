// Per-output-channel symmetric weight quantizer (docs/quantization.md), as Brevitas':
//   b >= 2: s_c = max|w_c| / (2^(b-1) - 1) (mode `stats`, recomputed every step, the
//           gradient flows through the max as in Brevitas) or a learned s_c (mode
//           `learned`, initialized from the stats, LSQ gradient); narrow range, zero point 0.
//   b = 1:  binarized, w^ = s_c sign(w), sign(0) = +1, s_c = mean|w_c| (`mean`) or a
//           constant (`const`, Brevitas' 0.1).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>

#include <string>

#include "quant/bitwidth_config.h"
#include "quant/fake_quant.h"

namespace sq {

struct WeightQuantOptions {
  int bits = 8;
  WeightScaleMode scale = WeightScaleMode::Stats;
  BinaryScaleMode binary = BinaryScaleMode::Mean;
  double const_scale = 0.1;
};

class WeightQuantizerImpl : public torch::nn::Module {
 public:
  WeightQuantizerImpl(const WeightQuantOptions& options, int64_t channels);

  torch::Tensor forward(const torch::Tensor& w);  // w^ = codes * scale
  torch::Tensor scale(const torch::Tensor& w);    // [C]
  torch::Tensor codes(const torch::Tensor& w);    // integer codes (+-1 when binarized)

  int bits() const { return options_.bits; }
  bool binarized() const { return options_.bits == 1; }
  IntRange range() const;  // narrow signed range; {-1, 1} when binarized
  const WeightQuantOptions& options() const { return options_; }

 private:
  WeightQuantOptions options_;
  torch::Tensor learned_;  // [C] "scale", only in learned mode (0 = not yet initialized)
  bool learned_checked_ = false;
};
TORCH_MODULE(WeightQuantizer);

}  // namespace sq
