// `spacequant rtlsim`: cycle-accurate simulation of an exported RTL design
// (export --format rtl) with Verilator, against the integer engine of the same export
// (DIR/int). The design and its test bench (rtl/tb) are verilated into a build directory
// per FIFO configuration, rebuilt only when a source changed; N frames stream in back
// to back, optionally with input bubbles and output backpressure, and every output code
// is compared. Measured, not estimated: the first frame's latency, the steady-state
// frame interval (FPS at the clock), each FIFO's highest occupancy against its depth,
// each block's input and output stall cycles. A design that stops making progress is a
// named deadlock (which FIFOs are full, which empty, which blocks wait), never a hang.
// FIFO sizing by RTL simulation (size_fifos): every FIFO as deep as a frame of its
// stream, each one's highest occupancy over the frames is its depth (as FINN's
// large-FIFO RTL sizing does).
#pragma once

#include <cstdint>
#include <map>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

namespace sq {

struct RtlsimOptions {
  std::string export_dir;
  std::string build_dir;  // default DIR/rtl/build; may be shared (a build per design, made once)
  int jobs = 2;           // Verilator's and the compiler's processes
  double backpressure = 0;  // probability that the output's TREADY is low in a clock
  double bubbles = 0;       // probability that an input beat is held back a clock
  uint64_t seed = 1;
  // FIFO depths: "exported" (the export's), a number (every FIFO), or "STREAM=D,..." /
  // a JSON file {"STREAM": D} overriding some.
  std::string fifo_depths = "exported";
  uint64_t stall_limit = 0;  // clocks without progress that make a deadlock (0: 4 frames' estimated cycles + 10,000)
  bool size_fifos = false;   // deep FIFOs; report each one's highest occupancy as its depth
};

struct RtlsimFifo {
  std::string stream, from, to;
  int64_t depth = 0, max_occupancy = 0, final_occupancy = 0;
  int64_t estimated_depth = 0;  // the export's (the FIFO simulation's)
};

struct RtlsimBlock {
  std::string name, kind;
  int64_t stall_in = 0, stall_out = 0;  // clocks it waited for input / for room
  int64_t frame_stall_in = 0, frame_stall_out = 0;  // the same within the last frame interval
  bool waiting_in = false, waiting_out = false;  // at the end (a deadlock's state)
};

struct RtlsimReport {
  std::string executable;
  bool rebuilt = false;
  double build_seconds = 0, run_seconds = 0;
  int frames = 0;
  int64_t codes = 0, mismatches = 0;
  std::vector<std::string> first_mismatches;
  int64_t cycles = 0;
  int64_t latency_cycles = 0;    // first frame: first input beat to last output beat
  int64_t interval_cycles = 0;   // the last two frames' last output beats apart (0 with one frame)
  double clock_mhz = 0, fps = 0;  // at the design's clock
  int64_t estimated_cycles = 0;  // the folding's cycles per frame
  std::string estimated_bottleneck;
  std::string measured_bottleneck;  // the block stalled least within the last frame interval
  double cycles_per_second = 0;  // simulated clocks per wall second
  int64_t tlast_errors = 0;
  bool deadlock = false;
  std::string deadlock_detail;   // the named state
  std::vector<RtlsimFifo> fifos;
  std::vector<RtlsimBlock> blocks;
  double backpressure = 0, bubbles = 0;
  std::string fifo_depths;
  std::vector<int32_t> output_codes;  // the design's, [frames][C][h][w] (empty after a deadlock)
  std::vector<int64_t> output_shape;  // [C, h, w]
  bool bit_exact() const { return frames > 0 && mismatches == 0 && !deadlock && tlast_errors == 0; }
};

// images: each [3, H, W] float pixels at the export's input size.
RtlsimReport run_rtlsim(const RtlsimOptions& o, const std::vector<std::vector<float>>& images);

// The depths an RTL sizing run measured ({stream: depth}), at least 2 each.
nlohmann::json rtl_fifo_depths(const RtlsimReport& r);

nlohmann::json rtlsim_report_json(const RtlsimReport& r);
std::string rtlsim_report_text(const RtlsimReport& r);

}  // namespace sq
