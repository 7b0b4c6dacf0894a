// Per-tensor activation quantizer (SPEC section 5):
//   unsigned (after ReLU, which it replaces): q = clamp(round(x/s), 0, 2^b - 1);
//   signed (the shared block quantizers):     q = clamp(round(x/s), -2^(b-1), 2^(b-1) - 1).
// The scale is learned (LSQ gradient, STE to x) and initialized by calibration from the
// 99.999th percentile (of x, or |x| when signed) averaged over the first calibration
// batches; or fixed (the input quantizer, 1/255 for 8-bit pixels).
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>

#include "quant/fake_quant.h"

namespace sq {

struct ActQuantOptions {
  int bits = 8;
  bool is_signed = false;
  bool learned = true;       // false: a fixed scale (buffer)
  double init_scale = 0;     // 0: range / qmax with range 6 (ReLU6's) unsigned, 4 signed
  double percentile = 99.999;
};

class ActQuantizerImpl : public torch::nn::Module {
 public:
  explicit ActQuantizerImpl(const ActQuantOptions& options);
  torch::Tensor forward(const torch::Tensor& x);

  // Calibration: while on, forward passes the float (ReLU'd when unsigned) value and
  // records its percentile; finishing sets the scale from the mean. Returns false when
  // the quantizer saw no data (its scale is then unchanged).
  void start_calibration();
  bool finish_calibration();

  double scale_value() const;
  torch::Tensor scale_tensor() const { return scale_; }
  IntRange range() const { return int_range(options_.bits, options_.is_signed, false); }
  const ActQuantOptions& options() const { return options_; }

 private:
  ActQuantOptions options_;
  torch::Tensor scale_;  // 0-dim: parameter "scale" (learned) or buffer "scale" (fixed)
  bool calibrating_ = false;
  double calib_sum_ = 0;
  int calib_count_ = 0;
};
TORCH_MODULE(ActQuantizer);

}  // namespace sq
