#include "quant/exact_evaluator.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <algorithm>
#include <map>

#include "quant/module_index.h"
#include "quant/quant_modules.h"
#include "util/error.h"

namespace sq {

namespace {

constexpr auto kChannelsLast = at::MemoryFormat::ChannelsLast;
constexpr double kFloat32Exact = 16777216.0;  // 2^24: float32 holds every integer up to it

struct ValueInfo {  // what a value holds, known when the steps are built
  double scale = 1;
  IntRange range;
  int64_t channels = 0;
};

// Whether every partial sum of every output channel's dot product lies in [-2^24, 2^24]:
// each term w x lies between w lo and w hi, and 0 is in both (lo <= 0 <= hi), so the
// sums of the per-term extremes bound every partial sum.
bool fits_float32(const torch::Tensor& codes, IntRange in) {
  const auto w = codes.reshape({codes.size(0), -1}).to(torch::kFloat64);
  const auto at_lo = w * static_cast<double>(in.qmin), at_hi = w * static_cast<double>(in.qmax);
  const double hi = torch::max(at_lo, at_hi).sum(1).max().item<double>();
  const double lo = torch::min(at_lo, at_hi).sum(1).min().item<double>();
  return hi <= kFloat32Exact && lo >= -kFloat32Exact;
}

}  // namespace

torch::Tensor apply_requantizer(const Requantizer& r, const torch::Tensor& acc_in) {
  const int64_t channels = r.channels();
  SQ_CHECK(acc_in.dim() == 4 && acc_in.size(1) == channels,
           "requantizer of " << channels << " channels got accumulators " << acc_in.sizes());
  const auto acc = acc_in.to(torch::kCPU).contiguous(kChannelsLast);
  const bool wide = acc.scalar_type() == torch::kFloat64;
  const auto narrow = wide ? acc : acc.to(torch::kFloat32);
  auto out = torch::empty_like(narrow, narrow.options().dtype(torch::kFloat32), kChannelsLast);
  const int64_t pixels = acc.numel() / std::max<int64_t>(channels, 1);
  const double lo = static_cast<double>(r.range.qmin), hi = static_cast<double>(r.range.qmax);
  float* o = out.data_ptr<float>();
  at::parallel_for(0, pixels, std::max<int64_t>(1, 16384 / std::max<int64_t>(channels, 1)), [&](int64_t b, int64_t e) {
    const int64_t first = b * channels;
    if (wide)
      requantize_channels_last(narrow.data_ptr<double>() + first, o + first, e - b, channels, r.a.data(), r.b.data(),
                               r.out_scale, lo, hi, true);
    else
      requantize_channels_last(narrow.data_ptr<float>() + first, o + first, e - b, channels, r.a.data(), r.b.data(),
                               r.out_scale, lo, hi, true);
  });
  return out;
}

torch::Tensor features_from_codes(const QuantTensor& q, const torch::Device& device) {
  return (q.codes.to(torch::kFloat) * static_cast<float>(q.scale)).contiguous().to(device);
}

// The steps as a walker of the backbone's dataflow (quant/module_index.h), the walk the
// export graph is built by: the same values under the same names.
class ExactEvaluator::Builder : public BackboneWalker {
 public:
  Builder(MobileURSONetImpl& model, bool force_float64, std::vector<Step>& steps)
      : idx_(model), force_float64_(force_float64), steps_(steps) {}

  void quantize(const std::string& name, ActQuantizerImpl& q, const std::string& from) override {
    Step s;
    s.name = name;
    s.inputs = {from};
    if (from == kInput) {  // pixels -> codes
      s.op = Op::QuantizeInput;
      s.scale = q.scale_value();
      s.range = q.range();
      values_[name] = {s.scale, s.range, 3};
    } else {  // codes on one scale -> codes of q: a = the input scale, b = 0
      const ValueInfo& in = values_.at(from);
      s.op = Op::Requantize;
      s.requant.a.assign(in.channels, in.scale);
      s.requant.b.assign(in.channels, 0.0);
      s.requant.out_scale = q.scale_value();
      s.requant.range = q.range();
      values_[name] = {s.requant.out_scale, s.requant.range, in.channels};
    }
    steps_.push_back(std::move(s));
  }

  void layer(const LayerInfo& l, ActQuantizerImpl& q, const std::string& name, const std::string& from) override {
    auto& conv = idx_.get<QuantConv2dImpl>(l.name);
    auto& bn = idx_.get<SyncableBatchNorm2dImpl>(l.bn_name);
    auto& wq = *conv.weight_quant;
    const ValueInfo& in = values_.at(from);
    Step s;
    s.op = Op::Layer;
    s.name = name;
    s.inputs = {from};
    s.layer = l.name;
    const auto codes = wq.codes(conv.weight).to(torch::kCPU);
    s.wide = force_float64_ || !fits_float32(codes, in.range);
    s.weight = codes.to(s.wide ? torch::kFloat64 : torch::kFloat32).contiguous(kChannelsLast);
    s.stride = conv.stride;
    s.pad = conv.padding;
    s.groups = conv.groups;
    // The function export folds into thresholds (export/ir/passes.cpp), on the same inputs.
    s.requant = batchnorm_requantizer(to_doubles(wq.scale(conv.weight)), in.scale, to_doubles(bn.weight),
                                      to_doubles(bn.bias), to_doubles(bn.running_mean), to_doubles(bn.running_var),
                                      bn.options.eps());
    s.requant.out_scale = q.scale_value();
    s.requant.range = q.range();
    values_[name] = {s.requant.out_scale, s.requant.range, l.cout};
    steps_.push_back(std::move(s));
  }

