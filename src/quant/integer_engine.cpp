#include "quant/integer_engine.h"

#include <torch/torch.h>

#include <cmath>

#include "quant/module_index.h"
#include "quant/quant_backbone.h"
#include "util/error.h"

namespace sq {

torch::Tensor requantize(const Requantizer& r, const torch::Tensor& acc) {
  const auto& a = r.a;
  const auto& b = r.b;
  const int64_t c = static_cast<int64_t>(a.size());
  SQ_CHECK(acc.dim() >= 2 && acc.size(1) == c, "requantizer of " << c << " channels got " << acc.sizes());
  std::vector<int64_t> shape(acc.dim(), 1);
  shape[1] = c;
  auto opts = torch::TensorOptions().dtype(torch::kFloat64);
  const auto at = torch::from_blob(const_cast<double*>(a.data()), {c}, opts).reshape(shape);
  const auto bt = torch::from_blob(const_cast<double*>(b.data()), {c}, opts).reshape(shape);
  return torch::clamp(torch::round(acc.mul(at).add(bt).div(r.out_scale)), r.range.qmin, r.range.qmax);
}

Engine parse_engine(const std::string& name) {
  if (name == "torch") return Engine::Torch;
  if (name == "int") return Engine::Integer;
  SQ_FAIL("--engine '" << name << "' is not an engine; allowed: torch (fake-quant / Float32), int (integer-exact)");
}

namespace {

// Requantizes codes from one scale to a quantizer: a = in scale, b = 0.
QuantTensor requantize(const QuantTensor& x, const ActQuantizerImpl& q) {
  Requantizer r;
  r.a.assign(x.codes.size(1), x.scale);
  r.b.assign(x.codes.size(1), 0.0);
  r.out_scale = q.scale_value();
  r.range = q.range();
  return {requantize(r, x.codes), r.out_scale};
}

// conv (integer) -> batch norm -> quantizer `out`, the whole layer on integers.
QuantTensor integer_layer(const QuantTensor& x, QuantConv2dImpl& conv, torch::nn::BatchNorm2dImpl& bn,
                          const ActQuantizerImpl& out) {
  torch::NoGradGuard no_grad;
  auto& wq = *conv.weight_quant;
  const auto w_codes = wq.codes(conv.weight).to(torch::kFloat64);
  const auto w_scale = wq.scale(conv.weight).to(torch::kFloat64).contiguous();
  const auto acc = torch::conv2d(x.codes, w_codes, {}, conv.stride, conv.padding, 1, conv.groups);

  const auto gamma = bn.weight.to(torch::kFloat64), beta = bn.bias.to(torch::kFloat64);
  const auto mean = bn.running_mean.to(torch::kFloat64), var = bn.running_var.to(torch::kFloat64);
  const auto inv_std = gamma / torch::sqrt(var + bn.options.eps());
  const auto a = (w_scale * x.scale * inv_std).contiguous();
  const auto b = (beta - mean * inv_std).contiguous();
  Requantizer r;
  r.a.assign(a.data_ptr<double>(), a.data_ptr<double>() + a.numel());
  r.b.assign(b.data_ptr<double>(), b.data_ptr<double>() + b.numel());
  r.out_scale = out.scale_value();
  r.range = out.range();
  return {requantize(r, acc), r.out_scale};
}

}  // namespace

QuantTensor integer_backbone(MobileURSONetImpl& model, const torch::Tensor& images) {
  SQ_CHECK(model.quantized(), "the integer engine needs a quantized checkpoint (this one is Float32)");
  torch::NoGradGuard no_grad;
  ModuleIndex idx(model);
  const LayerTable& table = model.table();
  const auto blocks = group_blocks(table);

  const std::string first = table.layers().front().name;
  auto& in_q = *idx.get<QuantConv2dImpl>(first).input_quant;
  QuantTensor x{torch::clamp(torch::round(images.to(torch::kCPU, torch::kFloat64) / in_q.scale_value()),
                             in_q.range().qmin, in_q.range().qmax),
                in_q.scale_value()};
  const ActQuantizerImpl* pending = nullptr;  // x already carries this quantizer's codes
  for (size_t bi = 0; bi < blocks.size(); ++bi) {
    const BlockLayers& block = blocks[bi];
    if (!block.is_inverted_residual()) {
      const LayerInfo& l = *block.layers[0];
      auto& conv = idx.get<QuantConv2dImpl>(l.name);
      if (conv.input_quant && l.role != LayerRole::First && pending != conv.input_quant.get())
        x = requantize(x, *conv.input_quant);
      x = integer_layer(x, conv, idx.get<torch::nn::BatchNorm2dImpl>(l.bn_name), idx.get<ActQuantizerImpl>(act_quant_name(l)));
      pending = nullptr;
      continue;
    }
    auto& shared = idx.get<ActQuantizerImpl>(shared_quant_name(block.block));
    const QuantTensor xin = pending == &shared ? x : requantize(x, shared);
    // Where the projection's output goes: this block's shared quantizer (residual) or
    // the input quantizer of whatever comes next.
    const ActQuantizerImpl* next = &projection_output_quantizer(idx, blocks, bi);
    QuantTensor h = xin;
    for (const LayerInfo* l : block.layers) {
      const ActQuantizerImpl& out = l->role == LayerRole::Project ? *next : idx.get<ActQuantizerImpl>(act_quant_name(*l));
      h = integer_layer(h, idx.get<QuantConv2dImpl>(l->name), idx.get<torch::nn::BatchNorm2dImpl>(l->bn_name), out);
    }
    if (block.residual()) {
      x = {xin.codes + h.codes, xin.scale};  // integer add on the shared scale
      pending = nullptr;
    } else {
      x = h;
      pending = next;
    }
  }
  return x;
}

QuantTensor fake_quant_backbone(MobileURSONetImpl& model, const torch::Tensor& images) {
  SQ_CHECK(model.quantized(), "fake_quant_backbone needs a quantized model");
  torch::NoGradGuard no_grad;
  ModuleIndex idx(model);
  const double s = idx.get<ActQuantizerImpl>(act_quant_name(model.table().layers().back())).scale_value();
  const auto y = model.backbone(images).to(torch::kCPU, torch::kFloat64);
  return {torch::round(y / s), s};
}

torch::Tensor backbone_features(MobileURSONetImpl& model, const torch::Tensor& images, Engine engine) {
  if (engine == Engine::Torch) return model.backbone(images);
  const QuantTensor q = integer_backbone(model, images);
  // As the fake-quant output: float32 codes times the float32 scale.
  const float s = static_cast<float>(q.scale);
  return (q.codes.to(torch::kFloat) * s).to(images.device());
}

}  // namespace sq
