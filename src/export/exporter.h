// `spacequant export`: checkpoint -> export graph -> passes -> each requested format,
// written into a directory that appears whole or not at all (util/fs.h StagedDir):
//   DIR/model.onnx      --format qonnx (export/formats/qonnx.h)
//   DIR/int/            --format int: graph.json + .npy arrays (export/formats/int_format.h)
//   DIR/hls/            --format hls (with int/, which csim compares against):
//                       folding.json (the folding by unit), folding.md (per-unit cycles
//                       and resources, totals against the board, FIFOs)
//                       (export/dataflow/folding.h), and the HLS C++ project: top.cpp,
//                       params/*.h, the sq_hls library, the g++ shim, csim_main.cpp,
//                       CMakeLists.txt, run_hls.tcl, design.json (export/hls/codegen.h)
//   DIR/rtl/            --format rtl (with int/): the same design as synthesizable Verilog,
//                       the module library, spacequant_top.v, mem/*.memh, vivado.tcl, design.json,
//                       the Verilator test bench (export/rtl/codegen.h; rtlsim.h runs it)
//   DIR/finn/           --format finn: model.onnx (the backbone's QONNX with UINT8 code
//                       input, no input Quant: what FINN's ConvertQONNXtoFINN takes),
//                       model_streamlined.onnx (the integer graph in FINN's streamlined
//                       form: export/finn/streamlined_model.h), folding_config.json (FINN's
//                       node names; export/finn/folding_config.h) and build.py (FINN's
//                       build_dataflow for them: export/finn/build_script.h)
//   DIR/export.json     what was exported: checkpoint, bit widths, formats, files
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "export/ir/graph.h"
#include "export/dataflow/fifo_sim.h"
#include "export/dataflow/folding.h"

namespace sq {

enum class ExportFormat { Qonnx, Int, Hls, Rtl, Finn };
// "qonnx,int" -> formats; errors name the value and what is allowed.
std::vector<ExportFormat> parse_export_formats(const std::string& list);

struct ExportOptions {
  std::string checkpoint, out;
  std::vector<ExportFormat> formats{ExportFormat::Qonnx, ExportFormat::Int};
  bool backbone_only = false;  // QONNX without the float heads
  int64_t qonnx_batch = 1;     // QONNX: the static batch dimension (FINN streams frames one by one)
  bool force = false;          // replace an existing non-empty DIR
  // --format hls / rtl / finn: folding for this frame rate at this clock, resources on this board.
  double target_fps = 250, clock_mhz = 187.5;
  std::string board = "zcu104";
  double max_utilization = 0.85;  // of every resource of the board, in the folding
  // > 0: the design for this input size instead of the training's (the weights are the
  // same; the integer graph, the folding and the designs are the deployment's).
  int input_h = 0, input_w = 0;
};

struct ExportResult {
  ExportGraph graph;  // streamlined
  std::optional<FoldingPlan> folding;  // with --format hls
  std::optional<FifoSimulation> fifos;
  std::vector<std::string> files;  // relative to DIR
};

ExportResult export_checkpoint(const ExportOptions& o);

// The folding a quantized checkpoint's design gets at a frame rate (what `export
// --format rtl` writes to folding.md), without writing anything: its resources, fit and
// estimated frame rate. input_h, input_w > 0: at that input size (ExportOptions).
FoldingPlan fold_checkpoint(const std::string& checkpoint, double target_fps, double clock_mhz, const std::string& board,
                            double max_utilization = 0.85, int input_h = 0, int input_w = 0);

// One line per conv: name, weight / accumulator / output datatypes, thresholds.
std::string datatype_report(const ExportGraph& streamlined);

}  // namespace sq
