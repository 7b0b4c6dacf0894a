#include "export/finn/streamlined_model.h"

#include <algorithm>
#include <set>
#include <sstream>

#include "export/formats/onnx_builder.h"
#include "export/formats/qonnx.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace {

const std::string kNhwc = "['N', 'H', 'W', 'C']";

class FinnStreamlinedBuilder {
 public:
  explicit FinnStreamlinedBuilder(const ExportGraph& g) : g_(g), graph_(model_.mutable_graph()), w_(graph_) {
    SQ_CHECK(g.streamlined, "export --format finn: the streamlined model needs the integer graph (run streamline)");
    start_qonnx_model(model_, "mobile_ursonet_finn_streamlined");
  }

  std::string build() {
    const Node& in_quant = input_quantizer();
    value(in_quant.output, true);
    metadata("input_scale", in_quant.quant.scale);
    for (const Node& n : g_.nodes) {
      if (&n == &in_quant) continue;
      switch (n.op) {
        case OpType::Conv: conv(n); break;
        case OpType::MultiThreshold: multi_threshold(n); break;
        case OpType::Add:
          w_.node("Add", n.name, n.inputs, n.output);
          value(n.output);
          break;
        case OpType::Quant:
        case OpType::BatchNorm:
          SQ_FAIL("export --format finn: " << op_type_name(n.op) << " '" << n.name << "' is left in the integer graph");
      }
    }
    const Value& out = g_.value(g_.output);
    OnnxGraphWriter::tensor_info(graph_->add_output(), g_.output, nhwc(out.shape));
    metadata("output_scale", out.scale);
    auto* form = model_.add_metadata_props();
    form->set_key("spacequant_form");
    form->set_value("finn-streamlined: integer codes in and out, NHWC, batch 1");
    std::string bytes;
    SQ_CHECK(model_.SerializeToString(&bytes), "export --format finn: protobuf serialization failed");
    return bytes;
  }

 private:
  static std::vector<int64_t> nhwc(const std::vector<int64_t>& chw) { return {1, chw.at(1), chw.at(2), chw.at(0)}; }

  const Node& input_quantizer() const {
    const auto cs = g_.consumers(g_.input);
    SQ_CHECK(cs.size() == 1 && cs[0]->op == OpType::Quant,
             "export --format finn: the graph input must feed exactly one Quant (the input quantizer)");
    return *cs[0];
  }

  void metadata(const std::string& key, double v) {
    auto* p = model_.add_metadata_props();
    p->set_key(key);
    std::ostringstream s;
    s.precision(17);
    s << v;
    p->set_value(s.str());
  }

  // Shape (NHWC), datatype and layout of an integer value of the graph. `type` overrides
  // the graph's (a conv's accumulators with negated channels).
  void value(const std::string& name, bool graph_input = false, const IntType* type = nullptr) {
    const Value& v = g_.value(name);
    SQ_CHECK(v.typed, "export --format finn: value '" << name << "' has no integer datatype");
    if (graph_input)
      OnnxGraphWriter::tensor_info(graph_->add_input(), name, nhwc(v.shape));
    else if (name != g_.output)
      OnnxGraphWriter::tensor_info(graph_->add_value_info(), name, nhwc(v.shape));
    annotate_activation(name, type ? *type : v.type);
  }

  void annotate_activation(const std::string& name, const IntType& type) {
    w_.annotate(name, "finn_datatype", type.name());
    w_.annotate(name, "tensor_layout", kNhwc);
  }

  // The channels of a conv whose MultiThreshold counts acc <= t (FINN's count x >= t).
  std::vector<bool> negated_channels(const Node& conv) const {
    const auto cs = g_.consumers(conv.output);
    SQ_CHECK(cs.size() == 1 && cs[0]->op == OpType::MultiThreshold,
             "export --format finn: conv '" << conv.name << "' must feed exactly one MultiThreshold");
    std::vector<bool> neg(conv.conv.out_channels);
    for (int64_t c = 0; c < conv.conv.out_channels; ++c) neg[c] = !cs[0]->mt.thresholds.increasing.at(c);
    return neg;
  }