  void add(const std::string& name, const std::string& a, const std::string& b) override {
    const ValueInfo &x = values_.at(a), &y = values_.at(b);
    Step s;
    s.op = Op::Add;
    s.name = name;
    s.inputs = {a, b};
    values_[name] = {x.scale, {x.range.qmin + y.range.qmin, x.range.qmax + y.range.qmax}, x.channels};
    steps_.push_back(std::move(s));
  }

  double scale_of(const std::string& name) const { return values_.at(name).scale; }

  static constexpr const char* kInput = "input";

 private:
  ModuleIndex idx_;
  bool force_float64_;
  std::vector<Step>& steps_;
  std::map<std::string, ValueInfo> values_;
};

ExactEvaluator::ExactEvaluator(MobileURSONetImpl& model, bool force_float64) {
  SQ_CHECK(model.quantized(), "the exact quantized evaluation needs a quantized model (this one is Float32)");
  torch::NoGradGuard no_grad;
  Builder b(model, force_float64, steps_);
  output_ = walk_quantized_backbone(model, model.table(), b, Builder::kInput);
  out_scale_ = b.scale_of(output_);
  // Which inputs each step may free: those no later step reads.
  std::map<std::string, size_t> last_reader;
  for (size_t i = 0; i < steps_.size(); ++i)
    for (const auto& in : steps_[i].inputs) last_reader[in] = i;
  for (size_t i = 0; i < steps_.size(); ++i)
    for (const auto& in : steps_[i].inputs)
      if (last_reader[in] == i && in != output_) steps_[i].last_use.push_back(in);
}

bool ExactEvaluator::float64_conv(const std::string& name) const {
  for (const Step& s : steps_)
    if (s.op == Op::Layer && s.layer == name) return s.wide;
  SQ_FAIL("exact evaluation: no layer '" << name << "'");
}

QuantTensor ExactEvaluator::codes(const torch::Tensor& images, CodeTrace* trace) const {
  SQ_CHECK(images.dim() == 4 && images.size(1) == 3, "exact evaluation: images " << images.sizes() << ", expected [B, 3, H, W]");
  torch::NoGradGuard no_grad;
  // Channels-last throughout: oneDNN convolves NHWC tensors without reordering, and the
  // requantizer runs along each pixel's channels.
  const auto x = images.to(torch::kCPU, torch::kFloat32).contiguous(kChannelsLast);
  std::map<std::string, torch::Tensor> values{{Builder::kInput, x}};
  for (const Step& s : steps_) {
    const torch::Tensor& in = values.at(s.inputs[0]);
    torch::Tensor y;
    switch (s.op) {
      case Op::QuantizeInput:
        y = torch::clamp(torch::round(in.to(torch::kFloat64) / s.scale), static_cast<double>(s.range.qmin),
                         static_cast<double>(s.range.qmax))
                .to(torch::kFloat32)
                .contiguous(kChannelsLast);
        break;
      case Op::Layer:
        y = apply_requantizer(s.requant,
                              torch::conv2d(s.wide ? in.to(torch::kFloat64) : in, s.weight, {}, s.stride, s.pad, 1, s.groups));
        break;
      case Op::Requantize:
        y = apply_requantizer(s.requant, in);
        break;
      case Op::Add:
        y = in + values.at(s.inputs[1]);
        break;
    }
    for (const auto& dead : s.last_use) values.erase(dead);
    if (trace) trace->push_back({s.name, y});
    values[s.name] = std::move(y);
  }
  return {values.at(output_).to(torch::kFloat64).contiguous(), out_scale_};
}

torch::Tensor ExactEvaluator::features(const torch::Tensor& images) const {
  return features_from_codes(codes(images), images.device());
}

QuantTensor fake_quant_codes(MobileURSONetImpl& model, const torch::Tensor& images, CodeTrace* trace) {
  SQ_CHECK(model.quantized(), "fake_quant_codes needs a quantized model");
  torch::NoGradGuard no_grad;
  ModuleIndex idx(model);
  const double s = idx.get<ActQuantizerImpl>(act_quant_name(model.table().layers().back())).scale_value();
  std::map<const ActQuantizerImpl*, std::string> names;
  for (const auto& item : model.named_modules())
    if (const auto* q = item.value()->as<ActQuantizerImpl>()) names[q] = item.key();
  ActQuantRecorder recorder(std::move(names));
  const auto y = model.backbone(images).to(torch::kCPU, torch::kFloat64);
  if (trace) *trace = recorder.take();
  return {torch::round(y / s), s};
}

}  // namespace sq
