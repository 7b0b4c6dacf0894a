// The export graph: one graph of the quantized backbone, rewritten by small passes
// (export/ir/passes.h) from the Brevitas-style form the model has
//   Quant(input) -> Conv(quantized weights) -> BatchNorm -> Quant -> ... -> Add -> ...
// down to FINN's streamlined integer form
//   Quant(input) -> Conv(integer weights) -> MultiThreshold -> ... -> Add -> ...
// QONNX is emitted from the first form, graph.json + .npy from the second. Node names
// are the layer table's (features.N...); a value is named after the node producing it.
// No libtorch here: the integer engine and the HLS generator use this header alone.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "export/ir/datatype.h"
#include "export/ir/thresholds.h"
#include "quant/requantizer.h"

namespace sq {

enum class OpType { Quant, Conv, BatchNorm, MultiThreshold, Add };
const char* op_type_name(OpType op);  // "Quant", "Conv", ...
OpType parse_op_type(const std::string& name);

// A per-tensor activation quantizer, zero point 0, full range: q = clamp(round(x/s)).
// Unsigned ones follow a ReLU (QONNX: Relu -> Quant(signed=0)).
struct ActQuantSpec {
  double scale = 1;
  int bits = 8;
  bool is_signed = false;
  IntRange range() const { return int_range(bits, is_signed, false); }
};

struct ConvSpec {
  int64_t out_channels = 0, in_per_group = 0, kernel = 1;  // weight [OC, IC/groups, k, k]
  int stride = 1, pad = 0, groups = 1;
  int weight_bits = 8;               // 1: bipolar (+-1 codes)
  std::vector<float> weights;        // float weights (QONNX emits these with their Quant)
  std::vector<int64_t> codes;        // integer weight codes, same layout
  std::vector<double> weight_scale;  // [OC], w^ = code * scale
  int64_t weights_per_channel() const { return in_per_group * kernel * kernel; }
  IntType weight_type() const;
  // Codes of one output channel (its dot products' weights).
  std::vector<int64_t> channel_codes(int64_t oc) const;
};

struct BatchNormSpec {
  std::vector<double> gamma, beta, mean, var;
  double eps = 1e-5;
};

// A MultiThreshold of the integer graph and where it came from: the requantizer that
// its thresholds reproduce exactly (kept to check them and to document the scales).
struct ThresholdSpec {
  Requantizer requant;
  MultiThreshold thresholds;
  IntType out_type;
};

struct Node {
  OpType op = OpType::Quant;
  std::string name;
  std::vector<std::string> inputs;  // value names
  std::string output;               // = name
  ActQuantSpec quant;      // Quant
  ConvSpec conv;           // Conv
  BatchNormSpec bn;        // BatchNorm
  ThresholdSpec mt;        // MultiThreshold
};

struct Value {
  std::string name;
  std::vector<int64_t> shape;  // [C, H, W] (one image)
  // Integer values: codes of `type`, the real value is codes * scale. scale 0: float.
  double scale = 0;
  bool typed = false;
  IntType type;
};

// The float heads after the backbone: GlobalAveragePool, then two Linear layers.
struct LinearSpec {
  int64_t out = 0, in = 0;
  std::vector<float> weight;  // [out, in]
  std::vector<float> bias;    // [out]
};
struct HeadsSpec {
  LinearSpec pos, ori;  // pos: 3 outputs, ori: N^3 soft-classification logits
};

struct ExportGraph {
  std::string input = "input", output;
  std::vector<Node> nodes;  // topological order
  std::map<std::string, Value> values;
  HeadsSpec heads;
  bool streamlined = false;  // after the integer passes

  const Value& value(const std::string& name) const;
  Value& value(const std::string& name);
  const Node& node(const std::string& name) const;
  // The node producing `value`, nullptr for the graph input.
  const Node* producer(const std::string& value) const;
  std::vector<const Node*> consumers(const std::string& value) const;
  // Appends a node and its output value (shape given); returns the node.
  Node& add(Node n, std::vector<int64_t> shape);
};

}  // namespace sq
