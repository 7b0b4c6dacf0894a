// Folding and the FPGA cost model: FINN's formulas on worked examples, divisibility on
// every unit, the cheapest legal folding that meets the budget (against brute force),
// and an impossible target reported with the best frame rate.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include "export/from_model.h"
#include "export/hls/fifo_sim.h"
#include "export/hls/folding.h"
#include "export/hls/layer_cost.h"
#include "export/hls/units.h"
#include "export/passes.h"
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
}

TEST(CostModel, MvauWorkedExample) {
  // W = A = 4, MW = 288, MH = 64, PE 4, SIMD 8, accumulator 17 bits, 4-bit output:
  // mult 8 (2 ceil(8/6) - 1) 8 = 192, adder tree 8 (2*8 - 1) = 120, acc 17,
  // thresholds 15 * 17 * ceil(16/64) = 255, comparators 255 -> 300 + 1.1 * 4 * 839.
  const sq::Unit u = mvau_1x1(288, 64, 10);
  sq::Folding f{4, 8, false, true};
  EXPECT_EQ(sq::weight_mem_depth(u, f), 576);
  EXPECT_EQ(sq::threshold_mem_depth(u, f), 16);
  sq::Resources r = sq::unit_resources(u, f);
  EXPECT_DOUBLE_EQ(r.lut, 300 + 1.1 * 4 * 839);
  EXPECT_DOUBLE_EQ(r.bram18, 8);  // 128 bits x 576 words
  EXPECT_DOUBLE_EQ(r.dsp, 0);
  // In DSPs: no multiplier LUTs, P Q ceil(8/48) = 32 DSPs.
  f.dsp = true;
  r = sq::unit_resources(u, f);
  EXPECT_DOUBLE_EQ(r.lut, 300 + 1.1 * 4 * (839 - 192));
  EXPECT_DOUBLE_EQ(r.dsp, 32);
  // Weights in LUTRAM: + P Q W ceil(WMEM / 64) = 128 * 9 LUTs, no BRAM.
  f = {4, 8, false, false};
  r = sq::unit_resources(u, f);
  EXPECT_DOUBLE_EQ(r.lut, 300 + 1.1 * 4 * 839 + 128 * 9);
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
  const sq::Folding f{6, 3, false, true};
  // mult 3 (2 ceil(7/6) - 1) 7 = 63, adder tree 7 * 5 = 35, acc 11, thresholds
  // 15 * 11 * ceil(16/64) = 165, comparators 165; weights 96*9/18 = 48 deep (LUTRAM,
  // 54 wide: 54 LUTs); line buffer 6*4 = 24 bits x 3*10*96/6 = 480 words: 1 BRAM18, + 300.
  const sq::Resources r = sq::unit_resources(u, f);
  EXPECT_DOUBLE_EQ(r.lut, 300 + 1.1 * 6 * (63 + 35 + 11 + 165 + 165) + 54 + 300);
  EXPECT_DOUBLE_EQ(r.bram18, 1);
  // cycles: VVAU 96 * 9 / 18 * 100 = 4800; window 10 * max(10*9*96, 10*96)/6 + 10*3*96/6 = 14880.
  EXPECT_EQ(sq::unit_cycles(u, f), 14880);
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
  const double chosen = sq::resource_cost(p.units[0].resources, board);
  for (const sq::Folding& g : sq::legal_foldings(u))
    if (sq::unit_cycles(u, g) <= p.budget_cycles)
      EXPECT_GE(sq::resource_cost(sq::unit_resources(u, g), board), chosen)
          << "PE " << g.pe << " SIMD " << g.simd << " is cheaper and meets the budget";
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
      if (u.sliding_window()) EXPECT_EQ(u.channels % fu.folding.simd, 0) << u.name;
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
  EXPECT_EQ(j["features.0.0"]["op_type"], "MVAU");
  EXPECT_TRUE(j["features.0.0"].contains("SIMD") && j["features.0.0"].contains("resType"));
  EXPECT_EQ(j["features.0.0.swg"]["SIMD"], j["features.0.0"]["SIMD"]);
  EXPECT_EQ(j["features.1.conv.0.0.swg"]["SIMD"], j["features.1.conv.0.0"]["PE"]);  // depthwise: SIMD = PE
  EXPECT_NE(error_of([] { sq::board_by_name("pynq"); }).find("zcu104"), std::string::npos);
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

TEST(LutBudget, CostsGrowWithBitsAndTheAllocationStaysWithinTheBudget) {
  const sq::LayerTable table = sq::LayerTable::build(sq::ModelConfig{});
  const std::vector<int> cand = {3, 4, 6, 8};
  const sq::BudgetCosts luts = sq::lut_costs(table, cand, 4, 250, 187.5, sq::board_by_name("zcu104"));
  ASSERT_EQ(luts.cost.size(), 52u);
  int64_t at3 = 0, at8 = 0;
  for (const auto& per_bits : luts.cost) {
    EXPECT_LE(per_bits.at(3), per_bits.at(8));
    at3 += per_bits.at(3);
    at8 += per_bits.at(8);
  }
  EXPECT_LT(at3, at8);
  // Sensitivities: layer 1 hurts most, then 0 and 2; a budget halfway between all-3
  // and all-8 bits.
  std::vector<sq::LayerCost> costs(52);
  for (int i = 0; i < 52; ++i) {
    costs[i].params = table.at(i).params;
    costs[i].delta_at[1] = i == 1 ? 2.0 : i == 0 ? 1.0 : i == 2 ? 0.8 : 0.01;
  }
  const double budget = 0.5 * static_cast<double>(at3 + at8);
  const sq::Allocation a = sq::allocate_with_costs(costs, table, luts, budget, cand);
  double used = 0;
  for (int i = 0; i < 52; ++i) used += static_cast<double>(luts.cost[i].at(a.weight_bits[i]));
  EXPECT_DOUBLE_EQ(used, a.budget_used);
  EXPECT_LE(used, budget);
  EXPECT_EQ(a.weight_bits[1], 8);  // the most sensitive layer gets the most bits
  EXPECT_NE(sq::test::error_of([&] { sq::allocate_with_costs(costs, table, luts, 0.5 * at3, cand); }).find("LUTs"),
            std::string::npos);
}

}  // namespace
