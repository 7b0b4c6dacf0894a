#include "import/onnx_graph.h"

#include <onnx/onnx_pb.h>

#include <cmath>
#include <cstring>
#include <sstream>

#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace {

template <typename T>
std::vector<double> raw_values(const std::string& raw, const std::string& what) {
  SQ_CHECK(raw.size() % sizeof(T) == 0, what << ": raw_data of " << raw.size() << " bytes is not a whole number of values");
  std::vector<double> out(raw.size() / sizeof(T));
  for (size_t i = 0; i < out.size(); ++i) {
    T v;
    std::memcpy(&v, raw.data() + i * sizeof(T), sizeof(T));
    out[i] = static_cast<double>(v);
  }
  return out;
}

// A tensor's values from its raw_data (little-endian T) or else its typed field.
template <typename T, typename Field>
std::vector<double> values_of(const Field& typed, const std::string& raw, const std::string& what) {
  return raw.empty() ? std::vector<double>(typed.begin(), typed.end()) : raw_values<T>(raw, what);
}

OnnxTensor read_tensor(const onnx::TensorProto& t, const std::string& what) {
  OnnxTensor out;
  out.dims.assign(t.dims().begin(), t.dims().end());
  SQ_CHECK(t.data_location() != onnx::TensorProto::EXTERNAL,
           what << ": tensor '" << t.name() << "' is stored outside the model file (external data): not supported");
  const std::string& raw = t.raw_data();
  const std::string name = what + ": tensor '" + t.name() + "'";
  switch (t.data_type()) {
    case onnx::TensorProto::FLOAT: out.values = values_of<float>(t.float_data(), raw, name); break;
    case onnx::TensorProto::DOUBLE:
      // spacequant's parameters are float32: a double that is not one would be rounded.
      out.values = values_of<double>(t.double_data(), raw, name);
      for (double v : out.values)
        SQ_CHECK(std::isnan(v) || static_cast<double>(static_cast<float>(v)) == v,
                 name << " is double and holds " << v << ", which float32 (spacequant's parameters) cannot hold exactly");
      break;
    case onnx::TensorProto::INT64: out.values = values_of<int64_t>(t.int64_data(), raw, name); break;
    case onnx::TensorProto::INT32: out.values = values_of<int32_t>(t.int32_data(), raw, name); break;
    case onnx::TensorProto::INT8: out.values = values_of<int8_t>(t.int32_data(), raw, name); break;
    case onnx::TensorProto::UINT8: out.values = values_of<uint8_t>(t.int32_data(), raw, name); break;
    default:
      SQ_FAIL(name << " has ONNX data type " << t.data_type()
                   << "; allowed: float, double, int64, int32, int8, uint8");
  }
  SQ_CHECK(static_cast<int64_t>(out.values.size()) == out.numel(),
           name << " holds " << out.values.size() << " values for dims of " << out.numel());
  return out;
}

OnnxAttribute read_attribute(const onnx::AttributeProto& a, const std::string& what) {
  OnnxAttribute out;
  switch (a.type()) {
    case onnx::AttributeProto::INT: out.kind = OnnxAttribute::Int; out.i = a.i(); break;
    case onnx::AttributeProto::FLOAT: out.kind = OnnxAttribute::Float; out.f = a.f(); break;
    case onnx::AttributeProto::STRING: out.kind = OnnxAttribute::String; out.s = a.s(); break;
    case onnx::AttributeProto::INTS:
      out.kind = OnnxAttribute::Ints;
      out.ints.assign(a.ints().begin(), a.ints().end());
      break;
    case onnx::AttributeProto::FLOATS:
      out.kind = OnnxAttribute::Floats;
      out.floats.assign(a.floats().begin(), a.floats().end());
      break;
    case onnx::AttributeProto::TENSOR:
      out.kind = OnnxAttribute::Tensor;
      out.tensor = read_tensor(a.t(), what + " attribute '" + a.name() + "'");
      break;
    default: break;  // graphs, sparse tensors: no node the importer accepts has them
  }
  return out;
}

}  // namespace

int64_t OnnxTensor::numel() const {
  int64_t n = 1;
  for (int64_t d : dims) n *= d;
  return n;
}

std::string OnnxNode::describe() const {
  return op_type + " '" + (name.empty() ? (outputs.empty() ? std::string("?") : outputs[0]) : name) + "'";
}

int64_t OnnxNode::attr_int(const std::string& key, int64_t fallback) const {
  const auto it = attributes.find(key);
  if (it == attributes.end()) return fallback;
  SQ_CHECK(it->second.kind == OnnxAttribute::Int, describe() << ": attribute '" << key << "' is not an integer");
  return it->second.i;
}

double OnnxNode::attr_float(const std::string& key, double fallback) const {
  const auto it = attributes.find(key);
  if (it == attributes.end()) return fallback;
  SQ_CHECK(it->second.kind == OnnxAttribute::Float, describe() << ": attribute '" << key << "' is not a float");
  return it->second.f;
}

