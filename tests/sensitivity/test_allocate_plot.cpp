// Allocation (exact under the budget, the paper's rule) and the sweep's figures.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <random>
#include <set>

#include "sensitivity/fpga_budget.h"
#include "sensitivity/allocate.h"
#include "sensitivity/controls.h"
#include "sensitivity/plot.h"
#include "support/test_support.h"
#include "util/fs.h"

#include <filesystem>

namespace {

const sq::LayerTable& table() {
  static const sq::LayerTable t = sq::LayerTable::build(sq::ModelConfig{});
  return t;
}

// A baseline and one weight:1 row per layer with the given ESA deltas.
std::vector<sq::SweepRow> sweep_with_deltas(const std::vector<double>& delta) {
  std::vector<sq::SweepRow> rows(1);
  rows[0].esa_score = 0.5;
  for (const auto& l : table().layers()) {
    sq::SweepRow r;
    r.layer = l.index;
    r.name = l.name;
    r.role = sq::layer_role_name(l.role);
    r.params = l.params;
    r.macs = l.macs;
    r.probe = "weight:1";
    r.esa_score = 0.5 + delta[l.index];
    rows.push_back(r);
  }
  return rows;
}

TEST(Allocate, PaperPolicyReproducesThePaperPreset) {
  std::vector<double> delta(52, 0.01);
  delta[1] = 2.0;  // first depthwise: the most sensitive in the paper's sweep
  delta[0] = 1.0;
  delta[2] = 0.8;
  delta[30] = 0.02;
  const auto costs = sq::layer_costs(sweep_with_deltas(delta), table());
  const auto a = sq::allocate_paper(costs, table());
  EXPECT_EQ(a.config.to_json(), sq::BitWidthConfig::preset("paper", table()).to_json());
}

TEST(Allocate, PredictedLossFollowsTheMeasurementsAndTheNoiseModel) {
  sq::LayerCost c;
  c.delta_at = {{1, 0.3}, {4, 0.05}};
  EXPECT_DOUBLE_EQ(sq::predicted_loss(c, 1), 0.3);
  EXPECT_DOUBLE_EQ(sq::predicted_loss(c, 4), 0.05);
  EXPECT_DOUBLE_EQ(sq::predicted_loss(c, 8), 0.0);
  auto noise = [](int b) { return std::pow(4.0, -b) - std::pow(4.0, -8); };
  EXPECT_DOUBLE_EQ(sq::predicted_loss(c, 3), 0.3 * noise(3) / noise(1));
  EXPECT_DOUBLE_EQ(sq::predicted_loss(c, 6), 0.05 * noise(6) / noise(4));
}

TEST(Allocate, BudgetSolverIsOptimalAndWithinBudget) {
  // Five free layers (the rest pinned at 8 bits): brute force over 4^5 assignments.
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const std::vector<int> cand = {3, 4, 6, 8};
  const std::vector<int> free_layers = {0, 1, 2, 17, 51};
  for (int trial = 0; trial < 6; ++trial) {
    std::vector<double> delta(52);
    for (auto& d : delta) d = u(rng);
    const auto costs = sq::layer_costs(sweep_with_deltas(delta), table());
    std::vector<int> fixed(52, 8);
    int64_t pinned = 0, free_max = 0;
    for (int i : free_layers) fixed[i] = 0;
    for (int i = 0; i < 52; ++i) (fixed[i] ? pinned : free_max) += costs[i].params * (fixed[i] ? 8 : 8);
    // Budgets between the smallest and the largest free allocation.
    const double kbits = (pinned + (0.4 + 0.1 * trial) * free_max) / 1000.0;
    const auto a = sq::allocate_budget(costs, table(), kbits, cand, 4, fixed);
    EXPECT_LE(a.weight_kbits, kbits + 1e-9);
    double best = 1e300;
    for (int code = 0; code < 1024; ++code) {
      double loss = 0, bits = static_cast<double>(pinned);
      for (int k = 0, c = code; k < 5; ++k, c /= 4) {
        const int b = cand[c % 4];
        loss += sq::predicted_loss(costs[free_layers[k]], b);
        bits += static_cast<double>(costs[free_layers[k]].params) * b;
      }
      if (bits <= kbits * 1000 + 1e-6) best = std::min(best, loss);
    }
    EXPECT_NEAR(a.predicted_loss, best, 1e-12) << "trial " << trial;
    for (int i = 0; i < 52; ++i)
      if (fixed[i]) {
        EXPECT_EQ(a.weight_bits[i], 8);
      }
  }
  // The whole network free: still within budget, and more budget never predicts worse.
  std::vector<double> delta(52, 0.1);
  const auto costs = sq::layer_costs(sweep_with_deltas(delta), table());
  double prev = 1e300;
  for (double kbits : {7000.0, 9000.0, 14000.0}) {
    const auto a = sq::allocate_budget(costs, table(), kbits, cand);
    EXPECT_LE(a.weight_kbits, kbits);
    EXPECT_LE(a.predicted_loss, prev + 1e-12);
    prev = a.predicted_loss;
  }
  EXPECT_THAT(sq::test::error_of([&] { sq::allocate_budget(costs, table(), 10.0, cand); }),
              ::testing::HasSubstr("no map with the candidates fits the budget of 10 kbits"));
}

// Distinct, seeded deltas: layer l's is (l * 37 mod 52 + 1) / 100.
std::vector<sq::LayerCost> distinct_costs() {
  std::vector<double> delta(52);
  for (int l = 0; l < 52; ++l) delta[l] = ((l * 37) % 52 + 1) / 100.0;
  return sq::layer_costs(sweep_with_deltas(delta), table());
}

TEST(AllocationControls, UniformMapsAreEveryCandidateThatFits) {
  const auto costs = distinct_costs();
  const sq::AllocationRequest req;
  const double budget = sq::weight_kbits(sq::BitWidthConfig::preset("paper", table()), table());
  const auto maps = sq::uniform_controls(costs, table(), sq::weight_memory_costs(table()), {budget}, req);
  std::set<int> found;
  for (const auto& m : maps) {
    const int b = m.allocation.weight_bits[0];
    found.insert(b);
    EXPECT_EQ(m.name, "uniform_w" + std::to_string(b));
    for (int w : m.allocation.weight_bits) EXPECT_EQ(w, b);
    EXPECT_LE(m.allocation.budget_used[0], budget);
    EXPECT_NEAR(m.allocation.weight_kbits, m.allocation.budget_used[0], 1e-9);
  }
  // By hand: uniform b bits cost b x the parameter count.
  int64_t params = 0;
  for (const auto& l : table().layers()) params += l.params;
  for (int b : req.weight_candidates)
    EXPECT_EQ(found.count(b) > 0, params * b / 1000.0 <= budget) << b << " bits, budget " << budget;
  EXPECT_TRUE(found.count(3));
}

TEST(AllocationControls, RandomMapsFillTheBudgetWithinOnePercentAndDiffer) {
  const auto costs = distinct_costs();
  const sq::AllocationRequest req;
  // 4.5 bits a weight on average: room for many maps (the paper map's budget is within
  // 1% of uniform 3 bits, where few maps fit so closely).
  int64_t params = 0;
  for (const auto& l : table().layers()) params += l.params;
  const double budget = 4.5 * params / 1000.0;
  const auto bc = sq::weight_memory_costs(table());
  const auto maps = sq::random_controls(costs, table(), bc, {budget}, req, 5, 42);
  ASSERT_EQ(maps.size(), 5u);
  std::set<std::vector<int>> distinct;
  for (const auto& m : maps) {
    EXPECT_LE(m.allocation.budget_used[0], budget) << m.name;
    EXPECT_GE(m.allocation.budget_used[0], 0.99 * budget) << m.name;
    distinct.insert(m.allocation.weight_bits);
    std::set<int> bits(m.allocation.weight_bits.begin(), m.allocation.weight_bits.end());
    EXPECT_GE(bits.size(), 2u) << m.name << " is uniform";
  }
  EXPECT_EQ(distinct.size(), 5u);
  // Reproducible from the seed; another seed draws other maps.
  const auto again = sq::random_controls(costs, table(), bc, {budget}, req, 5, 42);
  const auto other = sq::random_controls(costs, table(), bc, {budget}, req, 5, 43);
  for (size_t k = 0; k < 5; ++k) {
    EXPECT_EQ(again[k].allocation.weight_bits, maps[k].allocation.weight_bits);
    EXPECT_NE(other[k].allocation.weight_bits, maps[k].allocation.weight_bits);
  }
  // Two resources (LUT and BRAM18 at 250 FPS, activations drawn too): the fuller one
  // within 1% of its budget, neither over.
  sq::AllocationRequest fpga_req;
  fpga_req.act_candidates = {4, 8};
  const auto fc = sq::fpga_costs(table(), {3, 4, 6, 8}, {4, 8}, {250, 187.5, sq::board_by_name("zcu104")});
  const auto least = sq::budget_used(fc, std::vector<int>(52, 3), std::vector<int>(52, 4));
  const std::vector<double> budgets{1.3 * least[0], 1.3 * least[1]};
  for (const auto& m : sq::random_controls(costs, table(), fc, budgets, fpga_req, 3, 7)) {
    const auto& u = m.allocation.budget_used;
    EXPECT_LE(u[0], budgets[0]);
    EXPECT_LE(u[1], budgets[1]);
    EXPECT_GE(std::max(u[0] / budgets[0], u[1] / budgets[1]), 0.99) << u[0] << " " << u[1];
  }
  // A budget no map of the candidates fits is named.
  sq::AllocationRequest eight;
  eight.weight_candidates = {8};
  EXPECT_THAT(sq::test::error_of([&] { sq::random_controls(costs, table(), bc, {budget}, eight, 3, 1); }),
              ::testing::HasSubstr("found 0 of 3 distinct maps"));
}

TEST(AllocationControls, TheReversedMapInvertsTheSensitivityOrder) {
  const auto costs = distinct_costs();
  const sq::AllocationRequest req;
  const auto order = sq::sensitivity_order(costs, req);
  ASSERT_EQ(order.size(), 52u);
  for (size_t k = 1; k < order.size(); ++k)
    EXPECT_GE(sq::predicted_loss(costs[order[k - 1]], 3), sq::predicted_loss(costs[order[k]], 3));
  const auto reversed = sq::reversed_costs(costs, req);
  auto rorder = sq::sensitivity_order(reversed, req);
  std::reverse(rorder.begin(), rorder.end());
  EXPECT_EQ(rorder, order);
  for (size_t l = 0; l < costs.size(); ++l) EXPECT_EQ(reversed[l].params, costs[l].params);  // sizes stay
  const double budget = sq::weight_kbits(sq::BitWidthConfig::preset("paper", table()), table());
  const auto bc = sq::weight_memory_costs(table());
  const auto allocated = sq::allocate_with_costs(costs, table(), bc, {budget}, req);
  const auto rev = sq::reversed_control(costs, table(), bc, {budget}, req);
  EXPECT_EQ(rev.name, "reversed");
  EXPECT_LE(rev.allocation.budget_used[0], budget);
  // The allocation is optimal for the true sensitivities; the reversed map is worse by them,
  // and gives the ten most sensitive layers fewer bits in total.
  EXPECT_GT(rev.allocation.predicted_loss, allocated.predicted_loss);
  int top_allocated = 0, top_reversed = 0;
  for (int k = 0; k < 10; ++k) top_allocated += allocated.weight_bits[order[k]], top_reversed += rev.allocation.weight_bits[order[k]];
  EXPECT_GT(top_allocated, top_reversed);
}

TEST(AllocationControls, ShuffledSensitivitiesKeepTheBudgetAndTheSolver) {
  const auto costs = distinct_costs();
  const sq::AllocationRequest req;
  const double budget = sq::weight_kbits(sq::BitWidthConfig::preset("paper", table()), table());
  const auto bc = sq::weight_memory_costs(table());
  const auto allocated = sq::allocate_with_costs(costs, table(), bc, {budget}, req);
  const auto maps = sq::shuffled_controls(costs, table(), bc, {budget}, req, 3, 9);
  ASSERT_EQ(maps.size(), 3u);
  const auto again = sq::shuffled_controls(costs, table(), bc, {budget}, req, 3, 9);
  for (size_t k = 0; k < maps.size(); ++k) {
    EXPECT_EQ(maps[k].name, "shuffled_" + std::to_string(k + 1));
    EXPECT_LE(maps[k].allocation.budget_used[0], budget);
    EXPECT_EQ(again[k].allocation.weight_bits, maps[k].allocation.weight_bits);  // from the seed
    // Judged by the true sensitivities, no permutation beats the allocation.
    EXPECT_GE(maps[k].allocation.predicted_loss, allocated.predicted_loss - 1e-12);
  }
  EXPECT_NE(maps[0].allocation.weight_bits, maps[1].allocation.weight_bits);
  // A permutation moves the predictions, not the sizes.
  std::vector<int> perm(52);
  for (int l = 0; l < 52; ++l) perm[l] = (l + 1) % 52;
  const auto moved = sq::permuted_costs(costs, perm);
  for (int l = 0; l < 52; ++l) {
    EXPECT_EQ(moved[l].params, costs[l].params);
    EXPECT_EQ(moved[l].delta_at, costs[(l + 1) % 52].delta_at);
  }
}

TEST(SweepFigures, PngsOfTheExpectedSizeAndMergeMatchesTheRows) {
  const std::string dir = testing::TempDir() + "sq_sweep_plot";
  std::filesystem::create_directories(dir);
  std::vector<double> delta(52);
  for (int i = 0; i < 52; ++i) delta[i] = 0.5 / (1 + i);
  auto rows = sweep_with_deltas(delta);
  for (const auto& p : sq::plot_sweep(dir, rows)) {
    cv::Mat img = cv::imread(p, cv::IMREAD_COLOR);
    ASSERT_FALSE(img.empty()) << p;
    EXPECT_EQ(img.cols, sq::kPlotWidth);
    EXPECT_EQ(img.rows, sq::kPlotHeight);
    EXPECT_GT(cv::countNonZero(img.reshape(1) < 128), 1000) << p;  // axes, text and points drawn
  }
  for (const auto& r : rows) sq::append_sweep_result(dir, r);
  const auto back = sq::read_sweep_results(dir);
  ASSERT_EQ(back.size(), rows.size());
  sq::write_sweep_csv(dir + "/results.csv", back);
  std::ifstream in(dir + "/results.csv");
  std::string header, line;
  std::getline(in, header);
  EXPECT_EQ(header,
            "layer,name,role,params,macs,probe,base,method,repeat,esa_score,e_q_deg,e_t_m,val_loss,predicted_delta,"
            "delta_std,epochs,seconds");
  int n = 0;
  while (std::getline(in, line)) {
    if (n == 2) {
      EXPECT_THAT(line, ::testing::StartsWith("1,features.1.conv.0.0,depthwise,288,"));
    }
    ++n;
  }
  EXPECT_EQ(n, 53);
  sq::write_sweep_report(dir + "/report.md", back);
  EXPECT_THAT(sq::read_text_file(dir + "/report.md"), ::testing::HasSubstr("| 1 | 0 | features.0.0 |"));
  EXPECT_THAT(sq::read_text_file(dir + "/report.md"), ::testing::HasSubstr("## Method qat"));
}

// Tick labels of 0.689..0.692 (a fixed 90 px margin cut them to ".690"): the left margin
// grows with the labels, so none runs into the rotated y label (x 15..45; the columns
// just right of it stay white); two baselines give the spread band; the legend sits
// above the plot box.
TEST(SweepFigures, MarginsFitTheTickLabelsAndTheSpreadIsABand) {
  const std::string dir = testing::TempDir() + "sq_sweep_plot_margins";
  std::filesystem::create_directories(dir);
  std::vector<double> delta(52);
  for (int i = 0; i < 52; ++i) delta[i] = 0.0002 * (i % 7);
  auto rows = sweep_with_deltas(delta);
  for (auto& r : rows) r.esa_score += 0.19;  // around 0.690
  sq::SweepRow second = rows[0];
  second.repeat = 1;
  second.esa_score = rows[0].esa_score + 0.0004;
  rows.push_back(second);
  const std::string png = sq::plot_sweep(dir, rows).front();
  ASSERT_THAT(png, ::testing::EndsWith("esa_vs_index.png"));
  cv::Mat img = cv::imread(png, cv::IMREAD_COLOR);
  ASSERT_FALSE(img.empty());
  const cv::Mat gap = img(cv::Rect(46, 80, 7, sq::kPlotHeight - 160));
  EXPECT_EQ(cv::countNonZero(gap.reshape(1) < 250), 0) << "a y tick label reaches into the y label's column";
  cv::Mat band;
  cv::inRange(img, cv::Scalar(228, 228, 250), cv::Scalar(228, 228, 250), band);
  EXPECT_GT(cv::countNonZero(band), 2000) << "no baseline spread band";
  // The legend row (above the box) holds the series dot and the baseline's dashes.
  const cv::Mat legend_row = img(cv::Rect(0, 44, sq::kPlotWidth, 20));
  cv::Mat series;
  cv::inRange(legend_row, cv::Scalar(180, 110, 30), cv::Scalar(180, 110, 30), series);
  EXPECT_GT(cv::countNonZero(series), 20);
}

}  // namespace

