// Folding and the FPGA cost model: FINN's formulas on worked examples, divisibility on
// every unit, the cheapest legal folding that meets the budget (against brute force),
// and an impossible target reported with the best frame rate.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>
#include <set>
#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include "export/ir/from_model.h"
#include "export/dataflow/fifo_sim.h"
#include "export/finn/folding_config.h"
#include "export/dataflow/folding.h"
#include "export/dataflow/layer_cost.h"
#include "sensitivity/fpga_budget.h"
#include "export/dataflow/units.h"
#include "export/ir/passes.h"
#include "support/quant_models.h"
#include "support/test_support.h"

namespace {

using namespace sq::test;

sq::Unit mvau_1x1(int64_t cin, int64_t cout, int64_t hw) {
  sq::Unit u;
  u.name = "mvau";
  u.kind = sq::UnitKind::MVAU;
  u.channels = cin;
  u.out_channels = cout;
  u.ifm_h = u.ifm_w = u.ofm_h = u.ofm_w = hw;
  u.weight_bits = 4;
  u.input_bits = 4;
  u.acc_bits = 17;
  u.output_bits = 4;
  return u;
}

TEST(CostModel, BramTableOfFinn) {
  EXPECT_EQ(sq::bram18_for(1, 20000), 2);    // 16384 deep at width 1
  EXPECT_EQ(sq::bram18_for(4, 5000), 2);     // 4096 x 4
  EXPECT_EQ(sq::bram18_for(9, 2048), 1);     // 2048 x 9
  EXPECT_EQ(sq::bram18_for(10, 300), 1);     // 1024 x 18
  EXPECT_EQ(sq::bram18_for(36, 512), 1);     // 512 x 36
  EXPECT_EQ(sq::bram18_for(128, 576), 8);    // deeper than 512: 1024 x 18 blocks, 8 wide
  // The VVAU's variant: the same width classes, 8 / 16 / 32 bits per block.
  EXPECT_EQ(sq::bram18_for_vvau(9, 2048), 2);   // ceil(9 / 8)
  EXPECT_EQ(sq::bram18_for_vvau(18, 300), 2);   // ceil(18 / 16)
  EXPECT_EQ(sq::bram18_for_vvau(36, 512), 2);   // ceil(36 / 32)
  EXPECT_EQ(sq::bram18_for_vvau(4, 5000), 2);   // as the MVAU's below 5 bits
}

TEST(CostModel, MvauWorkedExample) {
  // W = A = 4, MW = 288, MH = 64, PE 4, SIMD 8, accumulator 17 bits, 4-bit output:
  // mult 8 (2 ceil(8/6) - 1) 8 = 192, adder tree 8 (2*8 - 1) = 120, acc 17,
  // thresholds 15 * 17 * ceil(16/64) = 255, comparators 255 ->
  // 60 + 4 (1.6 * 192 + 0.5 * (120 + 17) + 255 + 0.5 * 255) = 60 + 4 * 758.2.
  const sq::Unit u = mvau_1x1(288, 64, 10);
  sq::Folding f{4, 8, false, true};
  EXPECT_EQ(sq::weight_mem_depth(u, f), 576);
  EXPECT_EQ(sq::threshold_mem_depth(u, f), 16);
  sq::Resources r = sq::unit_resources(u, f);
  EXPECT_DOUBLE_EQ(r.lut, 60 + 4 * 758.2);
  EXPECT_DOUBLE_EQ(r.bram18, 8);  // 128 bits x 576 words
  EXPECT_DOUBLE_EQ(r.dsp, 0);
  // In DSPs: no multiplier LUTs, P Q ceil(8/48) = 32 DSPs.
  f.dsp = true;
  r = sq::unit_resources(u, f);
  EXPECT_DOUBLE_EQ(r.lut, 60 + 4 * (758.2 - 1.6 * 192));
  EXPECT_DOUBLE_EQ(r.dsp, 32);
  // Weights as a LUT ROM: + 1.4 P Q W ceil(WMEM / 64) = 1.4 * 128 * 9 LUTs, no BRAM.
  f = {4, 8, false, false};
  r = sq::unit_resources(u, f);
  EXPECT_DOUBLE_EQ(r.lut, 60 + 4 * 758.2 + 1.4 * 128 * 9);
  EXPECT_DOUBLE_EQ(r.bram18, 0);
}

TEST(CostModel, VvauWorkedExampleWithItsSlidingWindow) {
  sq::Unit u;
  u.name = "dw";
  u.kind = sq::UnitKind::VVAU;
  u.channels = u.out_channels = 96;
  u.kernel = 3;
  u.pad = 1;
  u.ifm_h = u.ifm_w = u.ofm_h = u.ofm_w = 10;
  u.weight_bits = 3;
  u.input_bits = 4;
  u.acc_bits = 11;
  u.output_bits = 4;
  const sq::Folding f{6, 1, false, true};
  // The VVAU: mult 1 (2 ceil(7/6) - 1) 7 = 21, adder tree 7 (2 - 1) = 7, acc 11,
  // thresholds 15 * 11 * ceil(16/64) = 165 (TMEM = 96/6), comparators 165; weights in
  // block RAM: 18 bits x 96*9/6 = 144 words, 2 BRAM18
  // (the VVAU table: 16 bits per block in the 10-18-bit class). Line buffer: one memory
  // of k + s = 4 rows of 10*96/6 = 160 words, 640 words of 24 bits: 2 BRAM18 (1024 x 18
  // each, side by side); 340 + 2 * 24 LUTs.
  const sq::Resources r = sq::unit_resources(u, f);
  EXPECT_DOUBLE_EQ(r.lut, 60 + 6 * (1.2 * 21 + 0.5 * (7 + 11) + 165 + 165) + 340 + 48);
  EXPECT_DOUBLE_EQ(r.bram18, 2 + 2);
  const sq::Resources window = sq::sliding_window_resources(u, f);
  EXPECT_DOUBLE_EQ(window.lut, 340 + 48);
  EXPECT_DOUBLE_EQ(window.bram18, 2);
  // cycles: VVAU 96 * 9 / 6 * 100 = 14400; window 10 * max(10*9*96, 10*96)/6 + 10*3*96/6 = 14880.
  EXPECT_EQ(sq::unit_cycles(u, f), 14880);
}

// The width-converter and FIFO estimates (calibrated on Yosys), by hand.
TEST(CostModel, ConvertersAndFifosAsCalibrated) {
  // LUT RAMs: up to 32 words 8 LUTs per 14 bits, deeper 8 per 7 bits per 64 words.
  EXPECT_EQ(sq::lutram_luts(16, 2), 16);
  EXPECT_EQ(sq::lutram_luts(14, 32), 8);
  EXPECT_EQ(sq::lutram_luts(24, 100), 2 * 4 * 8);
  // 24 -> 16 bits: lcm 48, three words out: 48 scatter LUTs; its output stage of 2
  // words of 16 bits 16 LUTRAM LUTs, and 6 ceil(log2 3) + 12 for its counters.
  EXPECT_DOUBLE_EQ(sq::converter_cost(24, 16).lut, 48 + 16 + 6 * 2 + 12);
  // 8 -> 32 (lcm = out: no scatter), holding 10 more words: 12 words of 32 bits.
  EXPECT_DOUBLE_EQ(sq::converter_cost(8, 32, 10).lut, 24 + 6 * 4 + 12);
  // 100 x 32 bits in LUT RAM: 1.8 * (2 banks * 5 * 8) + 5 ceil(log2 101) - 8.
  EXPECT_DOUBLE_EQ(sq::fifo_cost(32, 100).lut, 1.8 * 80 + 5 * 7 - 8);
  EXPECT_DOUBLE_EQ(sq::fifo_cost(32, 100).bram18, 0);
  // 1000 words deep: block RAM, 2 x 1024x18 blocks side by side, and its counters.
  EXPECT_DOUBLE_EQ(sq::fifo_cost(32, 1000).bram18, 2);
  EXPECT_DOUBLE_EQ(sq::fifo_cost(32, 1000).lut, 40 + 2 * 10);
}

// resType dsp only for products Yosys maps to a DSP48E2: 9 bits or more.
TEST(CostModel, DspMultipliesStartAtNineProductBits) {
  sq::Unit u = mvau_1x1(32, 64, 10);
  u.weight_bits = 4;
  u.input_bits = 4;
  u.input_signed = false;  // 4 x (4 + 1) bits: 9
  EXPECT_EQ(sq::product_bits(u), 9);
  EXPECT_TRUE(sq::dsp_multiplies(u));
  u.input_signed = true;  // 4 x 4: 8, in LUTs
  EXPECT_FALSE(sq::dsp_multiplies(u));
  u.weight_bits = 3;
  u.input_signed = false;
  EXPECT_FALSE(sq::dsp_multiplies(u));
  for (const sq::Folding& f : sq::legal_foldings(u)) EXPECT_FALSE(f.dsp);
  u.weight_bits = 8;
  u.input_bits = 8;
  EXPECT_TRUE(sq::dsp_multiplies(u));
  bool some_dsp = false;
  for (const sq::Folding& f : sq::legal_foldings(u)) some_dsp = some_dsp || f.dsp;
  EXPECT_TRUE(some_dsp);
}

TEST(Folding, CheapestLegalFoldingThatMeetsTheBudget) {
  const sq::Board board = sq::board_by_name("zcu104");
  const sq::Unit u = mvau_1x1(32, 64, 10);
  // 100 MHz / 1000 FPS = 100,000 cycles: (64/PE)(32/SIMD) 100 <= 1e5 needs PE SIMD >= 4.
  const sq::FoldingPlan p = sq::solve_folding({u}, 1000, 100, board);
  ASSERT_EQ(p.units.size(), 1u);
  const auto& f = p.units[0].folding;
  EXPECT_EQ(p.budget_cycles, 100000);
  EXPECT_EQ(64 % f.pe, 0);
  EXPECT_EQ(32 % f.simd, 0);
  EXPECT_EQ(f.pe * f.simd, 4);
  EXPECT_TRUE(p.meets_target);
  EXPECT_EQ(p.cycles_per_frame, 64 * 32 * 100 / 4);
  // No folding that meets the budget takes a smaller largest share of the board.
  auto largest_share = [&](const sq::Resources& r) {
    return std::max({r.lut / board.capacity.lut, r.bram18 / board.capacity.bram18, r.dsp / board.capacity.dsp});
  };
  EXPECT_DOUBLE_EQ(p.utilization, largest_share(p.units[0].resources));
  for (const sq::Folding& g : sq::legal_foldings(u)) {
    if (sq::unit_cycles(u, g) > p.budget_cycles) continue;
    EXPECT_GE(largest_share(sq::unit_resources(u, g)), p.utilization - 1e-12)
        << "PE " << g.pe << " SIMD " << g.simd << " takes less of the board and meets the budget";
  }
}

TEST(Folding, ImpossibleTargetReportsTheBestFrameRate) {
  const sq::Unit u = mvau_1x1(32, 64, 10);
  const sq::FoldingPlan p = sq::solve_folding({u}, 1e9, 100, sq::board_by_name("zcu104"));
  EXPECT_FALSE(p.meets_target);
  const auto& f = p.units[0].folding;
  EXPECT_EQ(f.pe, 64);  // fully parallel: 100 cycles per frame
  EXPECT_EQ(f.simd, 32);
  EXPECT_EQ(p.cycles_per_frame, 100);
  EXPECT_DOUBLE_EQ(p.fps, 1e6);
  EXPECT_EQ(p.bottleneck, "mvau");
  EXPECT_NE(sq::folding_report(p).find("TARGET NOT MET"), std::string::npos);
}

TEST(Folding, WholeModelFoldsLegallyAndWritesFinnConfig) {
  auto c = small_config();
  auto m = trained_like("paper", c);
  const sq::ExportGraph g = sq::streamline(sq::build_export_graph(*m));
  const auto units = sq::dataflow_units(g);
  int mvau = 0, vvau = 0, thr = 0, add = 0, dup = 0;
  for (const auto& u : units) {
    mvau += u.kind == sq::UnitKind::MVAU;
    vvau += u.kind == sq::UnitKind::VVAU;
    thr += u.kind == sq::UnitKind::Thresholding;
    add += u.kind == sq::UnitKind::AddStreams;
    dup += u.kind == sq::UnitKind::DuplicateStreams;
  }
  EXPECT_EQ(mvau, 52 - 17);  // all but the depthwise convs
  EXPECT_EQ(vvau, 17);
  EXPECT_EQ(add, 10);
  EXPECT_EQ(dup, 10);      // each residual block's input, read by the add and the block
  // Block inputs requantized to the block's shared quantizer: block 1 (after features.0)
  // and the 10 blocks after a residual add; the other 6 get it from the projection.
  EXPECT_EQ(thr, 11);
  const sq::FoldingPlan p = sq::solve_folding(units, 2000, 187.5, sq::board_by_name("zcu104"));
  EXPECT_TRUE(p.meets_target) << sq::folding_report(p);
  for (const auto& fu : p.units) {
    const sq::Unit& u = fu.unit;
    if (u.kind == sq::UnitKind::MVAU) {
      EXPECT_EQ(u.mh() % fu.folding.pe, 0) << u.name;
      EXPECT_EQ(u.mw() % fu.folding.simd, 0) << u.name;
      if (u.sliding_window()) {
        EXPECT_EQ(u.channels % fu.folding.simd, 0) << u.name;
      }
    } else if (u.kind == sq::UnitKind::VVAU) {
      EXPECT_EQ(u.channels % fu.folding.pe, 0) << u.name;
      EXPECT_EQ(9 % fu.folding.simd, 0) << u.name;
    } else {
      EXPECT_EQ(u.channels % fu.folding.pe, 0) << u.name;
    }
    EXPECT_LE(fu.cycles, p.budget_cycles) << u.name;
  }
  const nlohmann::json j = sq::folding_config_json(p);
  ASSERT_TRUE(j.contains("Defaults"));
  EXPECT_FALSE(j["features.0.0"].contains("op_type"));  // ApplyConfig sets every key as an attribute
  EXPECT_TRUE(j["features.0.0"].contains("SIMD") && j["features.0.0"].contains("resType"));
  EXPECT_EQ(j["features.0.0.swg"]["SIMD"], j["features.0.0"]["SIMD"]);
  EXPECT_EQ(j["features.1.conv.0.0.swg"]["SIMD"], j["features.1.conv.0.0"]["PE"]);  // depthwise: SIMD = PE
  EXPECT_NE(error_of([] { sq::board_by_name("pynq"); }).find("zcu104"), std::string::npos);
}

// FINN's folding config: node names as FINN's GiveUniqueNodeNames gives them after
// SpecializeLayers (per op_type, in graph order), each entry only attributes that node
// type has, with values it allows; padding nodes at their window's SIMD; FIFO depths
// in the words of the stream FINN puts the FIFO on.
TEST(FinnConfig, NodeNamesAttributesAndFifoDepthsAsFinnReadsThem) {
  auto c = small_config();
  auto m = trained_like("paper", c);
  const sq::ExportGraph g = sq::streamline(sq::build_export_graph(*m));
  const sq::FoldingPlan p = sq::solve_folding(sq::dataflow_units(g), 3000, 187.5, sq::board_by_name("zcu104"));
  const sq::FifoSimulation fifos = sq::simulate_fifos(p);
  const auto nodes = sq::finn_nodes(p, fifos);
  const nlohmann::json cfg = sq::finn_folding_config(nodes);
  ASSERT_TRUE(cfg.contains("Defaults"));
  // The attributes of each node type (FINN's get_nodeattr_types) this config may set.
  const std::map<std::string, std::set<std::string>> allowed = {
      {"MVAU_hls", {"PE", "SIMD", "resType", "mem_mode", "ram_style", "ram_style_thresholds", "inFIFODepths"}},
      {"VVAU_hls", {"PE", "SIMD", "resType", "mem_mode", "ram_style", "inFIFODepths"}},
      {"ConvolutionInputGenerator_rtl", {"SIMD", "ram_style", "parallel_window", "inFIFODepths"}},
      {"FMPadding_rtl", {"SIMD", "inFIFODepths"}},
      {"Thresholding_rtl", {"PE", "inFIFODepths"}},
      {"AddStreams_hls", {"PE", "inFIFODepths"}},
      {"DuplicateStreams_hls", {"PE", "inFIFODepths"}}};
  std::map<std::string, int> seen;
  const sq::FinnNode* previous = nullptr;
  for (const sq::FinnNode& n : nodes) {
    SCOPED_TRACE(n.name);
    ASSERT_TRUE(allowed.count(n.op_type));
    EXPECT_EQ(n.name, n.op_type + "_" + std::to_string(seen[n.op_type]++));
    ASSERT_TRUE(cfg.contains(n.name));
    for (const auto& [key, value] : cfg[n.name].items()) EXPECT_TRUE(allowed.at(n.op_type).count(key)) << key;
    if (cfg[n.name].contains("resType")) {
      EXPECT_TRUE(cfg[n.name]["resType"] == "lut" || cfg[n.name]["resType"] == "dsp");
    }
    if (cfg[n.name].contains("ram_style")) {
      EXPECT_TRUE(cfg[n.name]["ram_style"] == "block" || cfg[n.name]["ram_style"] == "distributed");
    }
    if (n.op_type == "ConvolutionInputGenerator_rtl") {  // after its padding, same SIMD
      ASSERT_TRUE(previous && previous->op_type == "FMPadding_rtl" && previous->unit == n.unit);
      EXPECT_EQ(cfg[previous->name]["SIMD"], cfg[n.name]["SIMD"]);
    }
    previous = &n;
  }
  EXPECT_EQ(seen["MVAU_hls"] + seen["VVAU_hls"], 52);
  EXPECT_EQ(seen["VVAU_hls"], 17);
  EXPECT_EQ(seen["FMPadding_rtl"], 18);  // the first conv and every depthwise conv pad
  EXPECT_EQ(seen["AddStreams_hls"], 10);
  // The depthwise window streams PE channels: SWG SIMD = VVAU PE; an MVAU's = its SIMD.
  for (size_t i = 1; i < nodes.size(); ++i) {
    if (nodes[i - 1].op_type != "ConvolutionInputGenerator_rtl") continue;
    EXPECT_EQ(cfg[nodes[i - 1].name]["SIMD"], cfg[nodes[i].name][nodes[i].op_type == "VVAU_hls" ? "PE" : "SIMD"]);
  }

  // Depth by hand: 5 pixels of 24 channels held, read 8 (then 3) channels a word.
  sq::FoldedUnit reader;
  reader.unit.kind = sq::UnitKind::MVAU;
  reader.unit.channels = 24;
  reader.folding.simd = 8;
  sq::FifoDepth f;
  f.depth_tokens = 5;
  EXPECT_EQ(sq::finn_fifo_depth(f, reader), 15);
  reader.folding.simd = 3;
  EXPECT_EQ(sq::finn_fifo_depth(f, reader), 40);
  reader.unit.kind = sq::UnitKind::VVAU;  // a VVAU's stream is PE channels wide
  reader.folding.pe = 16;
  EXPECT_EQ(sq::finn_fifo_depth(f, reader), 8);  // ceil(120 / 16)
  // Every simulated FIFO lands on its consumer's first FINN node, at its input.
  int checked = 0;
  for (const sq::FifoDepth& d : fifos.fifos) {
    const auto first = std::find_if(nodes.begin(), nodes.end(), [&](const sq::FinnNode& n) { return n.unit == d.to; });
    ASSERT_NE(first, nodes.end());
    const auto fu = std::find_if(p.units.begin(), p.units.end(), [&](const sq::FoldedUnit& u) { return u.unit.name == d.to; });
    const int64_t elems = fu->unit.kind == sq::UnitKind::MVAU ? fu->folding.simd : fu->folding.pe;
    const int64_t words = (d.depth_tokens * fu->unit.channels + elems - 1) / elems;
    EXPECT_EQ(cfg[first->name]["inFIFODepths"][d.input].get<int64_t>(), std::max<int64_t>(2, words)) << d.to;
    ++checked;
  }
  EXPECT_GT(checked, 50);
}

// The paper's design: Mobile-URSONet (width 1.0) at 240x240 with the paper's bit widths,
// 250 FPS at 187.5 MHz on the ZCU104. The folding meets the target with every resource
// (units, width converters and FIFOs together) within 85% of the board; a limit it
// cannot meet is reported with the highest frame rate that fits.
TEST(Folding, PaperDesignFitsTheZcu104WithHeadroom) {
  sq::ModelConfig c;
  c.image_h = c.image_w = 240;
  c.ori_bins = 4;
  auto m = trained_like("paper", c);
  const auto units = sq::dataflow_units(sq::streamline(sq::build_export_graph(*m)));
  const sq::Board zcu104 = sq::board_by_name("zcu104");
  const sq::FoldingPlan p = sq::solve_folding(units, 250, 187.5, zcu104);
  const std::string report = sq::folding_report(p);
  std::printf("%s", report.substr(report.find("| unit type")).c_str());
  EXPECT_TRUE(p.meets_target);
  EXPECT_TRUE(p.fits);
  EXPECT_LE(p.total.lut, 0.85 * zcu104.capacity.lut);
  EXPECT_LE(p.total.bram18, 0.85 * zcu104.capacity.bram18);
  EXPECT_LE(p.total.dsp, 0.85 * zcu104.capacity.dsp);
  EXPECT_GT(p.converter_count, 0);
  EXPECT_GT(p.fifo_count, 50);
  EXPECT_GT(p.fifos.lut + p.fifos.bram18, 0);  // the FIFOs are in the totals
  EXPECT_NEAR(p.total.lut, p.units_total.lut + p.converters.lut + p.fifos.lut, 1e-6);
  EXPECT_NE(report.find("fits"), std::string::npos);

  // A frame rate the board cannot hold: the plan says so and names the highest that fits.
  const sq::FoldingPlan fast = sq::solve_folding(units, 2000, 187.5, zcu104);
  EXPECT_FALSE(fast.fits && fast.meets_target);
  EXPECT_GT(fast.max_fitting_fps, 250);
  EXPECT_LT(fast.max_fitting_fps, 2000);
  const sq::FoldingPlan at = sq::solve_folding(units, fast.max_fitting_fps, 187.5, zcu104);
  EXPECT_TRUE(at.fits && at.meets_target) << sq::folding_report(at);
  EXPECT_NE(sq::folding_report(fast).find("highest frame rate that fits within 85%"), std::string::npos);
  std::printf("2000 FPS asked: %.1f FPS fit (%s over the limit at 2000)\n", fast.max_fitting_fps, fast.binding.c_str());
  // A limit no folding meets says so.
  const sq::FoldingPlan none = sq::solve_folding(units, 250, 187.5, zcu104, 0.05);
  EXPECT_EQ(none.max_fitting_fps, 0);
  EXPECT_NE(sq::folding_report(none).find("no frame rate fits within 5%"), std::string::npos);
}

sq::UnitTiming timing(const std::string& name, std::vector<std::string> inputs, int64_t h, int64_t w,
                      double read, double compute, int64_t kernel = 1) {
  sq::UnitTiming t;
  t.name = name;
  t.inputs = std::move(inputs);
  t.in_h = t.out_h = h;
  t.in_w = t.out_w = w;
  t.kernel = kernel;
  t.pad = kernel / 2;
  t.read = read;
  t.compute = compute;
  t.token_bits = 16;
  return t;
}

TEST(FifoSimulation, TwoUnitsWithKnownRatesGiveTheDepthByHand) {
  // All 10 input tokens at time 0. A (1 cycle per token) delivers token j at j + 2;
  // B (3 cycles per token, one-token buffer) takes token 0 at 2 and token j at 3j.
  // When A is done (t = 11) it has delivered 10 and B taken 4 (at 2, 3, 6, 9): depth 6.
  const auto sim = sq::simulate_fifos({timing("A", {"input"}, 1, 10, 1, 1), timing("B", {"A"}, 1, 10, 1, 3)}, 1, 0);
  ASSERT_EQ(sim.fifos.size(), 1u);
  EXPECT_EQ(sim.fifos[0].from, "A");
  EXPECT_EQ(sim.fifos[0].to, "B");
  EXPECT_EQ(sim.fifos[0].depth_tokens, 6);
  EXPECT_EQ(sim.fifos[0].bits, 6 * 16);
  // Matched rates need no more than the minimum depth.
  const auto even = sq::simulate_fifos({timing("A", {"input"}, 1, 10, 1, 3), timing("B", {"A"}, 1, 10, 1, 3)}, 2, 3);
  EXPECT_EQ(even.fifos[0].depth_tokens, 2);
  EXPECT_EQ(even.frame_interval, 30);  // 10 tokens x 3 cycles
}

TEST(FifoSimulation, ResidualShortcutNeedsADeeperFifoThanTheStraightPath) {
  // dup -> 3x3 conv -> add, and dup -> add directly, 8x8 pixels at one token per cycle.
  const std::vector<sq::UnitTiming> units = {timing("dup", {"input"}, 8, 8, 1, 1), timing("conv", {"dup"}, 8, 8, 1, 1, 3),
                                             timing("add", {"dup", "conv"}, 8, 8, 1, 1)};
  const auto sim = sq::simulate_fifos(units, 2, 1);
  int64_t shortcut = 0, straight = 0;
  for (const auto& f : sim.fifos) {
    if (f.from == "dup" && f.to == "add") shortcut = f.depth_tokens;
    if (f.from == "dup" && f.to == "conv") straight = f.depth_tokens;
  }
  // The add waits for the conv, whose window needs a row and a pixel ahead.
  EXPECT_GT(shortcut, straight);
  EXPECT_GE(shortcut, 8 + 1);
  EXPECT_GT(sim.total_bits, 0);
}

TEST(FifoSimulation, WholeModelFifos) {
  auto c = small_config();
  auto m = trained_like("paper", c);
  const sq::ExportGraph g = sq::streamline(sq::build_export_graph(*m));
  const sq::FoldingPlan p = sq::solve_folding(sq::dataflow_units(g), 2000, 187.5, sq::board_by_name("zcu104"));
  const auto sim = sq::simulate_fifos(p, 3);
  EXPECT_GE(sim.fifos.size(), p.units.size() - 1);
  for (const auto& f : sim.fifos) EXPECT_GE(f.depth_tokens, 2) << f.from << " -> " << f.to;
  // Steady state: frames come out at the bottleneck's rate (within a few per cent).
  EXPECT_NEAR(static_cast<double>(sim.frame_interval), static_cast<double>(p.cycles_per_frame), 0.05 * p.cycles_per_frame);
  // Shortcut FIFOs of residual blocks are the deep ones.
  int64_t deepest = 0;
  std::string deepest_to;
  for (const auto& f : sim.fifos)
    if (f.depth_tokens > deepest) {
      deepest = f.depth_tokens;
      deepest_to = f.to;
    }
  EXPECT_NE(deepest_to.find(".add"), std::string::npos) << deepest_to;
}

}  // namespace

