#include "quant/fake_quant.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "util/error.h"
#include "util/simd.h"

namespace sq {

IntRange int_range(int bits, bool is_signed, bool narrow) {
  SQ_CHECK(bits >= 1 && bits <= 16, "bit width " << bits << " is out of range (1..16)");
  if (!is_signed) return {0, (int64_t{1} << bits) - 1};
  const int64_t half = int64_t{1} << (bits - 1);
  return {narrow ? -(half - 1) : -half, half - 1};
}

namespace {

constexpr int64_t kGrain = 1 << 15;

// Round half to even for |v| < 2^22 without libm: adding 1.5 * 2^23 leaves no fraction
// bits, so the FPU's round-to-nearest-even does the rounding; compiles to vector code.
inline float round_half_even(float v) {
  constexpr float kMagic = 12582912.0f;
  return (v + kMagic) - kMagic;
}

bool fused_path(const torch::Tensor& x) {
  return x.device().is_cpu() && x.scalar_type() == torch::kFloat && x.is_contiguous();
}

// x^ = round(clamp(x / s)) * s over [b, e). Clamping before rounding is the same as
// after: the bounds are integers. AVX2 where the CPU has it.
SQ_VECTORIZED void forward_values(const float* in, float* o, int64_t n,
                                                                      float s, float lo, float hi) {
  for (int64_t i = 0; i < n; ++i) o[i] = round_half_even(std::min(std::max(in[i] / s, lo), hi)) * s;
}

// grad_x = grad inside the range, 0 outside; returns this range's share of the scale
// gradient sum(grad * (inside ? round(v) - v : the clamp bound)). The terms go through a
// block buffer into kLanes partial sums (added in a fixed order) so that both loops
// vectorize (this file is compiled with -fno-trapping-math, which lets the selects
// vectorize and leaves the rounding alone: CMakeLists.txt).
constexpr int64_t kBlock = 256;
constexpr int kLanes = 16;
SQ_VECTORIZED double backward_values(
    const float* in, const float* gp, float* gxp, int64_t n, float s, float lo, float hi) {
  float part[kLanes] = {};
  float term[kBlock];
  double sum = 0;
  for (int64_t i0 = 0; i0 < n; i0 += kBlock) {
    const int64_t len = std::min(kBlock, n - i0);
    const float* x = in + i0;
    const float* g = gp + i0;
    float* gx = gxp + i0;
    for (int64_t i = 0; i < len; ++i) {
      const float v = x[i] / s;
      const float c = std::min(std::max(v, lo), hi);
      const bool inside = v == c;
      gx[i] = inside ? g[i] : 0.0f;
      term[i] = g[i] * (inside ? round_half_even(c) - v : c);
    }
    if (len == kBlock) {
      for (int64_t i = 0; i < kBlock; i += kLanes)
        for (int j = 0; j < kLanes; ++j) part[j] += term[i + j];
    } else {
      for (int64_t i = 0; i < len; ++i) sum += term[i];
    }
  }
  for (int j = 0; j < kLanes; ++j) sum += part[j];
  return sum;
}

// The per-channel weight quantizer's backward over one channel: its clamp acts on the
// rounded value (round_ste), so the gradient passes where round(w/s) is inside.
SQ_VECTORIZED double weight_backward_values(const float* w, const float* g,
                                                                                float* gw, int64_t n, float s,
                                                                                float lo, float hi) {
  double sum = 0;
  for (int64_t i = 0; i < n; ++i) {
    const float v = w[i] / s, r = round_half_even(v);
    const bool inside = r >= lo && r <= hi;
    gw[i] = inside ? g[i] : 0.0f;
    sum += g[i] * (inside ? r - v : std::min(std::max(r, lo), hi));
  }
  return sum;
}

torch::Tensor forward_fused(const torch::Tensor& x, float s, IntRange r) {
  auto out = torch::empty_like(x);
  const float* in = x.data_ptr<float>();
  float* o = out.data_ptr<float>();
  const float lo = static_cast<float>(r.qmin), hi = static_cast<float>(r.qmax);
  at::parallel_for(0, x.numel(), kGrain, [&](int64_t b, int64_t e) { forward_values(in + b, o + b, e - b, s, lo, hi); });
  return out;
}

// Returns grad_x and writes the scale gradient (sum over elements) to *grad_s.
torch::Tensor backward_fused(const torch::Tensor& x, const torch::Tensor& grad, float s, IntRange r,
                             double* grad_s) {
  auto g = grad.contiguous();
  auto gx = torch::empty_like(x);
  const float* in = x.data_ptr<float>();
  const float* gp = g.data_ptr<float>();
  float* gxp = gx.data_ptr<float>();
  const float lo = static_cast<float>(r.qmin), hi = static_cast<float>(r.qmax);
  *grad_s = at::parallel_reduce(
      0, x.numel(), kGrain, 0.0,
      [&](int64_t b, int64_t e, double acc) { return acc + backward_values(in + b, gp + b, gxp + b, e - b, s, lo, hi); },
      [](double a, double b) { return a + b; });
  return gx;
}

// The same math as libtorch ops, for other devices and dtypes.
torch::Tensor forward_ops(const torch::Tensor& x, const torch::Tensor& s, IntRange r) {
  return torch::clamp(torch::round(x / s), r.qmin, r.qmax) * s;
}

class PerTensorFakeQuant : public torch::autograd::Function<PerTensorFakeQuant> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& x,
                               const torch::Tensor& scale, int64_t qmin, int64_t qmax) {
    ctx->save_for_backward({x, scale});
    ctx->saved_data["qmin"] = qmin;
    ctx->saved_data["qmax"] = qmax;
    const IntRange r{qmin, qmax};
    if (fused_path(x)) return forward_fused(x, scale.item<float>(), r);
    return forward_ops(x, scale.to(x.scalar_type()), r);
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto& x = saved[0];
    const auto& scale = saved[1];
    const IntRange r{ctx->saved_data["qmin"].toInt(), ctx->saved_data["qmax"].toInt()};
    torch::Tensor gx, gs;
    if (fused_path(x) && grads[0].scalar_type() == torch::kFloat) {
      double sum = 0;
      gx = backward_fused(x, grads[0], scale.item<float>(), r, &sum);
      gs = torch::full_like(scale, sum);
    } else {
      const auto s = scale.to(x.scalar_type());
      const auto v = x / s;
      const auto inside = (v >= r.qmin).logical_and(v <= r.qmax);
      const auto c = torch::clamp(v, r.qmin, r.qmax);
      gx = grads[0] * inside;
      gs = (grads[0] * torch::where(inside, torch::round(c) - v, c)).sum().reshape(scale.sizes()).to(scale.dtype());
    }
    if (!ctx->needs_input_grad(1)) gs = torch::Tensor();
    return {gx, gs, torch::Tensor(), torch::Tensor()};
  }
};

