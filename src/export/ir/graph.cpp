#include "export/ir/graph.h"

#include "util/error.h"

namespace sq {

namespace {
const char* const kOpNames[] = {"Quant", "Conv", "BatchNorm", "MultiThreshold", "Add"};
}

const char* op_type_name(OpType op) { return kOpNames[static_cast<int>(op)]; }

OpType parse_op_type(const std::string& name) {
  for (int i = 0; i < 5; ++i)
    if (name == kOpNames[i]) return static_cast<OpType>(i);
  SQ_FAIL("op '" << name << "' is not an export graph op; allowed: Quant, Conv, BatchNorm, MultiThreshold, Add");
}

IntType ConvSpec::weight_type() const {
  return weight_bits == 1 ? IntType::bipolar_type() : IntType::of_codes(weight_bits, true);
}

std::vector<int64_t> ConvSpec::channel_codes(int64_t oc) const {
  const int64_t n = weights_per_channel();
  SQ_CHECK(oc >= 0 && oc < out_channels && static_cast<int64_t>(codes.size()) == out_channels * n,
           "conv weight codes: channel " << oc << " of " << out_channels);
  return {codes.begin() + oc * n, codes.begin() + (oc + 1) * n};
}

const Value& ExportGraph::value(const std::string& name) const {
  const auto it = values.find(name);
  SQ_CHECK(it != values.end(), "export graph: no value '" << name << "'");
  return it->second;
}

Value& ExportGraph::value(const std::string& name) {
  return const_cast<Value&>(static_cast<const ExportGraph&>(*this).value(name));
}

const Node& ExportGraph::node(const std::string& name) const {
  for (const Node& n : nodes)
    if (n.name == name) return n;
  SQ_FAIL("export graph: no node '" << name << "'");
}

const Node* ExportGraph::producer(const std::string& value) const {
  for (const Node& n : nodes)
    if (n.output == value) return &n;
  return nullptr;
}

std::vector<const Node*> ExportGraph::consumers(const std::string& value) const {
  std::vector<const Node*> out;
  for (const Node& n : nodes)
    for (const auto& in : n.inputs)
      if (in == value) {
        out.push_back(&n);
        break;
      }
  return out;
}

Node& ExportGraph::add(Node n, std::vector<int64_t> shape) {
  SQ_CHECK(!values.count(n.name), "export graph: value '" << n.name << "' defined twice");
  for (const auto& in : n.inputs) value(in);  // inputs must exist: topological order
  n.output = n.name;
  Value v;
  v.name = n.name;
  v.shape = std::move(shape);
  values[v.name] = v;
  nodes.push_back(std::move(n));
  return nodes.back();
}

}  // namespace sq
