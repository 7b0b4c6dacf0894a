// The stream graph of a folded dataflow design: every block the hardware has (the
// folded units, the sliding-window generators in front of them, the width converters
// between a producer's PE and its reader's SIMD, the two AXI4-Stream ends), the streams
// between them with their word widths and FIFO depths, and each unit's memories packed
// as the hardware reads them. Both code generators (hls/codegen.h, rtl/codegen.h) only
// render this one description: neither re-derives what the folding decided.
//   stream words:   element i at bits [i B, (i + 1) B), least significant first;
//   weight words:   [PE][TILES] words of SIMD weights (BIPOLAR: one bit, 1 for +1);
//                   MVAU row nf PE + pe, columns sf SIMD.. of tile nf (MW / SIMD) + sf,
//                   column (ky k + kx) C + ic; VVAU channel nf PE + pe, kernel positions;
//   thresholds:     per PE and channel fold, LEVELS T-bit signed thresholds packed into
//                   one word (level l at bits [l T, (l + 1) T)), channel nf PE + pe.
// No libtorch.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "export/dataflow/fifo_sim.h"
#include "export/dataflow/folding.h"
#include "export/ir/graph.h"

namespace sq {

enum class BlockKind {
  AxisInput,         // the top's input port -> the pixel stream
  SlidingWindow,     // ConvolutionInputGenerator (with the convolution's padding)
  MVAU,              // MatrixVectorActivate
  VVAU,              // VectorVectorActivate (depthwise)
  Thresholding,
  AddStreams,
  DuplicateStreams,
  WidthConverter,    // StreamingDataWidthConverter
  AxisOutput,        // the last stream -> the top's output port (TLAST per frame)
};
const char* block_kind_name(BlockKind k);  // finn-hlslib's names

struct DesignStream {
  std::string var;                 // identifier: s_in, s_u03_<unit>, ..._window, ..._to8, s_out
  int64_t elems = 1;               // elements per word
  int bits = 8;                    // of one element
  bool is_signed = false;
  int64_t elements_per_frame = 0;
  int64_t fifo_depth = 0;          // words, from the FIFO sizing (0: an unsized stream between adjacent blocks)
  int producer = -1, consumer = -1;  // block indices
  int64_t width() const { return elems * bits; }
  int64_t words() const { return elements_per_frame / elems; }
};

// A unit's read-only memories.
struct UnitMemories {
  std::vector<std::string> weight_words;  // [PE][TILES] row-major, hex digits, most significant first
  int64_t weight_width = 0, tiles = 0;    // SIMD x weight bits; (rows / PE)(columns / SIMD)
  bool weights_block_ram = false;
  const MultiThreshold* thresholds = nullptr;  // in the export graph
  int threshold_bits = 0, levels = 0;
  std::vector<std::string> threshold_words;    // [PE][NF] packed, hex digits
  bool thresholds_block_ram = false;
};

struct DesignBlock {
  BlockKind kind = BlockKind::MVAU;
  std::string name;   // the cycle counter's: the unit's, "<conv>.swg", "<from>-><to>.dwc", "input.axis"
  int unit = -1;      // index into the plan's units (a unit and its sliding window); -1 otherwise
  std::string ident;  // of the unit: "u07_features_3_conv_0_0"
  std::vector<int> inputs, outputs;  // stream indices
  int64_t pe = 1, simd = 1;          // the sliding window's SIMD: the words it passes on
  int64_t channels = 0, out_channels = 0, kernel = 1, stride = 1, pad = 0;
  int64_t ifm_h = 1, ifm_w = 1, ofm_h = 1, ofm_w = 1;
  int64_t pixels = 0;                // output pixels of a unit
  bool depthwise = false;            // a sliding window's output order
  int weight_bits = 0;               // 1 for bipolar
  bool bipolar = false, dsp = false;
  int acc_bits = 0, out_bits = 0;
  int64_t out_offset = 0;
  // A width converter in front of an MVAU without a sliding window: the words of one
  // input vector it holds, so that the MVAU, which reads a vector a word a clock at row
  // fold 0, does not wait on a converter that makes a word every few clocks (rtlsim
  // measured that wait; the RTL converter's output buffer is this deep, the HLS stream
  // keeps Vitis's default depth).
  int64_t buffer_words = 0;
  UnitMemories memories;             // MVAU, VVAU, Thresholding
  std::string comment;               // one line: what the unit is
  int64_t mw() const { return channels * kernel * kernel; }
  int64_t k2() const { return kernel * kernel; }
};

struct DataflowDesign {
  const FoldingPlan* plan = nullptr;
  std::vector<DesignStream> streams;  // in declaration order
  std::vector<DesignBlock> blocks;    // in dataflow order (producers first)
  int input_stream = -1, output_stream = -1;
  std::vector<std::string> converters;               // the width converters' names
  std::vector<std::vector<std::string>> counters;    // per plan unit: its blocks' names
  std::vector<int64_t> input_shape, output_shape;    // [C, H, W]
  std::string output_value;
};

DataflowDesign build_dataflow_design(const ExportGraph& streamlined, const FoldingPlan& plan,
                                     const FifoSimulation& fifos);

// The hex digits (most significant first) of a word of values of `bits` each (two's
// complement; bipolar: one bit, 1 for +1), value 0 in the low bits.
std::string pack_word(const std::vector<int64_t>& values, int bits, bool bipolar = false);

}  // namespace sq
