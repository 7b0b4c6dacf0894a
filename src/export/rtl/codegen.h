// Verilog generation: the dataflow design (dataflow/design.h) as synthesizable
// Verilog-2005, one instance per block of the parameterized module library
// (src/export/rtl/files/lib: sq_sliding_window, sq_mvau (MVAU and, DEPTHWISE, VVAU),
// sq_thresholding, sq_add_streams, sq_duplicate_streams, sq_width_converter, sq_fifo,
// sq_axis_output, and their parts sq_rom, sq_activate, sq_out_stage), stitched into
// `spacequant_top` with AXI4-Stream ports (s_axis_*, m_axis_* with TLAST per frame),
// ap_clk and ap_rst_n (active low). The folding's PE / SIMD, memory styles and the FIFO
// sizing's depths are the design's; each sized stream is an sq_fifo whose depth is a
// top parameter (FIFO_<stream>) a simulator or Vivado may override. Memories are
// $readmemh files under mem/ (the top's MEM_DIR). Defining SQ_MONITOR adds two ports
// for simulation: every FIFO's occupancy and every block's input / output stall.
// Written next to them: vivado.tcl (a project for the board's part and clock),
// design.json (blocks, streams, FIFOs, files, the integer graph it was made from) and
// the Verilator test bench (tb/). No libtorch.
#pragma once

#include <map>
#include <string>
#include <utility>
#include <vector>

#include "export/dataflow/design.h"

namespace sq {

// The library and test bench (relative path -> content), embedded into the binary from
// src/export/rtl/files at build time.
const std::vector<std::pair<std::string, std::string>>& rtl_library_files();

// FNV-1a of the library and test bench this binary writes: design.json records it, and
// rtlsim refuses an rtl/ another version wrote.
std::string rtl_library_fingerprint();

// Bits of each FIFO's occupancy on the monitor port.
constexpr int kRtlCountBits = 20;

// Every file of DIR/rtl. `int_graph_fingerprint`: the FNV-1a of int/graph.json, which
// rtlsim checks to refuse an rtl/ made from another graph.
std::map<std::string, std::string> generate_rtl(const ExportGraph& streamlined, const FoldingPlan& plan,
                                                const FifoSimulation& fifos, const std::string& int_graph_fingerprint);

}  // namespace sq