namespace {

TEST(AllocateCli, PaperAndBudgetPoliciesWriteConfigs) {
  const std::string dir = testing::TempDir() + "sq_alloc_cli";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  std::vector<double> delta(52, 0.01);
  delta[1] = 2.0, delta[0] = 1.0, delta[2] = 0.8;
  for (const auto& r : sweep_with_deltas(delta)) sq::append_sweep_result(dir, r);
  auto paper = sq::test::run_cli("allocate --sensitivity " + dir + " --policy paper --out " + dir + "/p.json");
  ASSERT_EQ(paper.rc, 0) << paper.output;
  EXPECT_EQ(sq::read_json_file(dir + "/p.json"), sq::BitWidthConfig::preset("paper", table()).to_json());
  auto budget = sq::test::run_cli("allocate --sensitivity " + dir + " --policy budget --budget-of paper --out " + dir +
                                  "/b.json");
  ASSERT_EQ(budget.rc, 0) << budget.output;
  const auto b = sq::BitWidthConfig::load(dir + "/b.json", table());
  EXPECT_LE(sq::weight_kbits(b, table()), sq::weight_kbits(sq::BitWidthConfig::preset("paper", table()), table()));
  EXPECT_THAT(budget.output, ::testing::HasSubstr("predicted loss"));
  EXPECT_THAT(budget.output, ::testing::HasSubstr("the reference map's"));
  // An FPGA budget: LUT and BRAM18 of the conv units at 250 FPS, activations allocated too.
  auto fpga = sq::test::run_cli("allocate --sensitivity " + dir + " --policy budget --fpga-budget 0.85 --act-candidates 4,8"
                                " --out " + dir + "/l.json");
  ASSERT_EQ(fpga.rc, 0) << fpga.output;
  EXPECT_THAT(fpga.output, ::testing::HasSubstr("budget 195840.0 LUT"));
  EXPECT_THAT(fpga.output, ::testing::HasSubstr("budget 530.4 BRAM18"));
  // A --reference with widths outside the candidates (2 bits) is priced too.
  auto with_reference = sq::test::run_cli("allocate --sensitivity " + dir + " --policy budget --fpga-budget 0.85"
                                          " --reference w2a4 --out " + dir + "/r.json");
  ASSERT_EQ(with_reference.rc, 0) << with_reference.output;
  auto tiny = sq::test::run_cli("allocate --sensitivity " + dir + " --policy budget --fpga-budget 0.01 --out " + dir + "/t.json");
  EXPECT_NE(tiny.rc, 0);
  EXPECT_THAT(tiny.output, ::testing::HasSubstr("no map with the candidates fits the budget of 2304 LUT"));
  // The merged CSV is a sweep too, and the FPGA-SpacePose form reads back as the same map.
  sq::write_sweep_csv(dir + "/results.csv", sq::read_sweep_results(dir));
  auto csv = sq::test::run_cli("allocate --sensitivity " + dir + "/results.csv --policy budget --budget-of paper"
                               " --format fpga-spacepose --out " + dir + "/f.json");
  ASSERT_EQ(csv.rc, 0) << csv.output;
  EXPECT_TRUE(sq::read_json_file(dir + "/f.json").contains("inverted_residual"));
  EXPECT_EQ(sq::BitWidthConfig::load(dir + "/f.json", table()).to_json(), b.to_json());
  // Controls beside --out at 70% of the paper map's weight memory.
  auto ctl = sq::test::run_cli("allocate --sensitivity " + dir + " --policy budget --budget-of paper --budget-fraction 0.7"
                               " --candidates 1,2,3,4,6,8 --uniform --random 2 --reversed --shuffled 1 --out " + dir +
                               "/c.json");
  ASSERT_EQ(ctl.rc, 0) << ctl.output;
  const double paper_kbits = sq::weight_kbits(sq::BitWidthConfig::preset("paper", table()), table());
  for (const char* f : {"c.json", "c_random_1.json", "c_random_2.json", "c_reversed.json", "c_shuffled_1.json"})
    EXPECT_LE(sq::weight_kbits(sq::BitWidthConfig::load(dir + "/" + f, table()), table()), 0.7 * paper_kbits + 1e-6) << f;
  int64_t params = 0;
  for (const auto& l : table().layers()) params += l.params;
  for (int b : {1, 2, 3, 4, 6, 8})  // a uniform map where it fits
    EXPECT_EQ(sq::file_exists(dir + "/c_uniform_w" + std::to_string(b) + ".json"), params * b / 1000.0 <= 0.7 * paper_kbits) << b;
  EXPECT_TRUE(sq::file_exists(dir + "/c_uniform_w1.json"));
  EXPECT_FALSE(sq::file_exists(dir + "/c_uniform_w3.json"));
  EXPECT_THAT(ctl.output, ::testing::HasSubstr("does not fit this budget: not kept"));
  auto paper_ctl = sq::test::run_cli("allocate --sensitivity " + dir + " --policy paper --random 2 --out " + dir + "/x.json");
  EXPECT_NE(paper_ctl.rc, 0);
  EXPECT_THAT(paper_ctl.output, ::testing::HasSubstr("need --policy budget"));
  // A sweep that misses layers needs --allow-partial.
  const std::string part = dir + "/part.jsonl";
  auto rows = sweep_with_deltas(delta);
  for (size_t k = 0; k < 10; ++k) sq::append_sweep_result(part, rows[k]);
  auto missing = sq::test::run_cli("allocate --sensitivity " + part + " --policy paper --out " + dir + "/m.json");
  EXPECT_NE(missing.rc, 0);
  EXPECT_THAT(missing.output, ::testing::HasSubstr("9,10,11"));
}

}  // namespace
