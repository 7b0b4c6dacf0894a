// `spacequant csim`: C simulation of an exported HLS project (export --format hls)
// against the integer engine of the same export (DIR/int). The project in DIR/hls is
// configured and built with CMake and g++ (the shim stands in for Vitis HLS's types)
// into DIR/hls/build/csim, rebuilt only when its sources changed; each image's input
// codes go through the executable and through the engine, and every output code is
// compared. The executable also counts each unit's clocks per frame, reported next to
// the folding's estimate.
#pragma once

#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

namespace sq {

struct CsimOptions {
  std::string export_dir;
  std::string build_dir;  // default DIR/hls/build
  int jobs = 2;           // compiler processes
};

struct CsimUnitCycles {
  std::string name, kind;
  int64_t estimated = 0;  // the folding's cycles per frame (0: not estimated)
  int64_t simulated = 0;  // the slowest of its loops in csim (with its sliding window)
};

struct CsimReport {
  std::string executable;
  bool rebuilt = false;
  double build_seconds = 0, run_seconds = 0;
  int images = 0;
  int64_t codes = 0, mismatches = 0;
  std::vector<std::string> first_mismatches;  // up to 5, each naming image, channel, pixel, both codes
  std::vector<CsimUnitCycles> units;          // the folded units, then the width converters
  int64_t estimated_cycles = 0, simulated_cycles = 0;  // per frame: the slowest unit
  std::string estimated_bottleneck, simulated_bottleneck;
  std::vector<int32_t> output_codes;  // csim's, [images][C][h][w]
  std::vector<int64_t> output_shape;  // [C, h, w]
  bool bit_exact() const { return images > 0 && mismatches == 0; }
};

// Configures (once) and builds DIR/hls into build_dir; returns the executable's path.
// A failed build is an error naming its log.
std::string build_csim(const std::string& hls_dir, const std::string& build_dir, int jobs, bool* rebuilt = nullptr);

// images: each [3, H, W] float pixels at the export's input size.
CsimReport run_csim(const CsimOptions& o, const std::vector<std::vector<float>>& images);

// Up to `count` images of a dataset split (val, train, test) at the export's input
// size, preprocessed as eval feeds them; the split of the exported checkpoint's run.
std::vector<std::vector<float>> csim_images(const std::string& data, const std::string& export_dir,
                                            const std::string& split, int count);

nlohmann::json csim_report_json(const CsimReport& r);
std::string csim_report_text(const CsimReport& r);

}  // namespace sq
