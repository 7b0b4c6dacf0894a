#include "export/ir/from_model.h"

#include <torch/torch.h>

#include "quant/module_index.h"
#include "quant/quant_modules.h"
#include "util/error.h"

namespace sq {

namespace {

std::vector<float> to_floats(const torch::Tensor& t) {
  const auto d = t.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  return {d.data_ptr<float>(), d.data_ptr<float>() + d.numel()};
}

ConvSpec conv_spec(QuantConv2dImpl& conv) {
  auto& wq = *conv.weight_quant;
  ConvSpec s;
  s.out_channels = conv.weight.size(0);
  s.in_per_group = conv.weight.size(1);
  s.kernel = conv.weight.size(2);
  s.stride = static_cast<int>(conv.stride);
  s.pad = static_cast<int>(conv.padding);
  s.groups = static_cast<int>(conv.groups);
  s.weight_bits = wq.bits();
  s.weights = to_floats(conv.weight);
  const auto codes = wq.codes(conv.weight).to(torch::kCPU, torch::kInt64).contiguous();
  s.codes.assign(codes.data_ptr<int64_t>(), codes.data_ptr<int64_t>() + codes.numel());
  s.weight_scale = to_doubles(wq.scale(conv.weight));
  return s;
}

BatchNormSpec bn_spec(SyncableBatchNorm2dImpl& bn) {
  return {to_doubles(bn.weight), to_doubles(bn.bias), to_doubles(bn.running_mean), to_doubles(bn.running_var),
          bn.options.eps()};
}

LinearSpec linear_spec(torch::nn::LinearImpl& l) {
  return {l.weight.size(0), l.weight.size(1), to_floats(l.weight), to_floats(l.bias)};
}

// The export graph as a walker of the backbone's dataflow (quant/module_index.h).
class Builder : public BackboneWalker {
 public:
  Builder(MobileURSONetImpl& model) : model_(model), idx_(model) {}

  ExportGraph build() {
    const ModelConfig& c = model_.config();
    Value in;
    in.name = g_.input;
    in.shape = {3, c.image_h, c.image_w};
    g_.values[in.name] = in;
    g_.output = walk_quantized_backbone(model_, model_.table(), *this, g_.input);
    g_.heads.pos = linear_spec(*model_.pos[0]->as<torch::nn::LinearImpl>());
    g_.heads.ori = linear_spec(*model_.ori[1]->as<torch::nn::LinearImpl>());
    return std::move(g_);
  }

  void quantize(const std::string& name, ActQuantizerImpl& q, const std::string& from) override {
    Node n;
    n.op = OpType::Quant;
    n.name = name;
    n.inputs = {from};
    n.quant = {q.scale_value(), q.options().bits, q.options().is_signed};
    g_.add(n, g_.value(from).shape);
    g_.value(name).scale = n.quant.scale;
  }

  // conv -> batch norm -> Quant.
  void layer(const LayerInfo& l, ActQuantizerImpl& q, const std::string& name, const std::string& from) override {
    Node conv;
    conv.op = OpType::Conv;
    conv.name = l.name;
    conv.inputs = {from};
    conv.conv = conv_spec(idx_.get<QuantConv2dImpl>(l.name));
    g_.add(conv, {l.cout, l.out_h, l.out_w});
    Node bn;
    bn.op = OpType::BatchNorm;
    bn.name = l.bn_name;
    bn.inputs = {l.name};
    bn.bn = bn_spec(idx_.get<SyncableBatchNorm2dImpl>(l.bn_name));
    g_.add(bn, {l.cout, l.out_h, l.out_w});
    quantize(name, q, l.bn_name);
  }

  void add(const std::string& name, const std::string& a, const std::string& b) override {
    Node add;
    add.op = OpType::Add;
    add.name = name;
    add.inputs = {a, b};
    g_.add(add, g_.value(b).shape);
    g_.value(name).scale = g_.value(a).scale;
  }

 private:
  MobileURSONetImpl& model_;
  ModuleIndex idx_;
  ExportGraph g_;
};

}  // namespace

ExportGraph build_export_graph(MobileURSONetImpl& model) {
  SQ_CHECK(model.quantized(), "export: the model is Float32; export needs a quantized checkpoint (train --bits CFG)");
  torch::NoGradGuard no_grad;
  return Builder(model).build();
}

}  // namespace sq