// Per-channel weight fake quantization with the scale from the weights' max (Brevitas'
// stats scale), forward and backward each one pass over the weights, parallel over
// output channels. The same values and the same gradient as the libtorch composition
//   s = clamp_min(max|w_c|, min_scale) / qmax;  w^ = clamp(round_ste(w / s)) * s
// (the gradient through the max goes to the first largest |w|), up to float rounding of
// the gradient sums.
class StatsWeightFakeQuant : public torch::autograd::Function<StatsWeightFakeQuant> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& w, int64_t qmin,
                               int64_t qmax, double min_scale) {
    const int64_t channels = w.size(0), per = w.numel() / channels;
    auto out = torch::empty_like(w);
    auto scale = torch::empty({channels}, w.options());
    auto argmax = torch::empty({channels}, w.options().dtype(torch::kLong));
    const float* wp = w.data_ptr<float>();
    float* op = out.data_ptr<float>();
    float* sp = scale.data_ptr<float>();
    int64_t* ap = argmax.data_ptr<int64_t>();
    const float lo = static_cast<float>(qmin), hi = static_cast<float>(qmax);
    at::parallel_for(0, channels, 1, [&](int64_t b, int64_t e) {
      for (int64_t c = b; c < e; ++c) {
        const float* x = wp + c * per;
        int64_t arg = 0;
        float m = std::fabs(x[0]);
        for (int64_t i = 1; i < per; ++i)
          if (std::fabs(x[i]) > m) m = std::fabs(x[i]), arg = i;
        const float s = std::max(m, static_cast<float>(min_scale)) / static_cast<float>(qmax);
        sp[c] = s;
        ap[c] = m >= static_cast<float>(min_scale) ? arg : -1;  // -1: the clamp stops the gradient
        forward_values(x, op + c * per, per, s, lo, hi);
      }
    });
    ctx->save_for_backward({w, scale, argmax});
    ctx->saved_data["qmin"] = qmin;
    ctx->saved_data["qmax"] = qmax;
    return out;
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    const auto saved = ctx->get_saved_variables();
    const auto& w = saved[0];
    const auto g = grads[0].contiguous();
    const float* sp = saved[1].data_ptr<float>();
    const int64_t* ap = saved[2].data_ptr<int64_t>();
    const float lo = static_cast<float>(ctx->saved_data["qmin"].toInt());
    const float hi = static_cast<float>(ctx->saved_data["qmax"].toInt());
    const int64_t channels = w.size(0), per = w.numel() / channels;
    auto gw = torch::empty_like(w);
    const float* wp = w.data_ptr<float>();
    const float* gp = g.data_ptr<float>();
    float* gwp = gw.data_ptr<float>();
    at::parallel_for(0, channels, 1, [&](int64_t b, int64_t e) {
      for (int64_t c = b; c < e; ++c) {
        // d/ds of clamp(round(w/s)) s = round(v) - v where the clamp passes round(v), the
        // bound where it does not; through s = max|w| / qmax it reaches the largest |w| as
        // sign(w) / qmax.
        const double ds = weight_backward_values(wp + c * per, gp + c * per, gwp + c * per, per, sp[c], lo, hi);
        if (ap[c] >= 0) {
          const int64_t i = c * per + ap[c];
          const float sign = wp[i] > 0 ? 1.0f : (wp[i] < 0 ? -1.0f : 0.0f);
          gwp[i] += static_cast<float>(ds / static_cast<double>(hi)) * sign;
        }
      }
    });
    return {gw, torch::Tensor(), torch::Tensor(), torch::Tensor()};
  }
};

