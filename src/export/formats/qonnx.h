// `export --format qonnx`: the Brevitas-style graph (docs/export.md) as an ONNX model
// (opset 11, IR 7) through libonnx's protobuf classes. Weights stay float with their
// per-channel Quant / BipolarQuant (scale [OC,1,1,1]); activations are Relu -> Quant
// (unsigned) or Quant (signed, the shared block quantizers); batch norm stays a
// BatchNormalization; custom ops in domain qonnx.custom_op.general. Executing it with
// QONNX semantics gives the fake-quant model's output. Node and tensor names are the
// layer table's.
#pragma once

#include <string>

#include "export/ir/graph.h"

namespace sq {

constexpr const char* kQonnxDomain = "qonnx.custom_op.general";

// `g` is the export graph before streamlining. With `backbone_only` the model ends at
// the backbone's last quantizer; else GlobalAveragePool, Flatten and the two float Gemm
// heads follow (outputs "ori_logits", "pos"). `batch` is the static batch dimension of
// the graph's input and outputs (>= 1): qonnx's executor and FINN's dataflow builds
// need a fixed one, and FINN streams one frame at a time (batch 1).
// The graph input: Float pixels in [0, 1] through the input quantizer as Relu -> Quant
// (Brevitas' QuantReLU form, what qonnx executes on images; FINN converts it into a
// MultiThreshold on the float input), or Codes: the input quantizer's integer codes,
// annotated UINT8 (finn_datatype) and scaled by a Mul, with no quantizer on the graph
// input: what FINN's dataflow build takes (its image examples' form).
enum class QonnxInput { Float, Codes };
std::string qonnx_model_bytes(const ExportGraph& g, bool backbone_only, int64_t batch = 1,
                              QonnxInput input = QonnxInput::Float);
void write_qonnx(const ExportGraph& g, const std::string& path, bool backbone_only, int64_t batch = 1,
                 QonnxInput input = QonnxInput::Float);

}  // namespace sq
