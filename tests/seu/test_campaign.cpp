#include <gtest/gtest.h>
#include <torch/torch.h>

#include <ATen/Parallel.h>

#include <cmath>
#include <filesystem>

#include "seu/campaign.h"
#include "seu/mitigation_cost.h"
#include "seu/seu_fixture.h"
#include "seu/seu_report.h"
#include "seu/seu_run.h"
#include "support/test_support.h"

namespace {

using sq::test::error_of;

using sq::CampaignOptions;
using sq::FaultTarget;
using sq::test::seu_fixture;

// Labels a little off the fault-free poses: a finite, known ESA score.
std::vector<sq::Pose> truth() {
  const auto& f = seu_fixture();
  auto poses = f.readout->poses(f.sim->golden_output());
  for (auto& p : poses) p.t += Eigen::Vector3d(0.1, -0.05, 0.2);
  return poses;
}

bool same(const sq::TrialRecord& a, const sq::TrialRecord& b) {
  return a.space == b.space && a.trial == b.trial && a.flips == b.flips && a.outcome == b.outcome &&
         a.images_changed == b.images_changed && a.codes_changed == b.codes_changed && a.delta_esa == b.delta_esa &&
         a.deviation_eq_deg == b.deviation_eq_deg && a.deviation_et_m == b.deviation_et_m;
}

CampaignOptions some_units(int trials) {
  const auto& f = seu_fixture();
  CampaignOptions o;
  o.trials = trials;
  o.units = {f.memories.units[1], f.memories.units[5], f.memories.units.back()};
  return o;
}

TEST(SeuCampaign, IsReproducibleFromItsSeed) {
  const auto& f = seu_fixture();
  const auto labels = truth();
  CampaignOptions o = some_units(12);
  o.seed = 42;
  const int threads = at::get_num_threads();
  at::set_num_threads(2);
  const auto one = sq::run_campaign(*f.sim, *f.readout, labels, o);
  const auto again = sq::run_campaign(*f.sim, *f.readout, labels, o);
  at::set_num_threads(1);
  const auto single = sq::run_campaign(*f.sim, *f.readout, labels, o);
  at::set_num_threads(threads);
  ASSERT_EQ(one.trials.size(), again.trials.size());
  ASSERT_EQ(one.trials.size(), single.trials.size());
  int sdc = 0;
  for (size_t i = 0; i < one.trials.size(); ++i) {
    EXPECT_TRUE(same(one.trials[i], again.trials[i])) << i;
    // On other threads the same upsets and codes; the float heads' poses to rounding.
    const auto &x = one.trials[i], &y = single.trials[i];
    EXPECT_TRUE(x.space == y.space && x.flips == y.flips && x.outcome == y.outcome &&
                x.images_changed == y.images_changed && x.codes_changed == y.codes_changed)
        << i;
    EXPECT_NEAR(x.delta_esa, y.delta_esa, 1e-5) << i;
    sdc += one.trials[i].outcome == sq::Outcome::Sdc;
  }
  EXPECT_GT(sdc, 0);
  // Another seed draws other upsets.
  const std::vector<size_t> spaces = sq::selected_spaces(f.memories, o);
  const auto a = sq::draw_trial(f.memories, spaces, {}, o, 10, sq::trial_seed(42, "k", 0));
  const auto b = sq::draw_trial(f.memories, spaces, {}, o, 10, sq::trial_seed(43, "k", 0));
  const auto c = sq::draw_trial(f.memories, spaces, {}, o, 10, sq::trial_seed(42, "k", 0));
  ASSERT_EQ(a.size(), 1u);
  EXPECT_TRUE(a[0].space != b[0].space || a[0].bit != b[0].bit);
  EXPECT_TRUE(a[0].space == c[0].space && a[0].bit == c[0].bit);
}

TEST(SeuCampaign, OutcomesAndEsaDegradationAddUp) {
  const auto& f = seu_fixture();
  const auto labels = truth();
  CampaignOptions o = some_units(10);
  const auto res = sq::run_campaign(*f.sim, *f.readout, labels, o);
  // The fault-free ESA by hand from the same poses.
  double esa = 0;
  const auto golden = f.readout->poses(f.sim->golden_output());
  for (size_t i = 0; i < golden.size(); ++i) esa += sq::esa_terms(golden[i], labels[i]);
  EXPECT_NEAR(res.fault_free_esa, esa / golden.size(), 1e-12);
  int trials = 0;
  for (const auto& s : res.spaces) {
    EXPECT_EQ(s.masked + s.sdc + s.detected, s.trials);
    EXPECT_DOUBLE_EQ(s.sdc_fraction, static_cast<double>(s.sdc) / s.trials);
    trials += s.trials;
  }
  EXPECT_EQ(trials, static_cast<int>(res.trials.size()));
  EXPECT_EQ(res.spaces.size(), sq::selected_spaces(f.memories, o).size());
  // A trial's ESA change recomputed from the full faulty output.
  int checked = 0;
  for (const auto& r : res.trials) {
    if (r.outcome == sq::Outcome::Masked) {
      EXPECT_EQ(r.images_changed, 0);
      EXPECT_EQ(r.delta_esa, 0);
      continue;
    }
    if (checked >= 3) continue;
    const auto& space = f.memories.spaces[r.space];
    const auto faults = sq::draw_trial(f.memories, {r.space}, {}, o, 10, sq::trial_seed(o.seed, sq::space_key(space), r.trial));
    const auto poses = f.readout->poses(f.sim->output_codes(f.sim->run(faults, {})));
    double faulty = 0;
    for (size_t i = 0; i < poses.size(); ++i) faulty += sq::esa_terms(poses[i], labels[i]);
    EXPECT_NEAR(r.delta_esa, faulty / poses.size() - res.fault_free_esa, 1e-12);
    ++checked;
  }
  EXPECT_EQ(checked, 3);
}

TEST(SeuCampaign, DrawsFollowTheOptions) {
  const auto& f = seu_fixture();
  CampaignOptions o;
  o.flips = 3;
  o.persistence = sq::Persistence::Persistent;
  std::string unit;  // the third MVAU / VVAU
  int n = 0;
  for (const auto& fu : f.memories.folding.units)
    if ((fu.unit.kind == sq::UnitKind::MVAU || fu.unit.kind == sq::UnitKind::VVAU) && ++n == 3) unit = fu.unit.name;
  const size_t w = sq::test::space_index(f.memories, unit, FaultTarget::Weights);
  const size_t a = sq::test::space_index(f.memories, unit, FaultTarget::Activations);
  const auto faults = sq::draw_trial(f.memories, {w, a}, {}, o, 10, 7);
  ASSERT_EQ(faults.size(), 3u);
  for (const auto& x : faults) {
    const auto& s = f.memories.spaces[x.space];
    EXPECT_LT(x.bit, s.stored_bits(false));
    if (s.is_memory())
      EXPECT_TRUE(x.first_frame == 0 && x.last_frame == 9);  // persistent: every frame
    else
      EXPECT_EQ(x.first_frame, x.last_frame);  // a stream code lives one frame
  }
  // At a rate: Poisson counts of mean rate x bits x frames.
  o.flips = 0;
  const int64_t bits = f.memories.spaces[w].stored_bits(false);
  o.rate = 2.0 / (static_cast<double>(bits) * 10);
  double sum = 0;
  for (int t = 0; t < 400; ++t) sum += static_cast<double>(sq::draw_trial(f.memories, {w}, {}, o, 10, 1000 + t).size());
  EXPECT_NEAR(sum / 400, 2.0, 5 * std::sqrt(2.0 / 400));
  // Under TMR an upset lands on one of three copies.
  sq::Protection tmr;
  tmr.tmr.insert(f.memories.spaces[w].unit);
  o.flips = 60;
  int copies[3] = {0, 0, 0};
  for (const auto& x : sq::draw_trial(f.memories, {w}, tmr, o, 10, 3)) ++copies[x.replica];
  for (int r = 0; r < 3; ++r) EXPECT_GT(copies[r], 5) << r;
  EXPECT_NE(error_of([&] { sq::selected_spaces(f.memories, [] { CampaignOptions b; b.units = {"features.99"}; return b; }()); })
                .find("features.0.0"),
            std::string::npos);
}

TEST(SeuMitigationCost, EccAndTmrAsTheFormulasSay) {
  // SECDED(72, 64) decoder: 8 parity trees over 36 inputs (7 LUT6 each), 64 correcting
  // LUTs of 2 LUT6 (8 syndrome inputs + the bit), 2 status LUTs.
  EXPECT_EQ(sq::secded_decoder_luts(64), 8 * 7 + 64 * 2 + 2);
  const auto& f = seu_fixture();
  const sq::FoldedUnit* mvau = nullptr;
  for (const auto& fu : f.memories.folding.units)
    if (fu.unit.kind == sq::UnitKind::MVAU) mvau = &fu;
  ASSERT_NE(mvau, nullptr);
  const sq::Resources base = sq::mitigated_resources(*mvau, sq::Mitigation::None);
  const sq::Resources tmr = sq::mitigated_resources(*mvau, sq::Mitigation::Tmr);
  EXPECT_DOUBLE_EQ(tmr.lut, 3 * base.lut + mvau->folding.pe * mvau->unit.output_bits);
  EXPECT_DOUBLE_EQ(tmr.bram18, 3 * base.bram18);
  const sq::Resources ecc = sq::mitigated_resources(*mvau, sq::Mitigation::Ecc);
  EXPECT_GT(ecc.lut, base.lut);
  EXPECT_DOUBLE_EQ(ecc.dsp, base.dsp);
  const auto none = sq::check_budget(f.memories.folding, {}, sq::Mitigation::None);
  const auto all = sq::check_budget(f.memories.folding, {mvau->unit.name}, sq::Mitigation::Tmr);
  EXPECT_DOUBLE_EQ(all.total.lut - none.total.lut, tmr.lut - base.lut);
  EXPECT_NE(error_of([&] { sq::check_budget(f.memories.folding, {"nope"}, sq::Mitigation::Ecc); }).find("features.0.0"),
            std::string::npos);
  EXPECT_NE(error_of([] { sq::parse_mitigation("scrub"); }).find("ecc, tmr"), std::string::npos);
}

TEST(SeuReport, PerUnitTableAndFigure) {
  const auto& f = seu_fixture();
  sq::ExportSeu r;
  r.source = {"test", "/nowhere"};
  r.memories = f.memories;
  CampaignOptions o = some_units(10);
  r.baseline = sq::run_campaign(*f.sim, *f.readout, truth(), o);
  ASSERT_GT(sq::design_vulnerability(f.memories, r.baseline).memory_effective_bits, 0);
  const auto rows = sq::unit_vulnerability(f.memories, r.baseline);
  ASSERT_EQ(rows.size(), f.memories.units.size());
  double share = 0;
  for (const auto& u : rows) share += u.share;
  EXPECT_NEAR(share, 1.0, 1e-9);
  EXPECT_FALSE(rows[0].ran(FaultTarget::Weights));  // the input quantizer has no weights
  EXPECT_TRUE(rows[0].ran(FaultTarget::Activations) || rows[0].unit != f.memories.units[1]);
  const std::string dir = (std::filesystem::temp_directory_path() / "sq_seu_report").string();
  std::filesystem::create_directories(dir);
  sq::plot_vulnerability(dir + "/v.png", r);
  EXPECT_GT(std::filesystem::file_size(dir + "/v.png"), 5000u);
  sq::SeuOptions so;
  so.campaign = o;
  const std::string md = sq::seu_report_markdown(so, {r});
  EXPECT_NE(md.find("| " + f.memories.units[1] + " |"), std::string::npos) << md;
}

}  // namespace
