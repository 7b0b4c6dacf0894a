// An ONNX model read for import: its nodes in graph order, its constant tensors
// (initializers and Constant nodes, float or integer, as float64 values with the float32
// values kept exactly), Identity nodes looked through, and who produces and consumes each
// tensor. Errors name the file and the node or tensor.
#pragma once

#include <cstdint>
#include <map>
#include <set>
#include <string>
#include <vector>

namespace sq {

struct OnnxTensor {
  std::vector<int64_t> dims;
  std::vector<double> values;  // float32 values are exact in float64
  int64_t numel() const;
};

struct OnnxAttribute {
  enum Kind { None, Int, Float, String, Ints, Floats, Tensor } kind = None;
  int64_t i = 0;
  double f = 0;
  std::string s;
  std::vector<int64_t> ints;
  std::vector<double> floats;
  OnnxTensor tensor;
};

struct OnnxNode {
  int index = 0;  // position in the graph
  std::string op_type, domain, name;
  std::vector<std::string> inputs, outputs;
  std::map<std::string, OnnxAttribute> attributes;
  // The attribute or `fallback` when absent; an attribute of another kind is an error.
  int64_t attr_int(const std::string& key, int64_t fallback) const;
  double attr_float(const std::string& key, double fallback) const;
  std::string attr_string(const std::string& key, const std::string& fallback) const;
  std::vector<int64_t> attr_ints(const std::string& key, const std::vector<int64_t>& fallback) const;
  std::string describe() const;  // "Conv 'name'" (the first output when unnamed)
};

class OnnxGraph {
 public:
  // Reads `path` (a serialized onnx.ModelProto).
  static OnnxGraph read(const std::string& path);
  static OnnxGraph parse(const std::string& bytes, const std::string& where);

  const std::string& where() const { return where_; }
  // The graph inputs that are not constants (the image); their dims (0 for a symbolic one).
  const std::vector<std::string>& inputs() const { return inputs_; }
  const std::vector<int64_t>& input_dims(const std::string& name) const;
  const std::vector<std::string>& outputs() const { return outputs_; }
  // Every node but Identity and Constant, in graph order.
  const std::vector<OnnxNode>& nodes() const { return nodes_; }

  // A tensor's name after looking through Identity nodes.
  std::string resolve(const std::string& tensor) const;
  bool is_constant(const std::string& tensor) const;
  // The constant, or an error naming `who` (the node that needs it) and the tensor.
  const OnnxTensor& constant(const std::string& tensor, const std::string& who) const;
  // The node producing a (resolved) tensor, or nullptr (a graph input or a constant).
  const OnnxNode* producer(const std::string& tensor) const;
  // The nodes reading a (resolved) tensor, in graph order.
  std::vector<const OnnxNode*> consumers(const std::string& tensor) const;

 private:
  std::string where_;
  std::vector<std::string> inputs_, outputs_;
  std::map<std::string, std::vector<int64_t>> input_dims_;
  std::vector<OnnxNode> nodes_;
  std::map<std::string, OnnxTensor> constants_;
  std::map<std::string, std::string> aliases_;  // Identity output -> input
  std::map<std::string, int> producers_;
  std::map<std::string, std::vector<int>> consumers_;
};

}  // namespace sq
