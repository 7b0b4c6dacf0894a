#include "quant/act_quantizer.h"

#include <torch/torch.h>

#include <cmath>

#include "quant/code_trace.h"
#include "util/error.h"

namespace sq {

namespace {
constexpr double kMinScale = 1e-8;
}

ActQuantizerImpl::ActQuantizerImpl(const ActQuantOptions& options) : options_(options) {
  SQ_CHECK(options.bits >= 2 && options.bits <= 8, "activation bits " << options.bits << " not in 2..8");
  const double init = options.init_scale > 0 ? options.init_scale
                                             : (options.is_signed ? 4.0 : 6.0) / static_cast<double>(range().qmax);
  auto s = torch::full({}, init);
  scale_ = options.learned ? register_parameter("scale", s) : register_buffer("scale", s);
}

double ActQuantizerImpl::scale_value() const { return scale_.clamp_min(kMinScale).item<double>(); }

torch::Tensor ActQuantizerImpl::forward(const torch::Tensor& x) {
  if (calibrating_) {
    torch::NoGradGuard no_grad;
    const auto y = options_.is_signed ? x : torch::relu(x);
    calib_sum_ += percentile(options_.is_signed ? y.abs() : y, options_.percentile);
    ++calib_count_;
    return y;
  }
  auto s = scale_.clamp_min(kMinScale);
  if (options_.learned && x.dim() > 0 && x.numel() > 0) {
    const double per_sample = static_cast<double>(x.numel()) / static_cast<double>(x.size(0));
    s = scale_gradient(s, 1.0 / std::sqrt(per_sample * static_cast<double>(range().qmax)));
  }
  auto y = fake_quant_per_tensor(x, s, range());
  if (ActQuantRecorder* r = ActQuantRecorder::current()) r->record(*this, y, scale_value());
  return y;
}

void ActQuantizerImpl::start_calibration() {
  calibrating_ = true;
  calib_sum_ = 0;
  calib_count_ = 0;
}

bool ActQuantizerImpl::finish_calibration() {
  calibrating_ = false;
  if (calib_count_ == 0 || !options_.learned) return false;
  const double p = calib_sum_ / calib_count_;
  if (!(p > 0)) return false;  // a dead tensor keeps its default scale
  torch::NoGradGuard no_grad;
  scale_.fill_(p / static_cast<double>(range().qmax));
  return true;
}

}  // namespace sq