// Broadcast shape of a per-channel scale over a [C, ...] weight.
torch::Tensor channel_view(const torch::Tensor& scale, const torch::Tensor& w) {
  std::vector<int64_t> shape(w.dim(), 1);
  shape[0] = w.size(0);
  return scale.reshape(shape);
}

// Rounds with a straight-through gradient.
torch::Tensor round_ste(const torch::Tensor& v) { return v + (torch::round(v) - v).detach(); }

thread_local bool twice_differentiable = false;

}  // namespace

TwiceDifferentiableQuant::TwiceDifferentiableQuant() : previous_(twice_differentiable) { twice_differentiable = true; }
TwiceDifferentiableQuant::~TwiceDifferentiableQuant() { twice_differentiable = previous_; }
bool TwiceDifferentiableQuant::active() { return twice_differentiable; }

torch::Tensor fake_quant_per_tensor(const torch::Tensor& x, const torch::Tensor& scale, IntRange range) {
  SQ_CHECK(scale.numel() == 1, "per-tensor fake quantization wants one scale, got " << scale.sizes());
  if (twice_differentiable) {
    // Clamp before rounding: the gradient passes on [qmin, qmax], as the fused kernel's.
    const auto s = scale.reshape({}).to(x.scalar_type());
    return round_ste(torch::clamp(x / s, range.qmin, range.qmax)) * s;
  }
  return PerTensorFakeQuant::apply(x, scale.reshape({}), range.qmin, range.qmax);
}

torch::Tensor fake_quant_per_channel(const torch::Tensor& w, const torch::Tensor& scale, IntRange range) {
  const auto s = channel_view(scale, w);
  return torch::clamp(round_ste(w / s), range.qmin, range.qmax) * s;
}

torch::Tensor fake_quant_per_channel_stats(const torch::Tensor& w, IntRange range, double min_scale) {
  if (!twice_differentiable && w.device().is_cpu() && w.scalar_type() == torch::kFloat && w.is_contiguous() &&
      w.dim() >= 1 && w.numel() > 0)
    return StatsWeightFakeQuant::apply(w, range.qmin, range.qmax, min_scale);
  const auto s = std::get<0>(w.abs().flatten(1).max(1)).clamp_min(min_scale) / static_cast<double>(range.qmax);
  return fake_quant_per_channel(w, s, range);
}

torch::Tensor quant_codes_per_channel(const torch::Tensor& w, const torch::Tensor& scale, IntRange range) {
  torch::NoGradGuard no_grad;
  return torch::clamp(torch::round(w / channel_view(scale, w)), range.qmin, range.qmax);
}

torch::Tensor binary_codes(const torch::Tensor& w) {
  torch::NoGradGuard no_grad;
  return torch::where(w >= 0, torch::ones_like(w), -torch::ones_like(w));
}

torch::Tensor binarize_per_channel(const torch::Tensor& w, const torch::Tensor& scale) {
  return (w + (binary_codes(w) - w).detach()) * channel_view(scale, w);
}

torch::Tensor scale_gradient(const torch::Tensor& scale, double g) {
  // scale + (scaled - scaled): the value is the scale itself, bit for bit (a scale read
  // from a checkpoint or a QONNX graph quantizes as written), the gradient g times its own.
  const auto scaled = scale * g;
  return scale.detach() + (scaled - scaled.detach());
}

double percentile(const torch::Tensor& x, double pct) {
  SQ_CHECK(x.numel() > 0, "percentile of an empty tensor");
  SQ_CHECK(pct >= 0 && pct <= 100, "percentile " << pct << " is not in 0..100");
  torch::NoGradGuard no_grad;
  const auto flat = x.detach().flatten().to(torch::kFloat);
  const int64_t n = flat.numel();
  const double pos = pct / 100.0 * static_cast<double>(n - 1);  // 0-based rank
  const int64_t lo = static_cast<int64_t>(std::floor(pos));
  const int64_t hi = std::min(lo + 1, n - 1);
  // The top of the distribution: topk over the few largest values is cheaper than a sort.
  const int64_t k = n - lo;  // values from rank lo up
  const auto top = std::get<0>(flat.topk(std::min<int64_t>(k, n), 0, true, true));
  const double v_lo = top[k - 1].item<double>();
  const double v_hi = top[std::max<int64_t>(k - 1 - (hi - lo), 0)].item<double>();
  return v_lo + (pos - lo) * (v_hi - v_lo);
}

}  // namespace sq
