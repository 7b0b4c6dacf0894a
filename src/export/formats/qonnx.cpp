#include "export/formats/qonnx.h"

#include <onnx/onnx_pb.h>

#include "export/formats/onnx_builder.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace {

class QonnxBuilder {
 public:
  QonnxBuilder(const ExportGraph& g, int64_t batch, QonnxInput input)
      : g_(g), batch_(batch), input_(input), graph_(model_.mutable_graph()), w_(graph_) {
    SQ_CHECK(batch >= 1, "export --format qonnx: batch " << batch << " must be at least 1");
    start_qonnx_model(model_, "mobile_ursonet_quant");
  }

  std::string build(bool backbone_only) {
    const Value& in = g_.value(g_.input);
    tensor_info(graph_->add_input(), g_.input, {in.shape[0], in.shape[1], in.shape[2]});
    for (const Node& n : g_.nodes) {
      switch (n.op) {
        case OpType::Quant: act_quant(n); break;
        case OpType::Conv: conv(n); break;
        case OpType::BatchNorm: batch_norm(n); break;
        case OpType::Add: node("Add", n.name, n.inputs, n.output); break;
        case OpType::MultiThreshold:
          SQ_FAIL("export --format qonnx needs the graph before streamlining (found MultiThreshold '" << n.name << "')");
      }
    }
    const Value& out = g_.value(g_.output);
    if (backbone_only) {
      tensor_info(graph_->add_output(), g_.output, out.shape);
    } else {
      node("GlobalAveragePool", "pool", {g_.output}, "pool");
      attr(node("Flatten", "flatten", {"pool"}, "flatten"), "axis", int64_t{1});
      gemm("pos.0", g_.heads.pos, "pos");
      gemm("ori.1", g_.heads.ori, "ori_logits");
      tensor_info(graph_->add_output(), "ori_logits", {g_.heads.ori.out});
      tensor_info(graph_->add_output(), "pos", {g_.heads.pos.out});
    }
    std::string bytes;
    SQ_CHECK(model_.SerializeToString(&bytes), "export --format qonnx: protobuf serialization failed");
    return bytes;
  }

 private:
  // A float tensor [batch, dims...].
  void tensor_info(onnx::ValueInfoProto* v, const std::string& name, const std::vector<int64_t>& dims) const {
    std::vector<int64_t> batched{batch_};
    batched.insert(batched.end(), dims.begin(), dims.end());
    OnnxGraphWriter::tensor_info(v, name, batched);
  }

  const std::string& init(const std::string& name, const std::vector<int64_t>& dims, const std::vector<float>& values) {
    return w_.init(name, dims, values);
  }
  const std::string& scalar(const std::string& name, double v) { return w_.scalar(name, v); }
  static std::vector<float> floats(const std::vector<double>& v) { return {v.begin(), v.end()}; }

  onnx::NodeProto* node(const std::string& op, const std::string& name, const std::vector<std::string>& inputs,
                        const std::string& output, const std::string& domain = "") {
    return w_.node(op, name, inputs, output, domain);
  }
  template <typename T>
  static void attr(onnx::NodeProto* n, const std::string& name, const T& v) {
    OnnxGraphWriter::attr(n, name, v);
  }

  onnx::NodeProto* quant(const std::string& name, const std::string& x, const std::string& scale,
                         const std::string& prefix, int bits, bool is_signed, bool narrow, const std::string& out) {
    auto* q = node("Quant", name, {x, scale, scalar(prefix + ".zeropt", 0), scalar(prefix + ".bitwidth", bits)}, out,
                   kQonnxDomain);
    attr(q, "signed", int64_t{is_signed});
    attr(q, "narrow", int64_t{narrow});
    attr(q, "rounding_mode", std::string("ROUND"));
    return q;
  }

