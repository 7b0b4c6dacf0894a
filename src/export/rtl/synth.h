// `spacequant synth-rtl`: open synthesis of an exported RTL design with Yosys
// (`synth_xilinx -family xcup`, UltraScale+), each block and FIFO out of context
// (rtl/ooc.v wraps each one), several at once; the cells counted per unit beside the
// cost model's estimate (the folding's LUT, BRAM18, DSP), and in total. Yosys's counts
// are an open-synthesis figure, not Vivado's: Yosys maps each block on its own (no
// cross-boundary optimization), its LUT packing and ROM mapping differ from Vivado's.
// Results are cached under rtl/synth/ by a fingerprint of the script, the library and
// the block's memory files.
#pragma once

#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

namespace sq {

// UltraScale+ cells, as Yosys's `stat` lists them, in the resources they take.
struct XilinxCells {
  int64_t lut_logic = 0;  // LUT1..LUT6
  int64_t lutram = 0;     // LUTs used as distributed RAM (RAM32M16: 8, RAM64X1D: 2, ...)
  int64_t srl = 0;        // LUTs used as shift registers (SRL16E, SRLC32E)
  int64_t ff = 0;         // flip-flops (FD*)
  int64_t carry = 0;      // CARRY8 (CARRY4 where Yosys maps those)
  int64_t bram18 = 0;     // RAMB18E2; RAMB36E2 count 2
  int64_t dsp = 0;        // DSP48E2
  int64_t uram = 0;       // URAM288
  int64_t luts() const { return lut_logic + lutram + srl; }
  XilinxCells& operator+=(const XilinxCells& o);
};
// The cells of a Yosys `stat` report (its last "Number of cells" section).
XilinxCells parse_yosys_stat(const std::string& stat);

struct SynthGroup {
  std::string name;  // a unit, "width converters" or "FIFOs"
  std::vector<std::string> blocks;
  XilinxCells cells;
  double est_lut = 0, est_bram18 = 0, est_dsp = 0, est_uram = 0;  // the cost model's
  std::vector<std::string> timed_out;  // its blocks Yosys did not map within the time limit
};

struct SynthReport {
  std::vector<SynthGroup> groups;
  XilinxCells total;
  double est_lut = 0, est_bram18 = 0, est_dsp = 0, est_uram = 0;
  int runs = 0, cached = 0;  // Yosys runs made now / taken from rtl/synth/
  double seconds = 0;
  std::string yosys;  // its version line
  int timeout_s = 0;  // the limit of one Yosys run (0: none)
  int64_t timed_out = 0;  // blocks not mapped within it (not in the totals)
};

struct SynthOptions {
  std::string export_dir;
  int jobs = 2;
  std::vector<std::string> units;  // only these units (empty: all)
  // A Yosys run longer than this is stopped and its block reported as not mapped (0:
  // no limit). Yosys 0.23 maps a large distributed ROM as LUT logic, which can take
  // hours and gigabytes. A block that timed out is retried only under a longer limit.
  int timeout_s = 0;
};

SynthReport synth_rtl(const SynthOptions& o);
nlohmann::json synth_report_json(const SynthReport& r);
std::string synth_report_markdown(const SynthReport& r);

}  // namespace sq
