// `export --format finn`'s finn/build.py: a FINN build_dataflow configuration for
// model_streamlined.onnx and folding_config.json, run as `python finn/build.py` inside
// FINN's environment (FINN v0.10, commit 39f0c9a, the one the export was checked with).
// Its steps: spacequant's own tidy-up and convert-to-hardware step (FINN's Infer*
// transformations in the order this model needs; FINN's default step_convert_to_hw
// infers neither depthwise VVAUs nor residual adds), then FINN's own steps: dataflow
// partition, specialize layers, apply folding_config.json, minimize bit width, estimate
// reports; with --stage ip also HLS/RTL code generation, IP generation (Vitis HLS),
// FIFOs (our depths, or FINN's sizing with --fifo-depths finn) and the stitched IP
// (Vivado); with --stage bitfile the board's bitfile, driver and deployment package.
// The script says which steps need Vivado / Vitis HLS and stops before them unless asked.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace sq {

struct FinnBuildSettings {
  std::string finn_board;  // FINN's board name (Board::finn_name): "ZCU104", "Ultra96"
  std::string part;        // its FPGA part
  double clock_mhz = 187.5, target_fps = 250;
  int64_t hardware_nodes = 0;  // FINN nodes the conversion must produce (folding_config.json's entries)
};

// The script's text.
std::string finn_build_script(const FinnBuildSettings& s);

// The build steps the script runs at each --stage, in order (the names in the script).
std::vector<std::string> finn_build_steps(const std::string& stage);

}  // namespace sq
