#include "quant/requantizer.h"

#include <algorithm>
#include <cmath>

#include "util/error.h"
#include "util/simd.h"

namespace sq {

namespace {

template <bool Divide, class T>
SQ_VECTORIZED void requantize_values(const T* acc, float* out, int64_t pixels, int64_t channels, const double* m,
                                     const double* n, double s, double lo, double hi) {
  for (int64_t p = 0; p < pixels; ++p, acc += channels, out += channels) {
    for (int64_t c = 0; c < channels; ++c) {
      const double affine = static_cast<double>(acc[c]) * m[c] + n[c];
      const double v = std::nearbyint(Divide ? affine / s : affine);
      out[c] = static_cast<float>(std::min(std::max(v, lo), hi));
    }
  }
}

template <class T>
void dispatch(const T* acc, float* out, int64_t pixels, int64_t channels, const double* m, const double* n, double s,
              double lo, double hi, bool divide) {
  if (divide)
    requantize_values<true>(acc, out, pixels, channels, m, n, s, lo, hi);
  else
    requantize_values<false>(acc, out, pixels, channels, m, n, s, lo, hi);
}

}  // namespace

int64_t Requantizer::apply_one(int c, double acc) const {
  const double v = std::nearbyint((acc * a.at(c) + b.at(c)) / out_scale);
  return static_cast<int64_t>(std::min<double>(std::max<double>(v, range.qmin), range.qmax));
}

Requantizer batchnorm_requantizer(const std::vector<double>& weight_scale, double input_scale,
                                  const std::vector<double>& gamma, const std::vector<double>& beta,
                                  const std::vector<double>& mean, const std::vector<double>& var, double eps) {
  const size_t channels = weight_scale.size();
  SQ_CHECK(gamma.size() == channels && beta.size() == channels && mean.size() == channels && var.size() == channels,
           "requantizer: " << channels << " weight scales but batch norm of " << gamma.size() << " channels");
  Requantizer r;
  for (size_t c = 0; c < channels; ++c) {
    const double inv_std = gamma[c] / std::sqrt(var[c] + eps);
    r.a.push_back(weight_scale[c] * input_scale * inv_std);
    r.b.push_back(beta[c] - mean[c] * inv_std);
  }
  return r;
}

void requantize_channels_last(const float* acc, float* out, int64_t pixels, int64_t channels, const double* m,
                              const double* n, double s, double lo, double hi, bool divide) {
  dispatch(acc, out, pixels, channels, m, n, s, lo, hi, divide);
}

void requantize_channels_last(const double* acc, float* out, int64_t pixels, int64_t channels, const double* m,
                              const double* n, double s, double lo, double hi, bool divide) {
  dispatch(acc, out, pixels, channels, m, n, s, lo, hi, divide);
}

}  // namespace sq
