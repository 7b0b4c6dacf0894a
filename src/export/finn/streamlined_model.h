// `export --format finn`'s finn/model_streamlined.onnx: the integer graph (export/ir/passes.h)
// in the form FINN's streamlining and conv lowering would leave, so that FINN's
// convert-to-hardware transformations take every node as it is:
//   graph input     the input quantizer's codes, UINT8, [1, H, W, 3] (NHWC)
//   conv k>1 or s>1 Im2Col (qonnx.custom_op.general, NHWC, (kh, kw, c) order, zero
//                   padding) -> MatMul by the integer weight codes [k*k*IC, OC];
//                   depthwise: the block-diagonal [k*k*C, C] matrix with the
//                   tensor_sparsity annotation {'dw': {'kernel_shape': [k, k]}}
//                   (qonnx's LowerConvsToMatMul form: InferVectorVectorActivation's cue)
//   conv 1x1        MatMul
//   MultiThreshold  integer thresholds [C, levels], out_bias = the output's least code,
//                   data_layout NHWC: x >= t counts, as FINN's Thresholding fires
//   residual add    Add of two codes of the same type (AddStreams), then a MultiThreshold
//   graph output    the backbone's last codes [1, h, w, C]
// with a finn_datatype and a tensor_layout annotation on every tensor and a shape on
// every value. No float node at all: the input scale and the output scale are model
// metadata (input_scale, output_scale) for the host that feeds codes and reads them.
//
// FINN's thresholds count x >= t only, so a channel whose requantizer decreases (a
// negative batch-norm gamma: our MultiThreshold counts acc <= t) gets its weights and
// thresholds negated: #{k : acc <= t_k} = #{k : -acc >= -t_k}. Values are the same codes
// as the int/ graph's everywhere but at those channels' accumulators, which carry -acc.
// Batch 1 (FINN streams frames one at a time; Im2Col's shape inference assumes it).
#pragma once

#include <string>

#include "export/ir/graph.h"

namespace sq {

std::string finn_streamlined_model_bytes(const ExportGraph& streamlined);
void write_finn_streamlined_model(const ExportGraph& streamlined, const std::string& path);

}  // namespace sq