  void conv(const Node& n) {
    const ConvSpec& c = n.conv;
    const Value& in = g_.value(n.inputs.at(0));
    const int64_t ic = in.shape.at(0);
    const bool depthwise = c.groups > 1;
    SQ_CHECK(c.groups == 1 || (c.groups == ic && c.in_per_group == 1 && c.out_channels == ic),
             "export --format finn: conv '" << n.name << "' has " << c.groups
                                            << " groups; FINN lowers dense and depthwise convolutions only");
    const std::vector<bool> neg = negated_channels(n);
    negated_[n.output] = neg;
    const int64_t k = c.kernel, rows = k * k * ic, oc = c.out_channels;
    // qonnx's LowerConvsToMatMul layout: row (kh * k + kw) * IC + ic, column oc.
    std::vector<float> w(rows * oc, 0.0f);
    std::vector<std::vector<int64_t>> channel_rows;
    for (int64_t o = 0; o < oc; ++o) {
      std::vector<int64_t> codes = c.channel_codes(o);  // [in_per_group, k, k]
      if (neg[o])
        for (int64_t& x : codes) x = -x;
      for (int64_t i = 0; i < c.in_per_group; ++i)
        for (int64_t kh = 0; kh < k; ++kh)
          for (int64_t kw = 0; kw < k; ++kw) {
            const int64_t in_ch = depthwise ? o : i;
            w[((kh * k + kw) * ic + in_ch) * oc + o] = static_cast<float>(codes[(i * k + kh) * k + kw]);
          }
      channel_rows.push_back(std::move(codes));
    }
    std::string x = n.inputs[0];
    if (k > 1 || c.stride > 1 || c.pad > 0) {
      const std::string cols = n.name + ".im2col";
      auto* i2c = w_.node("Im2Col", cols, {x}, cols, kQonnxDomain);
      OnnxGraphWriter::attr(i2c, "stride", std::vector<int64_t>{c.stride, c.stride});
      OnnxGraphWriter::attr(i2c, "kernel_size", std::vector<int64_t>{k, k});
      OnnxGraphWriter::attr(i2c, "input_shape", "(1," + std::to_string(in.shape[1]) + "," + std::to_string(in.shape[2]) +
                                                    "," + std::to_string(ic) + ")");
      OnnxGraphWriter::attr(i2c, "pad_amount", std::vector<int64_t>{c.pad, c.pad, c.pad, c.pad});
      OnnxGraphWriter::attr(i2c, "pad_value", int64_t{0});
      OnnxGraphWriter::attr(i2c, "depthwise", int64_t{depthwise});
      OnnxGraphWriter::attr(i2c, "dilations", std::vector<int64_t>{1, 1});
      const Value& out = g_.value(n.output);
      OnnxGraphWriter::tensor_info(graph_->add_value_info(), cols, {1, out.shape[1], out.shape[2], rows});
      annotate_activation(cols, in.type);
      x = cols;
    }
    const std::string weight = w_.init(n.name + ".weight", {rows, oc}, w, OnnxGraphWriter::Storage::Raw);
    w_.annotate(weight, "finn_datatype", c.weight_type().name());
    if (depthwise)
      w_.annotate(weight, "tensor_sparsity", "{'dw': {'kernel_shape': [" + std::to_string(k) + ", " + std::to_string(k) + "]}}");
    w_.node("MatMul", n.name, {x, weight}, n.output);
    const IntType acc = accumulator_type(channel_rows, in.type);
    value(n.output, false, &acc);
  }

  void multi_threshold(const Node& n) {
    const MultiThreshold& m = n.mt.thresholds;
    const auto neg_it = negated_.find(n.inputs.at(0));
    const int64_t channels = m.channels(), levels = channels ? static_cast<int64_t>(m.thresholds[0].size()) : 0;
    std::vector<float> t;
    t.reserve(channels * levels);
    int64_t lo = 0, hi = 0;
    for (int64_t c = 0; c < channels; ++c) {
      std::vector<int64_t> row = m.thresholds[c];
      const bool negate = neg_it != negated_.end() && neg_it->second.at(c);
      SQ_CHECK(m.increasing[c] || negate, "export --format finn: MultiThreshold '"
                                              << n.name << "' channel " << c
                                              << " decreases and has no conv to negate; FINN's thresholds only count x >= t");
      if (negate) {
        for (int64_t& v : row) v = -v;
        std::reverse(row.begin(), row.end());
      }
      for (int64_t v : row) {
        SQ_CHECK(std::abs(v) < (int64_t{1} << 24), "export --format finn: threshold " << v << " of '" << n.name
                                                                                      << "' is not exact in float32");
        lo = std::min(lo, v);
        hi = std::max(hi, v);
        t.push_back(static_cast<float>(v));
      }
    }
    const std::string thresholds = w_.init(n.name + ".thresholds", {channels, levels}, t, OnnxGraphWriter::Storage::Raw);
    IntType tdt = IntType::for_range(lo, hi);
    if (tdt.is_signed && tdt.bits < 2) tdt.bits = 2;
    w_.annotate(thresholds, "finn_datatype", tdt.name());
    auto* mt = w_.node("MultiThreshold", n.name, {n.inputs.at(0), thresholds}, n.output, kQonnxDomain);
    OnnxGraphWriter::attr(mt, "out_dtype", n.mt.out_type.name());
    OnnxGraphWriter::attr(mt, "out_scale", 1.0f);
    OnnxGraphWriter::attr(mt, "out_bias", static_cast<float>(m.out_offset));
    OnnxGraphWriter::attr(mt, "data_layout", std::string("NHWC"));
    value(n.output);
  }

  const ExportGraph& g_;
  onnx::ModelProto model_;
  onnx::GraphProto* graph_;
  OnnxGraphWriter w_;
  std::map<std::string, std::vector<bool>> negated_;  // conv output -> its negated channels
};

}  // namespace

std::string finn_streamlined_model_bytes(const ExportGraph& streamlined) {
  return FinnStreamlinedBuilder(streamlined).build();
}

void write_finn_streamlined_model(const ExportGraph& streamlined, const std::string& path) {
  write_file_atomic(path, finn_streamlined_model_bytes(streamlined));
}

}  // namespace sq
