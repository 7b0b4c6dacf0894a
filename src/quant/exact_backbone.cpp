#include "quant/exact_backbone.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <algorithm>
#include <map>

#include "quant/module_index.h"
#include "quant/quant_backbone.h"
#include "util/error.h"

namespace sq {

namespace {

constexpr auto kChannelsLast = at::MemoryFormat::ChannelsLast;
constexpr double kFloat32Exact = 16777216.0;  // 2^24: float32 holds every integer up to it

std::vector<double> to_doubles(const torch::Tensor& t) {
  const auto d = t.detach().to(torch::kCPU, torch::kFloat64).contiguous();
  return {d.data_ptr<double>(), d.data_ptr<double>() + d.numel()};
}

// Registers of the walk: the running value, a block's (requantized) input, its branch.
enum Register { kX = 0, kXin = 1, kH = 2, kRegisters = 3 };

struct RegisterInfo {  // what a register holds, known when the steps are built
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

ExactBackbone::ExactBackbone(MobileURSONetImpl& model, bool force_float64) {
  SQ_CHECK(model.quantized(), "the exact quantized evaluation needs a quantized model (this one is Float32)");
  torch::NoGradGuard no_grad;
  ModuleIndex idx(model);
  const auto blocks = group_blocks(model.table());
  RegisterInfo regs[kRegisters];

  auto quantize_input = [&](const std::string& name, const ActQuantizerImpl& q) {
    Step s;
    s.op = Op::QuantizeInput;
    s.name = name;
    s.dst = kX;
    s.scale = q.scale_value();
    s.range = q.range();
    regs[kX] = {s.scale, s.range, 3};
    steps_.push_back(std::move(s));
  };
  auto requantize = [&](const std::string& name, const ActQuantizerImpl& q, int src, int dst) {
    Step s;
    s.op = Op::Requantize;
    s.name = name;
    s.src = src;
    s.dst = dst;
    s.requant.a.assign(regs[src].channels, regs[src].scale);
    s.requant.b.assign(regs[src].channels, 0.0);
    s.requant.out_scale = q.scale_value();
    s.requant.range = q.range();
    regs[dst] = {s.requant.out_scale, s.requant.range, regs[src].channels};
    steps_.push_back(std::move(s));
  };
  auto layer = [&](const LayerInfo& l, const std::string& name, const ActQuantizerImpl& q, int src, int dst) {
    auto& conv = idx.get<QuantConv2dImpl>(l.name);
    auto& bn = idx.get<torch::nn::BatchNorm2dImpl>(l.bn_name);
    auto& wq = *conv.weight_quant;
    Step s;
    s.op = Op::Layer;
    s.name = name;
    s.layer = l.name;
    s.src = src;
    s.dst = dst;
    const auto codes = wq.codes(conv.weight).to(torch::kCPU);
    s.wide = force_float64 || !fits_float32(codes, regs[src].range);
    s.weight = codes.to(s.wide ? torch::kFloat64 : torch::kFloat32).contiguous(kChannelsLast);
    s.stride = conv.stride;
    s.pad = conv.padding;
    s.groups = conv.groups;
    s.requant = batchnorm_requantizer(to_doubles(wq.scale(conv.weight)), regs[src].scale, to_doubles(bn.weight),
                                      to_doubles(bn.bias), to_doubles(bn.running_mean), to_doubles(bn.running_var),
                                      bn.options.eps());
    s.requant.out_scale = q.scale_value();
    s.requant.range = q.range();
    regs[dst] = {s.requant.out_scale, s.requant.range, l.cout};
    steps_.push_back(std::move(s));
  };

  // The walk of export/from_model.cpp, on registers instead of graph values.
  std::string pending;  // the quantizer whose codes kX already holds
  for (size_t bi = 0; bi < blocks.size(); ++bi) {
    const BlockLayers& block = blocks[bi];
    if (!block.is_inverted_residual()) {
      const LayerInfo& l = *block.layers[0];
      auto& conv = idx.get<QuantConv2dImpl>(l.name);
      const std::string qname = l.name + ".input_quant";
      if (conv.input_quant && pending != qname) {
        if (l.role == LayerRole::First)
          quantize_input(qname, *conv.input_quant);
        else
          requantize(qname, *conv.input_quant, kX, kX);
      }
      SQ_CHECK(!steps_.empty(), "exact evaluation: the first layer '" << l.name << "' has no input quantizer");
      layer(l, act_quant_name(l), idx.get<ActQuantizerImpl>(act_quant_name(l)), kX, kX);
      pending.clear();
      continue;
    }
    const std::string shared = shared_quant_name(block.block);
    int xin = kX;
    if (pending != shared) {
      requantize(shared, idx.get<ActQuantizerImpl>(shared), kX, kXin);
      xin = kXin;
    }
    std::string next;
    const ActQuantizerImpl& next_q = projection_output_quantizer(idx, blocks, bi, &next);
    if (block.residual()) next += ".proj";  // the block's shared quantizer, second use
    int src = xin;
    for (size_t k = 0; k < block.layers.size(); ++k) {
      const LayerInfo& l = *block.layers[k];
      const bool project = l.role == LayerRole::Project;
      const int dst = k + 1 == block.layers.size() && !block.residual() ? kX : kH;
      layer(l, project ? next : act_quant_name(l), project ? next_q : idx.get<ActQuantizerImpl>(act_quant_name(l)), src,
            dst);
      src = dst;
    }
    if (block.residual()) {
      Step s;
      s.op = Op::Add;
      s.name = "features." + std::to_string(block.block) + ".add";
      s.src = xin;
      s.src2 = kH;
      s.dst = kX;
      regs[kX] = {regs[xin].scale, {regs[xin].range.qmin + regs[kH].range.qmin, regs[xin].range.qmax + regs[kH].range.qmax},
                  regs[xin].channels};
      steps_.push_back(std::move(s));
      pending.clear();
    } else {
      pending = next;
    }
  }
  output_ = kX;
  out_scale_ = regs[kX].scale;
}

bool ExactBackbone::float64_conv(const std::string& name) const {
  for (const Step& s : steps_)
    if (s.op == Op::Layer && s.layer == name) return s.wide;
  SQ_FAIL("exact evaluation: no layer '" << name << "'");
}

QuantTensor ExactBackbone::codes(const torch::Tensor& images, CodeTrace* trace) const {
  SQ_CHECK(images.dim() == 4 && images.size(1) == 3, "exact evaluation: images " << images.sizes() << ", expected [B, 3, H, W]");
  torch::NoGradGuard no_grad;
  // Channels-last throughout: oneDNN convolves NHWC tensors without reordering, and the
  // requantizer runs along each pixel's channels.
  const auto x = images.to(torch::kCPU, torch::kFloat32).contiguous(kChannelsLast);
  torch::Tensor regs[kRegisters];
  for (const Step& s : steps_) {
    torch::Tensor y;
    switch (s.op) {
      case Op::QuantizeInput:
        y = torch::clamp(torch::round(x.to(torch::kFloat64) / s.scale), static_cast<double>(s.range.qmin),
                         static_cast<double>(s.range.qmax))
                .to(torch::kFloat32)
                .contiguous(kChannelsLast);
        break;
      case Op::Layer: {
        const torch::Tensor& in = regs[s.src];
        y = apply_requantizer(s.requant,
                              torch::conv2d(s.wide ? in.to(torch::kFloat64) : in, s.weight, {}, s.stride, s.pad, 1, s.groups));
        break;
      }
      case Op::Requantize:
        y = apply_requantizer(s.requant, regs[s.src]);
        break;
      case Op::Add:
        y = regs[s.src] + regs[s.src2];
        break;
    }
    if (trace) trace->push_back({s.name, y});
    regs[s.dst] = std::move(y);
  }
  return {regs[output_].to(torch::kFloat64).contiguous(), out_scale_};
}

torch::Tensor ExactBackbone::features(const torch::Tensor& images) const {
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
