// One layer's batch norm, input and weight scales and the next quantizer as one
// monotone per-channel map of the integer accumulator:
//   out_c = clamp(round((acc * a_c + b_c) / out_scale), range),
// in float64 with exactly this order of operations and no fused multiply-add (this
// file's .cpp is compiled with -ffp-contract=off). This is the definition of a
// quantized layer's output codes: the exact evaluation (quant/exact_evaluator.h) applies
// it, export turns it into MultiThreshold thresholds (export/ir/thresholds.h) by bisection
// on apply_one, and both therefore agree on every integer accumulator.
//
// Rounding, everywhere in spacequant (fake quantizers, this requantizer, the input
// quantizer, threshold bisection): round half to even (IEEE 754 roundTiesToEven, the
// default rounding mode; std::nearbyint, torch::round, and the 1.5 * 2^23 trick of
// quant/fake_quant.h all implement it).
#pragma once

#include <cstdint>
#include <vector>

#include "quant/int_range.h"

namespace sq {

struct Requantizer {
  std::vector<double> a, b;  // one per channel
  double out_scale = 1;
  IntRange range;

  int64_t apply_one(int c, double acc) const;
  int channels() const { return static_cast<int>(a.size()); }
};

// conv (weight scale s_w,c, input scale s_in) -> batch norm as a requantizer's a and b:
//   a_c = s_w,c s_in gamma_c / sqrt(var_c + eps),  b_c = beta_c - mean_c gamma_c / sqrt(var_c + eps).
// out_scale and range are the next quantizer's; the caller sets them.
Requantizer batchnorm_requantizer(const std::vector<double>& weight_scale, double input_scale,
                                  const std::vector<double>& gamma, const std::vector<double>& beta,
                                  const std::vector<double>& mean, const std::vector<double>& var, double eps);

// The requantizer's inner loop over `pixels` channels-last vectors of `channels`
// accumulators (float32 or float64 integers) into float32 codes, vectorized across
// channels (AVX2 where the CPU has it); `out` may alias `acc`. Two forms:
//   divide = true:  clamp(nearbyint((acc * m_c + n_c) / s), lo, hi) with m = a, n = b:
//                   apply_one's operations, bit for bit;
//   divide = false: clamp(nearbyint(acc * m_c + n_c), lo, hi) with m = a / s, n = b / s:
//                   no division; the fast integer engine uses it only where it proved
//                   it equal to the thresholds.
void requantize_channels_last(const float* acc, float* out, int64_t pixels, int64_t channels, const double* m,
                              const double* n, double s, double lo, double hi, bool divide);
void requantize_channels_last(const double* acc, float* out, int64_t pixels, int64_t channels, const double* m,
                              const double* n, double s, double lo, double hi, bool divide);

}  // namespace sq
