// HLS C++ generation: the dataflow design (dataflow/design.h) as finn-hlslib-style C++,
// one call per block in a DATAFLOW top function, streams between them:
//   ConvolutionInputGenerator  before an MVAU / VVAU with a window (k > 1 or stride > 1)
//   MatrixVectorActivate       MVAU at its PE / SIMD, thresholds fused
//   VectorVectorActivate       VVAU (depthwise) at its PE / SIMD
//   Thresholding, AddStreams, DuplicateStreams
//   StreamingDataWidthConverter where a producer's PE differs from its reader's SIMD
// Every unit with memories is a function of its own in params/<unit>.h, defining its
// weights (ap_uint words of SIMD weights, one ROM per PE) and thresholds (exact-width
// ap_int, per PE, channel fold, level) as static const arrays partitioned to the width
// its pipelined loop reads them at and bound to the folding's memory. The top is
// free-running (ap_ctrl_none) with AXI4-Stream ports and TLAST; stream depths are the
// FIFO simulation's. The library (sq_hls/*.h), the g++ shim for ap_int / hls::stream /
// ap_axiu (shim/), the C-simulation driver, its CMakeLists.txt and the Vitis HLS Tcl
// (run_hls.tcl: part and clock from the folding) are written next to them, so the
// directory builds on its own (export/hls/csim.h). No libtorch.
#pragma once

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "export/ir/graph.h"
#include "export/dataflow/design.h"

namespace sq {

// The files of the static part (relative path -> content), embedded into the binary
// from src/export/hls/lib at build time.
const std::vector<std::pair<std::string, std::string>>& hls_library_files();

// Every file of the HLS project (relative to DIR/hls), the static part included:
// top.h, top.cpp, params/*.h, run_hls.tcl and design.json (what csim checks the run
// against).
std::map<std::string, std::string> generate_hls(const ExportGraph& streamlined, const FoldingPlan& plan,
                                                const FifoSimulation& fifos);

}  // namespace sq
