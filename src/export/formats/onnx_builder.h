// The small vocabulary both ONNX writers share (export/formats/qonnx.h, export/finn/streamlined_model.h):
// nodes, attributes, float32 initializers added once per name, value infos and qonnx's
// tensor annotations (finn_datatype, tensor_layout, tensor_sparsity), on ONNX's own
// protobuf classes.
#pragma once

#include <onnx/onnx_pb.h>

#include <cstdint>
#include <map>
#include <set>
#include <string>
#include <vector>

namespace sq {

// IR 7, producer spacequant, opsets: ONNX 11 and qonnx's custom ops (domain
// qonnx.custom_op.general, version 1); the graph named `graph_name`.
void start_qonnx_model(onnx::ModelProto& model, const std::string& graph_name);

class OnnxGraphWriter {
 public:
  explicit OnnxGraphWriter(onnx::GraphProto* graph) : graph_(graph) {}

  onnx::NodeProto* node(const std::string& op, const std::string& name, const std::vector<std::string>& inputs,
                        const std::string& output, const std::string& domain = "");

  static void attr(onnx::NodeProto* n, const std::string& name, int64_t v);
  static void attr(onnx::NodeProto* n, const std::string& name, float v);
  static void attr(onnx::NodeProto* n, const std::string& name, const std::string& v);
  static void attr(onnx::NodeProto* n, const std::string& name, const std::vector<int64_t>& v);

  // A float32 initializer, added once per name (later calls return the name). Raw: the
  // values as little-endian raw_data (compact for the large lowered weight matrices)
  // instead of float_data.
  enum class Storage { FloatData, Raw };
  const std::string& init(const std::string& name, const std::vector<int64_t>& dims, const std::vector<float>& values,
                          Storage storage = Storage::FloatData);
  const std::string& scalar(const std::string& name, double v) { return init(name, {}, {static_cast<float>(v)}); }

  // A float tensor's type and shape.
  static void tensor_info(onnx::ValueInfoProto* v, const std::string& name, const std::vector<int64_t>& dims);

  // One key of a tensor's quantization annotation, as qonnx's ModelWrapper writes it
  // (one TensorAnnotation per tensor, keys appended to it).
  void annotate(const std::string& tensor, const std::string& key, const std::string& value);

 private:
  onnx::GraphProto* graph_;
  std::set<std::string> inits_;
  std::map<std::string, int> annotation_of_;  // tensor -> index in quantization_annotation
};

}  // namespace sq