std::string OnnxNode::attr_string(const std::string& key, const std::string& fallback) const {
  const auto it = attributes.find(key);
  if (it == attributes.end()) return fallback;
  SQ_CHECK(it->second.kind == OnnxAttribute::String, describe() << ": attribute '" << key << "' is not a string");
  return it->second.s;
}

std::vector<int64_t> OnnxNode::attr_ints(const std::string& key, const std::vector<int64_t>& fallback) const {
  const auto it = attributes.find(key);
  if (it == attributes.end()) return fallback;
  SQ_CHECK(it->second.kind == OnnxAttribute::Ints, describe() << ": attribute '" << key << "' is not a list of integers");
  return it->second.ints;
}

OnnxGraph OnnxGraph::read(const std::string& path) {
  SQ_CHECK(file_exists(path), "--qonnx: '" << path << "' does not exist");
  return parse(read_text_file(path), path);
}

OnnxGraph OnnxGraph::parse(const std::string& bytes, const std::string& where) {
  onnx::ModelProto model;
  SQ_CHECK(model.ParseFromString(bytes), "'" << where << "' is not an ONNX model (protobuf parse failed)");
  SQ_CHECK(model.has_graph(), "'" << where << "' has no graph");
  const onnx::GraphProto& g = model.graph();
  OnnxGraph out;
  out.where_ = where;
  for (const auto& t : g.initializer()) out.constants_[t.name()] = read_tensor(t, "'" + where + "'");
  for (const auto& v : g.input()) {
    if (out.constants_.count(v.name())) continue;  // older exporters list initializers as inputs
    out.inputs_.push_back(v.name());
    std::vector<int64_t> dims;
    if (v.type().has_tensor_type() && v.type().tensor_type().has_shape())
      for (const auto& d : v.type().tensor_type().shape().dim()) dims.push_back(d.has_dim_value() ? d.dim_value() : 0);
    out.input_dims_[v.name()] = dims;
  }
  for (const auto& v : g.output()) out.outputs_.push_back(v.name());
  for (int i = 0; i < g.node_size(); ++i) {
    const onnx::NodeProto& p = g.node(i);
    OnnxNode n;
    n.index = static_cast<int>(out.nodes_.size());
    n.op_type = p.op_type();
    n.domain = p.domain();
    n.name = p.name();
    n.inputs.assign(p.input().begin(), p.input().end());
    n.outputs.assign(p.output().begin(), p.output().end());
    const std::string what = "'" + where + "': " + n.describe();
    for (const auto& a : p.attribute()) n.attributes[a.name()] = read_attribute(a, what);
    if (n.op_type == "Constant" && n.domain.empty()) {
      const auto it = n.attributes.find("value");
      SQ_CHECK(it != n.attributes.end() && it->second.kind == OnnxAttribute::Tensor && n.outputs.size() == 1,
               what << ": only a Constant with a tensor 'value' is supported");
      out.constants_[n.outputs[0]] = it->second.tensor;
      continue;
    }
    if (n.op_type == "Identity" && n.domain.empty() && n.inputs.size() == 1 && n.outputs.size() == 1) {
      out.aliases_[n.outputs[0]] = n.inputs[0];
      continue;
    }
    out.nodes_.push_back(std::move(n));
  }
  for (const OnnxNode& n : out.nodes_) {
    for (const auto& o : n.outputs) out.producers_[o] = n.index;
    for (const auto& in : n.inputs)
      if (!in.empty()) out.consumers_[out.resolve(in)].push_back(n.index);
  }
  return out;
}

const std::vector<int64_t>& OnnxGraph::input_dims(const std::string& name) const { return input_dims_.at(name); }

std::string OnnxGraph::resolve(const std::string& tensor) const {
  std::string t = tensor;
  for (int hops = 0; hops < 1000; ++hops) {
    const auto it = aliases_.find(t);
    if (it == aliases_.end()) return t;
    t = it->second;
  }
  SQ_FAIL("'" << where_ << "': the Identity nodes from '" << tensor << "' form a cycle");
}

bool OnnxGraph::is_constant(const std::string& tensor) const { return constants_.count(resolve(tensor)) > 0; }

const OnnxTensor& OnnxGraph::constant(const std::string& tensor, const std::string& who) const {
  const auto it = constants_.find(resolve(tensor));
  SQ_CHECK(it != constants_.end(), "'" << where_ << "': " << who << " needs '" << tensor
                                       << "' to be a constant (an initializer), but it is computed");
  return it->second;
}

const OnnxNode* OnnxGraph::producer(const std::string& tensor) const {
  const auto it = producers_.find(resolve(tensor));
  return it == producers_.end() ? nullptr : &nodes_[it->second];
}

std::vector<const OnnxNode*> OnnxGraph::consumers(const std::string& tensor) const {
  std::vector<const OnnxNode*> out;
  const auto it = consumers_.find(resolve(tensor));
  if (it != consumers_.end())
    for (int i : it->second) out.push_back(&nodes_[i]);
  return out;
}

}  // namespace sq
