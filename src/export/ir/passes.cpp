#include "export/ir/passes.h"

#include <cmath>
#include <set>

#include "util/error.h"

namespace sq {

namespace {

const Node& only_consumer(const ExportGraph& g, const Node& n, OpType op) {
  const auto cs = g.consumers(n.output);
  SQ_CHECK(cs.size() == 1 && cs[0]->op == op, "export: " << op_type_name(n.op) << " '" << n.name << "' must feed exactly one "
                                                         << op_type_name(op) << " (it feeds " << cs.size() << " nodes)");
  return *cs[0];
}

double integer_input_scale(const ExportGraph& g, const Node& n) {
  const Value& in = g.value(n.inputs.at(0));
  SQ_CHECK(in.scale > 0, "export: " << op_type_name(n.op) << " '" << n.name << "' reads the float value '" << in.name
                                    << "'; only integer codes can go on in the integer graph");
  return in.scale;
}

Node threshold_node(const Node& quant, const std::string& input, Requantizer r) {
  Node mt;
  mt.op = OpType::MultiThreshold;
  mt.name = mt.output = quant.name;  // downstream nodes keep reading the same value
  mt.inputs = {input};
  r.out_scale = quant.quant.scale;
  r.range = quant.quant.range();
  mt.mt.requant = std::move(r);
  mt.mt.out_type = IntType::of_codes(quant.quant.bits, quant.quant.is_signed);
  return mt;
}

}  // namespace

void fold_batchnorm(ExportGraph& g) {
  std::vector<Node> out;
  std::set<std::string> folded;
  for (const Node& n : g.nodes) {
    if (folded.count(n.name)) continue;
    if (n.op != OpType::Conv) {
      out.push_back(n);
      continue;
    }
    const Node& bn = only_consumer(g, n, OpType::BatchNorm);
    const Node& q = only_consumer(g, bn, OpType::Quant);
    const double s_in = integer_input_scale(g, n);
    const int64_t channels = n.conv.out_channels;
    SQ_CHECK(static_cast<int64_t>(bn.bn.gamma.size()) == channels,
             "export: batch norm '" << bn.name << "' has " << bn.bn.gamma.size() << " channels, its conv " << channels);
    // The same function gives the exact evaluation its requantizers (quant/exact_evaluator.cpp).
    Requantizer r = batchnorm_requantizer(n.conv.weight_scale, s_in, bn.bn.gamma, bn.bn.beta, bn.bn.mean, bn.bn.var,
                                          bn.bn.eps);
    out.push_back(n);
    out.push_back(threshold_node(q, n.output, std::move(r)));
    folded.insert(bn.name);
    folded.insert(q.name);
    g.values.erase(bn.output);
  }
  g.nodes = std::move(out);
}

void requant_to_thresholds(ExportGraph& g) {
  for (Node& n : g.nodes) {
    if (n.op != OpType::Quant || n.inputs.at(0) == g.input) continue;
    Requantizer r;
    r.a.assign(g.value(n.inputs[0]).shape.at(0), integer_input_scale(g, n));
    r.b.assign(r.a.size(), 0.0);
    n = threshold_node(n, n.inputs[0], std::move(r));
  }
}

void infer_datatypes(ExportGraph& g) {
  for (const Node& n : g.nodes) {
    auto input_type = [&](size_t i) {
      const Value& v = g.value(n.inputs.at(i));
      SQ_CHECK(v.typed, "export: " << op_type_name(n.op) << " '" << n.name << "' reads '" << v.name
                                   << "', which has no integer datatype");
      return v.type;
    };
    IntType t;
    switch (n.op) {
      case OpType::Quant:
        SQ_CHECK(n.inputs.at(0) == g.input, "export: Quant '" << n.name << "' is left inside the integer graph (run requant_to_thresholds)");
        t = IntType::of_codes(n.quant.bits, n.quant.is_signed);
        break;
      case OpType::Conv: {
        std::vector<std::vector<int64_t>> rows;
        for (int64_t c = 0; c < n.conv.out_channels; ++c) rows.push_back(n.conv.channel_codes(c));
        t = accumulator_type(rows, input_type(0));
        break;
      }
      case OpType::MultiThreshold:
        input_type(0);
        t = n.mt.out_type;
        break;
      case OpType::Add:
        t = add_type(input_type(0), input_type(1));
        break;
      case OpType::BatchNorm:
        SQ_FAIL("export: batch norm '" << n.name << "' is left in the integer graph (run fold_batchnorm)");
    }
    Value& out = g.value(n.output);
    out.type = t;
    out.typed = true;
  }
}

void compute_thresholds(ExportGraph& g) {
  for (Node& n : g.nodes) {
    if (n.op != OpType::MultiThreshold) continue;
    const Value& in = g.value(n.inputs.at(0));
    SQ_CHECK(in.typed, "export: MultiThreshold '" << n.name << "' before infer_datatypes");
    const int64_t channels = n.mt.requant.channels();
    std::vector<AccRange> ranges(channels, AccRange{in.type.min(), in.type.max()});
    const Node* p = g.producer(in.name);
    if (p && p->op == OpType::Conv) {
      const IntType& conv_in = g.value(p->inputs.at(0)).type;
      for (int64_t c = 0; c < channels; ++c) ranges[c] = accumulator_range(p->conv.channel_codes(c), conv_in);
    }
    n.mt.thresholds = fold_thresholds(n.mt.requant, ranges);
  }
}

ExportGraph streamline(ExportGraph g) {
  fold_batchnorm(g);
  requant_to_thresholds(g);
  infer_datatypes(g);
  compute_thresholds(g);
  g.streamlined = true;
  return g;
}

}  // namespace sq
