// The dataflow pipeline the HLS generator builds from a streamlined export graph, one
// unit per layer as FINN lowers a streamlined graph:
//   Conv + MultiThreshold  -> MVAU (matrix-vector unit with its thresholds; a sliding
//                             window generator in front when k > 1 or stride > 1)
//                          -> VVAU for depthwise convolutions (vector-vector unit)
//   MultiThreshold alone   -> Thresholding (a shared quantizer after a residual add)
//   Add                    -> AddStreams
//   a value read twice     -> DuplicateStreams (the block input of a residual block)
// No libtorch; geometry and datatypes come from the graph.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "export/ir/graph.h"

namespace sq {

enum class UnitKind { MVAU, VVAU, Thresholding, AddStreams, DuplicateStreams };
const char* unit_kind_name(UnitKind k);  // FINN's op names

struct Unit {
  std::string name;                 // the graph node's name (Conv: the layer's)
  UnitKind kind = UnitKind::MVAU;
  std::vector<std::string> inputs;  // producing units, "input" for the pixel stream
  std::vector<std::string> input_values;  // the graph values they carry
  std::string output;               // the graph value this unit's stream carries
  int64_t channels = 0;             // input channels (VVAU and element-wise: C)
  int64_t out_channels = 0;         // MVAU: MH
  int64_t kernel = 1, stride = 1, pad = 0;
  int64_t ifm_h = 0, ifm_w = 0, ofm_h = 0, ofm_w = 0;
  int weight_bits = 0;  // 0 without weights
  int input_bits = 0, acc_bits = 0, output_bits = 0;
  bool input_signed = false;

  int64_t mw() const { return channels * kernel * kernel; }  // MVAU matrix width
  int64_t mh() const { return out_channels; }                // MVAU matrix height
  bool sliding_window() const { return (kernel > 1 || stride > 1) && (kind == UnitKind::MVAU || kind == UnitKind::VVAU); }
  bool has_thresholds() const { return kind == UnitKind::MVAU || kind == UnitKind::VVAU || kind == UnitKind::Thresholding; }
};

std::vector<Unit> dataflow_units(const ExportGraph& streamlined);

// The width of the HLS accumulator (ap_int) of a conv whose accumulator datatype is
// `acc`: its bits, one more when unsigned (the generated MVAU / VVAU accumulate signed).
inline int hls_accumulator_bits(const IntType& acc) { return acc.bits + (acc.is_signed ? 0 : 1); }

}  // namespace sq
