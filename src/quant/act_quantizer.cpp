#include "quant/act_quantizer.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "quant/code_trace.h"
#include "util/error.h"

namespace sq {

namespace {
constexpr double kMinScale = 1e-8;
constexpr int kMseCandidates = 40;
constexpr int64_t kMseSamples = 1 << 18;  // values per batch the error is measured on
}

Calibration parse_calibration(const std::string& text) {
  if (text == "mse") return Calibration::Mse;
  if (text == "percentile") return Calibration::Percentile;
  SQ_FAIL("--calibration '" << text << "': allowed: mse (least squared error scale), percentile (99.999th)");
}

ActQuantizerImpl::ActQuantizerImpl(const ActQuantOptions& options) : options_(options) {
  SQ_CHECK(options.bits >= 2 && options.bits <= 8, "activation bits " << options.bits << " not in 2..8");
  const double init = options.init_scale > 0 ? options.init_scale
                                             : (options.is_signed ? 4.0 : 6.0) / static_cast<double>(range().qmax);
  if (options.learned)
    log_scale_ = register_parameter("log_scale", torch::full({}, std::log(init), torch::kFloat64));
  else
    scale_ = register_buffer("scale", torch::full({}, init));
}

torch::Tensor ActQuantizerImpl::scale_tensor() const {
  return options_.learned ? torch::exp(log_scale_).to(torch::kFloat32) : scale_;
}

double ActQuantizerImpl::scale_value() const { return scale_tensor().clamp_min(kMinScale).item<double>(); }

void ActQuantizerImpl::set_scale(double scale) {
  SQ_CHECK(scale > 0 && std::isfinite(scale), "activation scale " << scale << " must be finite and above 0");
  torch::NoGradGuard no_grad;
  if (options_.learned)
    log_scale_.fill_(std::log(scale));
  else
    scale_.fill_(scale);
}

torch::Tensor ActQuantizerImpl::forward(const torch::Tensor& x) {
  if (calibrating_) {
    torch::NoGradGuard no_grad;
    const auto y = options_.is_signed ? x : torch::relu(x);
    const double p = percentile(options_.is_signed ? y.abs() : y, options_.percentile);
    calib_sum_ += p;
    ++calib_count_;
    if (calibration_ == Calibration::Mse) {
      if (candidates_.empty() && p > 0)
        for (int k = 1; k <= kMseCandidates; ++k) candidates_.push_back(p * k / kMseCandidates / range().qmax);
      // An evenly strided subset keeps the cost bounded on the large early feature maps.
      auto v = y.detach().flatten().to(torch::kFloat32);
      if (v.numel() > kMseSamples) v = v.slice(0, 0, v.numel(), v.numel() / kMseSamples);
      errors_.resize(candidates_.size(), 0.0);
      for (size_t k = 0; k < candidates_.size(); ++k) {
        const auto q = torch::round(v / candidates_[k]).clamp(range().qmin, range().qmax) * candidates_[k];
        errors_[k] += (q - v).pow(2).sum().item<double>();
      }
    }
    return y;
  }
  torch::Tensor s;
  if (options_.learned && x.dim() > 0 && x.numel() > 0) {
    // The value is exactly scale_tensor(); the gradient reaching u is g / s dL/ds (g:
    // LSQ's gradient scale, s of this step a constant), so SGD's step on u is
    // -lr g dL/ds / s and s exp(that) = s - lr g dL/ds to first order: LSQ's step on s,
    // but never through zero.
    const double per_sample = static_cast<double>(x.numel()) / static_cast<double>(x.size(0));
    const double g = 1.0 / std::sqrt(per_sample * static_cast<double>(range().qmax));
    const torch::Tensor value = scale_tensor().detach();
    const torch::Tensor zero_with_gradient = (log_scale_ - log_scale_.detach()) * (g / value.to(torch::kFloat64));
    s = (value + zero_with_gradient.to(torch::kFloat32)).clamp_min(kMinScale);
  } else {
    s = scale_tensor().clamp_min(kMinScale);
  }
  auto y = fake_quant_per_tensor(x, s, range());
  if (ActQuantRecorder* r = ActQuantRecorder::current()) r->record(*this, y, scale_value());
  return y;
}

void ActQuantizerImpl::start_calibration(Calibration how) {
  calibrating_ = true;
  calibration_ = how;
  calib_sum_ = 0;
  calib_count_ = 0;
  candidates_.clear();
  errors_.clear();
}

bool ActQuantizerImpl::finish_calibration() {
  calibrating_ = false;
  if (calib_count_ == 0 || !options_.learned) return false;
  const double p = calib_sum_ / calib_count_;
  if (!(p > 0)) return false;  // a dead tensor keeps its default scale
  double s = p / static_cast<double>(range().qmax);
  if (calibration_ == Calibration::Mse && !candidates_.empty())
    s = candidates_[std::min_element(errors_.begin(), errors_.end()) - errors_.begin()];
  set_scale(s);
  return true;
}

}  // namespace sq