namespace {

TEST(FpgaBudget, CostsGrowWithBitsAndTheAllocationFitsLutAndBramOfTheBoard) {
  const sq::LayerTable table = sq::LayerTable::build(sq::ModelConfig{});
  const std::vector<int> wc = {3, 4, 6, 8}, ac = {4, 6, 8};
  const sq::Board board = sq::board_by_name("zcu104");
  const sq::BudgetCosts fpga = sq::fpga_costs(table, wc, ac, {250, 187.5, board});
  ASSERT_EQ(fpga.units, (std::vector<std::string>{"LUT", "BRAM18"}));
  int64_t lut3 = 0, lut8 = 0, bram3 = 0, bram8 = 0;
  for (const auto& l : table.layers()) {
    const auto c3 = fpga.cost(l.index, 3, 4), c8 = fpga.cost(l.index, 8, 8);
    EXPECT_LE(c3[0], c8[0]) << l.name;
    lut3 += c3[0];
    lut8 += c8[0];
    bram3 += c3[1];
    bram8 += c8[1];
  }
  EXPECT_LT(lut3, lut8);
  EXPECT_LT(bram3, bram8);
  // Layer 1 is the most sensitive in weights and layer 4 in activations; the rest mildly.
  std::vector<sq::LayerCost> costs(52);
  for (int i = 0; i < 52; ++i) {
    costs[i].params = table.at(i).params;
    costs[i].delta_at[1] = i == 1 ? 2.0 : i == 0 ? 1.0 : i == 2 ? 0.8 : 0.01;
    costs[i].act_delta_at[4] = i == 4 ? 1.0 : 0.001;
  }
  sq::AllocationRequest req;
  req.weight_candidates = wc;
  req.act_candidates = ac;
  const std::vector<double> budget = {0.5 * static_cast<double>(lut3 + lut8), 0.5 * static_cast<double>(bram3 + bram8)};
  const sq::Allocation a = sq::allocate_with_costs(costs, table, fpga, budget, req);
  double lut = 0, bram = 0;
  for (int i = 0; i < 52; ++i) {
    const auto c = fpga.cost(i, a.weight_bits[i], a.act_bits[i]);
    lut += c[0];
    bram += c[1];
  }
  ASSERT_EQ(a.budget_used.size(), 2u);
  EXPECT_DOUBLE_EQ(lut, a.budget_used[0]);
  EXPECT_DOUBLE_EQ(bram, a.budget_used[1]);
  EXPECT_LE(lut, budget[0]);
  EXPECT_LE(bram, budget[1]);
  EXPECT_EQ(a.weight_bits[1], 8);  // the most sensitive layer gets the most bits
  EXPECT_EQ(a.act_bits[4], 8);     // and the most sensitive activation
  EXPECT_EQ(a.config.layer(4).act_bits, 8);
  // A projection's activation is the shared quantizer's.
  EXPECT_EQ(a.act_bits[2], req.shared_act_bits);
  EXPECT_NE(sq::test::error_of([&] { sq::allocate_with_costs(costs, table, fpga, {0.5 * lut3, 1e9}, req); }).find("LUT"),
            std::string::npos);
  // A budget exactly the resources of one map (all 4-bit) is met, however tight.
  std::vector<double> exact(2, 0.0);
  for (int i = 0; i < 52; ++i) {
    const auto c = fpga.cost(i, 4, 4);
    exact[0] += c[0];
    exact[1] += c[1];
  }
  const sq::Allocation tight = sq::allocate_with_costs(costs, table, fpga, exact, req);
  EXPECT_LE(tight.budget_used[0], exact[0]);
  EXPECT_LE(tight.budget_used[1], exact[1]);
  // Activation bits cost nothing in weight memory: candidates there are an error.
  EXPECT_NE(sq::test::error_of([&] {
              sq::allocate_with_costs(costs, table, sq::weight_memory_costs(table), {1e9}, req);
            }).find("price"),
            std::string::npos);
}

}  // namespace

TEST(Folding, LutMemoriesNoDeeperThanTheTimingAllows) {
  // 1x1, 512 -> 256 channels: at PE = SIMD = 1 the weights are 131,072 words deep.
  const sq::Unit u = mvau_1x1(512, 256, 4);
  bool shallow_distributed = false, deep_block = false;
  for (const sq::Folding& f : sq::legal_foldings(u)) {
    const int64_t depth = sq::weight_mem_depth(u, f);
    if (!f.block_ram) {
      EXPECT_LE(depth, sq::kMaxDistributedDepth) << "PE " << f.pe << " SIMD " << f.simd << " in LUTs";
      shallow_distributed = true;
    }
    if (f.block_ram && depth > sq::kMaxDistributedDepth) deep_block = true;
    if (u.has_thresholds() && !f.thresholds_block_ram)
      EXPECT_LE(sq::threshold_mem_depth(u, f), sq::kMaxDistributedDepth);
  }
  EXPECT_TRUE(shallow_distributed);  // shallow enough foldings still may use LUTs
  EXPECT_TRUE(deep_block);           // and the deep ones remain, in block RAM
}
