// Fake quantization primitives (docs/quantization.md), shared by every quantizer:
//   q = clamp(round(x / s), qmin, qmax), x^ = q s, round half to even.
// Gradients are the straight-through estimator with LSQ's scale gradient:
//   dx^/dx = 1 inside [qmin, qmax] (after x / s), 0 outside;
//   dx^/ds = q - x / s inside, the clamp bound outside.
#pragma once

#include <torch/types.h>

#include <cstdint>

#include "quant/int_range.h"

namespace sq {


// While one is alive on this thread, every fake quantizer below is built from plain
// libtorch ops with straight-through rounding: the same values and first derivatives as
// the fused kernels, and a backward that is itself differentiable, so Hessian-vector
// products by double backward see through the quantizers (sensitivity/methods.h). The
// fused kernels' backward is not differentiable.
class TwiceDifferentiableQuant {
 public:
  TwiceDifferentiableQuant();
  ~TwiceDifferentiableQuant();
  TwiceDifferentiableQuant(const TwiceDifferentiableQuant&) = delete;
  TwiceDifferentiableQuant& operator=(const TwiceDifferentiableQuant&) = delete;
  static bool active();

 private:
  bool previous_;
};

// Per-tensor fake quantization with a 0-dim `scale`. One fused pass forward and one
// backward (gradient to x and to the scale) for contiguous float32 CPU tensors; other
// tensors take the same math as plain libtorch ops.
torch::Tensor fake_quant_per_tensor(const torch::Tensor& x, const torch::Tensor& scale, IntRange range);

// Per-output-channel fake quantization of a weight [C, ...] with scale [C]
// (libtorch ops, autograd through the scale: weights are small).
torch::Tensor fake_quant_per_channel(const torch::Tensor& w, const torch::Tensor& scale, IntRange range);
// The same with Brevitas' stats scale s_c = max(max|w_c|, min_scale) / qmax (gradient
// through the max to the largest |w|), fused: one pass forward, one backward.
torch::Tensor fake_quant_per_channel_stats(const torch::Tensor& w, IntRange range, double min_scale);
// The integer codes of fake_quant_per_channel (no gradient), same arithmetic.
torch::Tensor quant_codes_per_channel(const torch::Tensor& w, const torch::Tensor& scale, IntRange range);

// Binarized weight: scale[c] * sign(w), sign(0) = +1; gradient straight through sign.
torch::Tensor binarize_per_channel(const torch::Tensor& w, const torch::Tensor& scale);
// sign(w) as +-1 codes (sign(0) = +1).
torch::Tensor binary_codes(const torch::Tensor& w);

// LSQ's gradient scaling: the value of `scale`, its gradient times `g` (LSQ uses
// g = 1 / sqrt(N Qp), N elements per sample, Qp the largest code), which keeps a learned
// scale's step in proportion to the scale whatever the tensor size.
torch::Tensor scale_gradient(const torch::Tensor& scale, double g);

// Reference percentile (linear interpolation, as numpy / torch.quantile) of all values.
double percentile(const torch::Tensor& x, double pct);

}  // namespace sq
