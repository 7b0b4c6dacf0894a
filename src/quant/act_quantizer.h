// Per-tensor activation quantizer (docs/quantization.md):
//   unsigned (after ReLU, which it replaces): q = clamp(round(x/s), 0, 2^b - 1);
//   signed (the shared block quantizers):     q = clamp(round(x/s), -2^(b-1), 2^(b-1) - 1).
// The scale is learned (LSQ gradient, STE to x) and initialized by calibration over the
// first batches, or fixed (the input quantizer, 1/255 for 8-bit pixels). A learned scale
// is held in the log domain, s = float32(exp(u)) with u a float64 parameter "log_scale",
// so no step can take it through zero; its gradient is scaled so that a small step moves
// s as LSQ's step on s itself would (docs/quantization.md, "Learned scales"). Calibration:
//   mse         (default) the scale of least squared quantization error summed over the
//               calibration batches, among 40 scales p * k / 40 / qmax (k = 1..40, p the
//               first batch's 99.999th percentile of x, |x| when signed). At 4 bits a
//               percentile scale spends the range on outliers and rounds the bulk to 0.
//   percentile  the 99.999th percentile averaged over the batches, / qmax.
#pragma once

#include <torch/nn/module.h>
#include <torch/nn/pimpl.h>

#include <string>
#include <vector>

#include "quant/fake_quant.h"

namespace sq {

enum class Calibration { Mse, Percentile };
// "mse", "percentile"; errors name the value.
Calibration parse_calibration(const std::string& text);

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
  void start_calibration(Calibration how = Calibration::Mse);
  bool finish_calibration();

  // The scale the forward uses (float32), and setting it (a learned one through its log).
  double scale_value() const;
  torch::Tensor scale_tensor() const;
  void set_scale(double scale);
  IntRange range() const { return int_range(options_.bits, options_.is_signed, false); }
  const ActQuantOptions& options() const { return options_; }

 private:
  ActQuantOptions options_;
  torch::Tensor log_scale_;  // 0-dim float64 parameter "log_scale" (learned)
  torch::Tensor scale_;      // 0-dim float32 buffer "scale" (fixed)
  bool calibrating_ = false;
  Calibration calibration_ = Calibration::Mse;
  double calib_sum_ = 0;
  int calib_count_ = 0;
  std::vector<double> candidates_, errors_;  // mse: candidate scales, summed squared errors
};
TORCH_MODULE(ActQuantizer);

}  // namespace sq
