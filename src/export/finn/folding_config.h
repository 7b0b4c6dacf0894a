// FINN interop: the folding config FINN's ApplyConfig (qonnx.transformation.general)
// applies to the dataflow graph FINN builds from `export --format finn`'s model.onnx.
//
// Node names follow FINN v0.10 (the commit its external check pins, 39f0c9a): after
// SpecializeLayers, GiveUniqueNodeNames names each node "<op_type>_<n>", n counting per
// op_type in graph order. On a non-Versal part with thresholds absorbed into the
// matrix / vector units, FINN's default implementation styles give, per unit:
//   MVAU with a window    FMPadding_rtl (padding > 0), ConvolutionInputGenerator_rtl,
//                         MVAU_hls                          (SIMD: the MVAU's)
//   MVAU, 1x1             MVAU_hls
//   VVAU                  FMPadding_rtl, ConvolutionInputGenerator_rtl (depthwise),
//                         VVAU_hls                          (SIMD: the VVAU's PE)
//   Thresholding          Thresholding_rtl
//   AddStreams, DuplicateStreams   AddStreams_hls, DuplicateStreams_hls
// The graph must be converted with FINN's MobileNet-style step (InferConvInpGen,
// InferVectorVectorActivation, InferQuantizedMatrixVectorActivation,
// InferThresholdingLayer, InferAddStreamsLayer, InferDuplicateStreamsLayer): FINN's
// default step_convert_to_hw infers neither VVAUs nor residual adds.
//
// Every entry sets only attributes that node type has (ApplyConfig raises on any
// other): PE / SIMD, resType, mem_mode, ram_style (+ ram_style_thresholds on the MVAU)
// and inFIFODepths. FINN inserts a unit's input FIFO after the width converter in
// front of its first node, so the depth is the FIFO simulation's occupancy in the words
// of that node's input stream: tokens (pixels) x C / its SIMD or PE, rounded up.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "export/dataflow/fifo_sim.h"
#include "export/dataflow/folding.h"

namespace sq {

struct FinnNode {
  std::string name;     // e.g. "MVAU_hls_3"
  std::string op_type;  // e.g. "MVAU_hls"
  std::string unit;     // the spacequant unit it is part of
  nlohmann::json attributes;
};

// The FINN nodes of the folded pipeline, in graph order.
std::vector<FinnNode> finn_nodes(const FoldingPlan& plan, const FifoSimulation& fifos);

// A simulated FIFO's depth in the consumer's input words (at least 2).
int64_t finn_fifo_depth(const FifoDepth& f, const FoldedUnit& consumer);

// A unit's inFIFODepths: one per input, in its input words (2 where nothing is simulated,
// e.g. from the graph input).
nlohmann::json finn_in_fifo_depths(const FoldedUnit& fu, const FifoSimulation& fifos);

// {"Defaults": {}, "<node>": {attributes}, ...}: ApplyConfig's format.
nlohmann::json finn_folding_config(const std::vector<FinnNode>& nodes);

// FIFO depths per consumer unit in the per-unit folding config ("inFIFODepths", one per
// input, in the consumer's input words as FINN sizes them).
void add_fifo_depths(nlohmann::json& folding_config, const FifoSimulation& sim, const FoldingPlan& plan);

}  // namespace sq
