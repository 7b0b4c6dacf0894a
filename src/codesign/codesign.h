// `spacequant codesign`: how fast can a design on this board go at the reference map's
// accuracy? For each frame rate, weight (and activation) bits are allocated from a
// sensitivity sweep under a share of the board's LUT and BRAM18 at that rate (the cost
// model's price of each layer's unit, sensitivity/fpga_budget.h), with controls of
// the same budget (the uniform map with the most bits that fits, random maps of equal
// cost); every map is trained by QAT from one checkpoint with paired seeds and scored
// against the reference (the paper map at 250 FPS) by compare-maps' machinery
// (selection split, report split, bootstrap CIs, TOST margin); each trained design is
// folded at its rate on the board (the whole design: units, width converters, FIFOs),
// which says whether it fits; the chosen design (the answer) is exported and measured by
// rtlsim and synth-rtl (codesign/measure.h). The frontier:
//   DIR/maps/NAME.json        the bit-width maps (r500_alloc, r500_uniform, r500_random1, ...)
//   DIR/compare/              compare-maps' runs, comparison.json and report.md
//   DIR/frontier.json, .md    per rate and design: map, costs, the design's resources and
//                             fit, ESA with its 95% CI, the verdict against the reference;
//                             and the answer: the highest rate whose allocated design
//                             fits and is equivalent to or better than the reference
//   DIR/frontier.png          ESA with 95% CI against the frame rate
//   DIR/chosen/               the chosen design's export, rtlsim.json, rtl/synthesis.md
//   DIR/codesign.json         the config, checked on --resume
// The allocation reads the sensitivities of --method, by default the method the sweep's
// own measurements rank best (its choice and reason are in the frontier).
// Resumable: --resume trains only what is missing (a run killed mid-training continues
// from its last.pt). A rate at which no map fits is reported as such, with what binds.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "sensitivity/compare_maps.h"

namespace sq {

struct CodesignConfig {
  std::string out;
  std::string sensitivity;         // the sweep (directory or results file)
  // Whose sensitivities the allocation reads: qat, ptq, hessian, ..., or auto (the method
  // the sweep's own evidence ranks best: sensitivity/method_choice.h).
  std::string method = "auto";
  std::vector<double> rates{250, 375, 500, 750, 1000};
  std::string board = "zcu104";
  double clock_mhz = 187.5;
  // The allocation's budget: this share of the board's LUT and BRAM18 for the layers'
  // units (the width converters and FIFOs take part of the rest).
  // 0.85 and 2-bit candidates: each unit priced alone holds its weights in block RAM, so
  // the paper map's units alone price 515 BRAM18 (83% of the ZCU104) at 240x240 where the
  // whole folding, moving memories into LUTs, takes 468; at 0.75 with 3..8 bits no map fit.
  double allocation_budget = 0.85;
  double max_utilization = 0.85;   // a design fits when every resource is within this share
  // The designs' input size (0: the size training uses): the allocation prices and the
  // folding folds each layer at it; accuracy is measured at the training's.
  int deploy_h = 0, deploy_w = 0;
  std::vector<int> weight_candidates{2, 3, 4, 6, 8};
  std::vector<int> act_candidates{4};
  int shared_act_bits = 4;
  bool uniform_control = true;
  int random_controls = 1;
  uint64_t control_seed = 1;
  std::string reference = "paper";  // a preset or a bit-width config file
  double reference_fps = 250;
  // The chosen design (the answer's; without one the reference) measured: rtlsim of this
  // many frames (0: none) and synth-rtl of its blocks (codesign/measure.h).
  int measure_frames = 3;
  bool measure_synthesis = true;
  int synth_timeout_s = 300;
  std::vector<std::string> synth_units;  // only these units (empty: every block)
  int jobs = 2;
  CompareMapsConfig compare;  // seeds, train (data, init, epochs, ...), margin, splits; out and maps are set here
  bool resume = false, force = false;
};

// Allocates, trains what is missing, folds and writes the frontier; returns frontier.json.
nlohmann::json run_codesign(const CodesignConfig& c);

// The frontier's Markdown and figure from frontier.json.
std::string frontier_markdown(const nlohmann::json& frontier);
void write_frontier_figure(const nlohmann::json& frontier, const std::string& path);

}  // namespace sq
