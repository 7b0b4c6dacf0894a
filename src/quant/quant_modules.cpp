#include "quant/quant_modules.h"

#include <torch/torch.h>

#include <cmath>

#include "util/error.h"
#include "util/strings.h"

namespace sq {

QuantConv2dImpl::QuantConv2dImpl(const LayerInfo& l, const WeightQuantOptions& wq, ActQuantizer input_quant_)
    : stride(l.stride), padding(l.k / 2), groups(l.groups) {
  weight = register_parameter("weight", torch::empty({l.cout, l.cin / l.groups, l.k, l.k}));
  torch::nn::init::kaiming_normal_(weight, 0.0, torch::kFanOut);
  weight_quant = register_module("weight_quant", WeightQuantizer(wq, l.cout));
  if (input_quant_) input_quant = register_module("input_quant", std::move(input_quant_));
}

torch::Tensor QuantConv2dImpl::forward(torch::Tensor x) {
  if (input_quant) x = input_quant->forward(x);
  return torch::conv2d(x, weight_quant->forward(weight), {}, stride, padding, 1, groups);
}

QuantInvertedResidualImpl::QuantInvertedResidualImpl(torch::nn::Sequential conv_, bool residual_,
                                                     ActQuantizer shared)
    : conv(register_module("conv", std::move(conv_))),
      shared_quant(register_module("shared_quant", std::move(shared))),
      residual(residual_) {}

torch::Tensor QuantInvertedResidualImpl::forward(const torch::Tensor& x) {
  const auto xq = shared_quant->forward(x);
  auto y = conv->forward(xq);
  return residual ? xq + shared_quant->forward(y) : y;
}

BackboneParts quant_backbone_parts(const BitWidthConfig& bits) {
  SQ_CHECK(!bits.is_float(), "quant_backbone_parts: the bit-width config is Float32");
  auto shared = [bits] {
    ActQuantOptions o;
    o.bits = bits.shared_act_bits();
    o.is_signed = true;
    return ActQuantizer(o);
  };
  BackboneParts p = float_backbone_parts();
  p.conv = [bits, shared](const LayerInfo& l) {
    WeightQuantOptions wq;
    wq.bits = bits.layer(l.index).weight_bits;
    wq.scale = bits.weight_scale();
    wq.binary = bits.binary_scale();
    ActQuantizer in{nullptr};
    if (l.role == LayerRole::First) {
      // Pixels are k/255: with scale 1/(2^b - 1) the 8-bit codes are the pixel values.
      ActQuantOptions o;
      o.bits = bits.input_bits();
      o.learned = false;
      o.init_scale = 1.0 / static_cast<double>((1 << o.bits) - 1);
      in = ActQuantizer(o);
    } else if (l.role == LayerRole::Last) {
      in = shared();
    }
    return torch::nn::AnyModule(QuantConv2d(l, wq, in));
  };
  p.act = [bits](const LayerInfo& l) {
    ActQuantOptions o;
    o.bits = bits.layer(l.index).act_bits;
    return torch::nn::AnyModule(ActQuantizer(o));
  };
  p.block = [shared](const BlockLayers& b, torch::nn::Sequential conv) {
    return torch::nn::AnyModule(QuantInvertedResidual(std::move(conv), b.residual(), shared()));
  };
  return p;
}

std::vector<ActQuantizer> act_quantizers(torch::nn::Module& module) {
  std::vector<ActQuantizer> out;
  for (const auto& m : module.modules(/*include_self=*/true))
    if (auto q = std::dynamic_pointer_cast<ActQuantizerImpl>(m)) out.emplace_back(q);
  return out;
}

void start_calibration(torch::nn::Module& module, Calibration how) {
  for (auto& q : act_quantizers(module)) q->start_calibration(how);
}

int finish_calibration(torch::nn::Module& module) {
  int n = 0;
  for (auto& q : act_quantizers(module)) n += q->finish_calibration() ? 1 : 0;
  return n;
}

bool is_quantizer_state(const std::string& name) {
  return ends_with(name, ".scale") || ends_with(name, ".log_scale");
}

StateDict convert_raw_act_scales(torch::nn::Module& model, StateDict& sd) {
  const std::string log_suffix = ".log_scale";
  StateDict raw;
  for (const auto& p : model.named_parameters()) {
    if (!ends_with(p.key(), log_suffix) || sd.count(p.key())) continue;
    auto it = sd.find(p.key().substr(0, p.key().size() - log_suffix.size()) + ".scale");
    if (it == sd.end() || it->second.dim() != 0) continue;
    const double scale = it->second.item<double>();
    SQ_CHECK(scale > 0 && std::isfinite(scale), "'" << it->first << "' = " << scale
                                                    << ": a learned activation scale must be finite and above 0");
    sd[p.key()] = torch::log(it->second.to(torch::kFloat64));
    raw.insert(*it);
    sd.erase(it);
  }
  return raw;
}

}  // namespace sq
