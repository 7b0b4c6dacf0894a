#include "export/from_model.h"

#include <torch/torch.h>

#include "quant/module_index.h"
#include "quant/quant_backbone.h"
#include "util/error.h"

namespace sq {

namespace {

std::vector<double> to_doubles(const torch::Tensor& t) {
  const auto d = t.detach().to(torch::kCPU, torch::kFloat64).contiguous();
  return {d.data_ptr<double>(), d.data_ptr<double>() + d.numel()};
}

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

BatchNormSpec bn_spec(torch::nn::BatchNorm2dImpl& bn) {
  return {to_doubles(bn.weight), to_doubles(bn.bias), to_doubles(bn.running_mean), to_doubles(bn.running_var),
          bn.options.eps()};
}

LinearSpec linear_spec(torch::nn::LinearImpl& l) {
  return {l.weight.size(0), l.weight.size(1), to_floats(l.weight), to_floats(l.bias)};
}

class Builder {
 public:
  Builder(MobileURSONetImpl& model) : model_(model), idx_(model) {}

  ExportGraph build() {
    const ModelConfig& c = model_.config();
    Value in;
    in.name = g_.input;
    in.shape = {3, c.image_h, c.image_w};
    g_.values[in.name] = in;

    const auto blocks = group_blocks(model_.table());
    std::string x = g_.input;
    std::string pending;  // the quantizer whose codes x already is
    for (size_t bi = 0; bi < blocks.size(); ++bi) {
      const BlockLayers& block = blocks[bi];
      if (!block.is_inverted_residual()) {
        const LayerInfo& l = *block.layers[0];
        auto& conv = idx_.get<QuantConv2dImpl>(l.name);
        const std::string qname = l.name + ".input_quant";
        if (conv.input_quant && pending != qname) x = quant(qname, *conv.input_quant, x);
        x = quant(act_quant_name(l), idx_.get<ActQuantizerImpl>(act_quant_name(l)), conv_bn(l, x));
        pending.clear();
        continue;
      }
      const std::string shared = shared_quant_name(block.block);
      const std::string xin = pending == shared ? x : quant(shared, idx_.get<ActQuantizerImpl>(shared), x);
      std::string next;
      ActQuantizerImpl& next_q = projection_output_quantizer(idx_, blocks, bi, &next);
      if (block.residual()) next += ".proj";  // the block's shared quantizer, second use
      std::string h = xin;
      for (const LayerInfo* l : block.layers) {
        const bool project = l->role == LayerRole::Project;
        h = quant(project ? next : act_quant_name(*l),
                  project ? next_q : idx_.get<ActQuantizerImpl>(act_quant_name(*l)), conv_bn(*l, h));
      }
      if (block.residual()) {
        Node add;
        add.op = OpType::Add;
        add.name = "features." + std::to_string(block.block) + ".add";
        add.inputs = {xin, h};
        g_.add(add, g_.value(h).shape);
        g_.value(add.name).scale = g_.value(xin).scale;
        x = add.name;
        pending.clear();
      } else {
        x = h;
        pending = next;
      }
    }
    g_.output = x;
    g_.heads.pos = linear_spec(*model_.pos[0]->as<torch::nn::LinearImpl>());
    g_.heads.ori = linear_spec(*model_.ori[1]->as<torch::nn::LinearImpl>());
    return std::move(g_);
  }

 private:
  std::string quant(const std::string& name, ActQuantizerImpl& q, const std::string& in) {
    Node n;
    n.op = OpType::Quant;
    n.name = name;
    n.inputs = {in};
    n.quant = {q.scale_value(), q.options().bits, q.options().is_signed};
    g_.add(n, g_.value(in).shape);
    g_.value(name).scale = n.quant.scale;
    return name;
  }

  // conv -> batch norm; returns the batch norm's output.
  std::string conv_bn(const LayerInfo& l, const std::string& in) {
    Node conv;
    conv.op = OpType::Conv;
    conv.name = l.name;
    conv.inputs = {in};
    conv.conv = conv_spec(idx_.get<QuantConv2dImpl>(l.name));
    g_.add(conv, {l.cout, l.out_h, l.out_w});
    Node bn;
    bn.op = OpType::BatchNorm;
    bn.name = l.bn_name;
    bn.inputs = {l.name};
    bn.bn = bn_spec(idx_.get<torch::nn::BatchNorm2dImpl>(l.bn_name));
    g_.add(bn, {l.cout, l.out_h, l.out_w});
    return l.bn_name;
  }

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
