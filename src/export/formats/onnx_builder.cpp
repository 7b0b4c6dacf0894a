#include "export/formats/onnx_builder.h"

#include <cstring>

#include "export/formats/qonnx.h"

namespace sq {

void start_qonnx_model(onnx::ModelProto& model, const std::string& graph_name) {
  model.set_ir_version(7);
  model.set_producer_name("spacequant");
  auto* std_ops = model.add_opset_import();
  std_ops->set_domain("");
  std_ops->set_version(11);
  auto* qonnx_ops = model.add_opset_import();
  qonnx_ops->set_domain(kQonnxDomain);
  qonnx_ops->set_version(1);
  model.mutable_graph()->set_name(graph_name);
}

onnx::NodeProto* OnnxGraphWriter::node(const std::string& op, const std::string& name,
                                       const std::vector<std::string>& inputs, const std::string& output,
                                       const std::string& domain) {
  auto* n = graph_->add_node();
  n->set_op_type(op);
  n->set_name(name);
  if (!domain.empty()) n->set_domain(domain);
  for (const auto& i : inputs) n->add_input(i);
  n->add_output(output);
  return n;
}

void OnnxGraphWriter::attr(onnx::NodeProto* n, const std::string& name, int64_t v) {
  auto* a = n->add_attribute();
  a->set_name(name);
  a->set_type(onnx::AttributeProto::INT);
  a->set_i(v);
}

void OnnxGraphWriter::attr(onnx::NodeProto* n, const std::string& name, float v) {
  auto* a = n->add_attribute();
  a->set_name(name);
  a->set_type(onnx::AttributeProto::FLOAT);
  a->set_f(v);
}

void OnnxGraphWriter::attr(onnx::NodeProto* n, const std::string& name, const std::string& v) {
  auto* a = n->add_attribute();
  a->set_name(name);
  a->set_type(onnx::AttributeProto::STRING);
  a->set_s(v);
}

void OnnxGraphWriter::attr(onnx::NodeProto* n, const std::string& name, const std::vector<int64_t>& v) {
  auto* a = n->add_attribute();
  a->set_name(name);
  a->set_type(onnx::AttributeProto::INTS);
  for (int64_t x : v) a->add_ints(x);
}

const std::string& OnnxGraphWriter::init(const std::string& name, const std::vector<int64_t>& dims,
                                         const std::vector<float>& values, Storage storage) {
  if (inits_.insert(name).second) {
    auto* t = graph_->add_initializer();
    t->set_name(name);
    t->set_data_type(onnx::TensorProto::FLOAT);
    for (int64_t d : dims) t->add_dims(d);
    if (storage == Storage::Raw) {
      static_assert(sizeof(float) == 4, "float32 initializers");
      std::string raw(values.size() * sizeof(float), '\0');  // x86 / ARM: little-endian as ONNX stores it
      if (!values.empty()) std::memcpy(&raw[0], values.data(), raw.size());
      t->set_raw_data(std::move(raw));
    } else {
      for (float v : values) t->add_float_data(v);
    }
  }
  return *inits_.find(name);
}

void OnnxGraphWriter::tensor_info(onnx::ValueInfoProto* v, const std::string& name, const std::vector<int64_t>& dims) {
  v->set_name(name);
  auto* t = v->mutable_type()->mutable_tensor_type();
  t->set_elem_type(onnx::TensorProto::FLOAT);
  auto* shape = t->mutable_shape();
  for (int64_t d : dims) shape->add_dim()->set_dim_value(d);
}

void OnnxGraphWriter::annotate(const std::string& tensor, const std::string& key, const std::string& value) {
  auto it = annotation_of_.find(tensor);
  onnx::TensorAnnotation* a = nullptr;
  if (it == annotation_of_.end()) {
    annotation_of_[tensor] = graph_->quantization_annotation_size();
    a = graph_->add_quantization_annotation();
    a->set_tensor_name(tensor);
  } else {
    a = graph_->mutable_quantization_annotation(it->second);
  }
  auto* kv = a->add_quant_parameter_tensor_names();
  kv->set_key(key);
  kv->set_value(value);
}

}  // namespace sq
