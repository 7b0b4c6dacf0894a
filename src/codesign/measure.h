// The chosen design measured (codesign's last step): the trained checkpoint exported as
// Verilog for its rate and input size, a few frames streamed through it by Verilator
// (every code against the integer engine; the measured frame rate beside the folding's
// estimate), and its blocks synthesized by Yosys (the totals against the board).
//   DIR/export/            export --format rtl (int/, rtl/; rtl/synthesis.md, .json)
//   DIR/design.json        what was exported (checkpoint and its weights' checksum, rate,
//                          clock, board, input size):
//                          the same design is not exported again, so Verilator's build
//                          and Yosys's cache (rtl/synth/) are kept across resumes
//   DIR/rtlsim.json        the simulation's report
// A step that fails (no Verilator, a Yosys error) is recorded with its error; the others
// and the frontier stand.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

namespace sq {

struct DesignMeasurementOptions {
  std::string dir;         // where the export and the reports go
  std::string checkpoint;  // the trained design
  std::string data;        // the dataset whose validation images stream through the Verilog
  double fps = 250, clock_mhz = 187.5;
  std::string board = "zcu104";
  double max_utilization = 0.85;
  int input_h = 0, input_w = 0;  // the deployment's input size (0: the training's)
  int frames = 3;                // rtlsim frames (0: no simulation)
  bool synthesize = true;        // synth-rtl of every block
  int synth_timeout_s = 300;     // one Yosys run's limit
  std::vector<std::string> synth_units;  // only these units' blocks (empty: the whole design)
  int jobs = 2;                  // Verilator's, the compiler's and Yosys's processes
};

// {"export", "rtlsim": {bit_exact, frames, codes, mismatches, fps, estimated_fps, ...} or
// {"error"}, "synthesis": {yosys, cells, utilization, levels, ...} or {"error"}}.
nlohmann::json measure_design(const DesignMeasurementOptions& o);

}  // namespace sq