  void act_quant(const Node& n) {
    // The shared quantizer's second use (".proj") shares the first one's initializers.
    const std::string proj = ".proj";
    std::string module = n.name;
    if (module.size() > proj.size() && module.compare(module.size() - proj.size(), proj.size(), proj) == 0)
      module.resize(module.size() - proj.size());
    std::string x = n.inputs[0];
    if (x == g_.input && input_ == QonnxInput::Codes) {
      // FINN's image inputs: integer codes annotated with their datatype (FINN's
      // finn_datatype annotation, as ModelWrapper.set_tensor_datatype writes it), then
      // a Mul by the input quantizer's scale, which FINN's streamlining moves into the
      // first layer's thresholds. For codes the values equal the Quant's output.
      w_.annotate(x, "finn_datatype", std::string(n.quant.is_signed ? "INT" : "UINT") + std::to_string(n.quant.bits));
      node("Mul", n.name, {x, scalar(module + ".scale", n.quant.scale)}, n.output);
      return;
    }
    // Unsigned quantizers as Brevitas' QuantReLU (Relu -> Quant): after a batch norm the
    // ReLU it replaces; on the graph input an identity (an unsigned Quant clamps negative
    // values to 0 anyway) that lets FINN's ConvertQONNXtoFINN take it (its identity
    // handler takes only signed Quants, its ReLU handler unsigned ones).
    if (!n.quant.is_signed) {
      node("Relu", n.name + ".relu", {x}, n.name + ".relu");
      x = n.name + ".relu";
    }
    quant(n.name, x, scalar(module + ".scale", n.quant.scale), module, n.quant.bits, n.quant.is_signed, false, n.output);
  }

  void conv(const Node& n) {
    const ConvSpec& c = n.conv;
    const std::string w = init(n.name + ".weight", {c.out_channels, c.in_per_group, c.kernel, c.kernel}, c.weights);
    const std::string scale = init(n.name + ".weight_quant.scale", {c.out_channels, 1, 1, 1}, floats(c.weight_scale));
    const std::string wq = n.name + ".weight_quant";
    if (c.weight_bits == 1)
      node("BipolarQuant", wq, {w, scale}, wq, kQonnxDomain);
    else
      quant(wq, w, scale, wq, c.weight_bits, true, true, wq);
    auto* conv = node("Conv", n.name, {n.inputs[0], wq}, n.output);
    attr(conv, "kernel_shape", std::vector<int64_t>{c.kernel, c.kernel});
    attr(conv, "strides", std::vector<int64_t>{c.stride, c.stride});
    attr(conv, "pads", std::vector<int64_t>{c.pad, c.pad, c.pad, c.pad});
    attr(conv, "dilations", std::vector<int64_t>{1, 1});
    attr(conv, "group", int64_t{c.groups});
  }

  void batch_norm(const Node& n) {
    const BatchNormSpec& b = n.bn;
    const int64_t c = static_cast<int64_t>(b.gamma.size());
    auto* bn = node("BatchNormalization", n.name,
                    {n.inputs[0], init(n.name + ".weight", {c}, floats(b.gamma)), init(n.name + ".bias", {c}, floats(b.beta)),
                     init(n.name + ".running_mean", {c}, floats(b.mean)), init(n.name + ".running_var", {c}, floats(b.var))},
                    n.output);
    attr(bn, "epsilon", static_cast<float>(b.eps));
  }

  void gemm(const std::string& name, const LinearSpec& l, const std::string& out) {
    auto* n = node("Gemm", name, {"flatten", init(name + ".weight", {l.out, l.in}, l.weight), init(name + ".bias", {l.out}, l.bias)},
                   out);
    attr(n, "transB", int64_t{1});
  }

  const ExportGraph& g_;
  int64_t batch_;
  QonnxInput input_;
  onnx::ModelProto model_;
  onnx::GraphProto* graph_;
  OnnxGraphWriter w_;
};

}  // namespace

std::string qonnx_model_bytes(const ExportGraph& g, bool backbone_only, int64_t batch, QonnxInput input) {
  SQ_CHECK(!g.streamlined, "export --format qonnx needs the graph before streamlining");
  return QonnxBuilder(g, batch, input).build(backbone_only);
}

void write_qonnx(const ExportGraph& g, const std::string& path, bool backbone_only, int64_t batch, QonnxInput input) {
  write_file_atomic(path, qonnx_model_bytes(g, backbone_only, batch, input));
}

}  // namespace sq
