#include "seu/seu_report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "util/chart.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace {

constexpr FaultTarget kTargets[] = {FaultTarget::Weights, FaultTarget::Thresholds, FaultTarget::Activations};

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

std::string cell(double v, const char* f = "%.3f") { return std::isnan(v) ? "-" : fmt(f, v); }

const char* kind_of(const DesignMemories& mem, const std::string& unit) {
  for (const FoldedUnit& fu : mem.folding.units)
    if (fu.unit.name == unit) return unit_kind_name(fu.unit.kind);
  return "input";
}

std::string figure_name(const ExportSeu& r) { return "vulnerability_" + r.source.name + ".png"; }

// Memory bits, SDC fraction (bits-weighted) and delta ESA of a unit's memory spaces in c.
struct UnitMemory {
  int64_t bits = 0;
  double sdc = 0, critical = 0, esa = 0;
};
UnitMemory unit_memory(const DesignMemories& mem, const CampaignResult& c, const std::string& unit) {
  UnitMemory m;
  for (const SpaceSummary& s : c.spaces) {
    const FaultSpace& sp = mem.spaces[s.space];
    if (sp.unit != unit || !sp.is_memory()) continue;
    m.bits += s.stored_bits;
    m.sdc += static_cast<double>(s.stored_bits) * s.sdc_fraction;
    m.critical += static_cast<double>(s.stored_bits) * s.critical_fraction;
    m.esa += static_cast<double>(s.stored_bits) * s.delta_esa_per_upset;
  }
  if (m.bits > 0)
    for (double* v : {&m.sdc, &m.critical, &m.esa}) *v /= static_cast<double>(m.bits);
  return m;
}

std::string campaign_line(const CampaignOptions& c, int64_t frames) {
  std::ostringstream s;
  s << "scope " << campaign_scope_name(c.scope) << ", targets";
  for (size_t i = 0; i < c.targets.size(); ++i) s << (i ? ", " : " ") << fault_target_name(c.targets[i]);
  s << "; " << c.trials << " trials" << (c.scope == CampaignScope::Layer ? " per fault space" : "") << ", ";
  if (c.flips > 0)
    s << c.flips << " upset" << (c.flips > 1 ? "s" : "") << " per trial";
  else
    s << "upsets at " << fmt("%.3g", c.rate) << " per bit per frame";
  s << ", memory upsets " << persistence_name(c.persistence) << ", seed " << c.seed << ", " << frames << " frames";
  return s.str();
}

}  // namespace

UnitVulnerability::UnitVulnerability() {
  for (int t = 0; t < 3; ++t) sdc_fraction[t] = critical_fraction[t] = delta_esa_per_upset[t] = std::nan("");
}

bool UnitVulnerability::ran(FaultTarget t) const { return !std::isnan(sdc_fraction[static_cast<int>(t)]); }

std::vector<UnitVulnerability> unit_vulnerability(const DesignMemories& mem, const CampaignResult& c) {
  std::vector<UnitVulnerability> rows(mem.units.size());
  for (size_t i = 0; i < mem.units.size(); ++i) {
    rows[i].unit = mem.units[i];
    rows[i].index = static_cast<int>(i);
    rows[i].kind = kind_of(mem, mem.units[i]);
  }
  for (const FaultSpace& sp : mem.spaces) {
    UnitVulnerability& u = rows[sp.unit_index];
    (sp.target == FaultTarget::Weights ? u.weight_bits : sp.target == FaultTarget::Thresholds ? u.threshold_bits
                                                                                              : u.stream_bits) =
        sp.stored_bits(false);
  }
  double total = 0, total_critical = 0;
  for (const SpaceSummary& s : c.spaces) {
    const FaultSpace& sp = mem.spaces[s.space];
    UnitVulnerability& u = rows[sp.unit_index];
    const int t = static_cast<int>(sp.target);
    u.sdc_fraction[t] = s.sdc_fraction;
    u.critical_fraction[t] = s.critical_fraction;
    u.delta_esa_per_upset[t] = s.delta_esa_per_upset;
    if (sp.is_memory()) {
      u.effective_bits += static_cast<double>(s.stored_bits) * s.sdc_fraction;
      u.critical_bits += static_cast<double>(s.stored_bits) * s.critical_fraction;
      total += static_cast<double>(s.stored_bits) * s.sdc_fraction;
      total_critical += static_cast<double>(s.stored_bits) * s.critical_fraction;
    }
  }
  for (auto& u : rows) {
    u.share = total > 0 ? u.effective_bits / total : 0;
    u.critical_share = total_critical > 0 ? u.critical_bits / total_critical : 0;
  }
  return rows;
}

DesignVulnerability design_vulnerability(const DesignMemories& mem, const CampaignResult& c) {
  DesignVulnerability d;
  double mem_esa = 0, mem_critical = 0, stream_sdc = 0, stream_esa = 0, stream_critical = 0;
  for (const SpaceSummary& s : c.spaces) {
    const double bits = static_cast<double>(s.stored_bits);
    if (mem.spaces[s.space].is_memory()) {
      d.memory_bits += s.stored_bits;
      d.memory_effective_bits += bits * s.sdc_fraction;
      mem_esa += bits * s.delta_esa_per_upset;
      mem_critical += bits * s.critical_fraction;
      d.memory_critical_bits += bits * s.critical_fraction;
    } else {
      d.stream_bits += s.stored_bits;
      stream_sdc += bits * s.sdc_fraction;
      stream_esa += bits * s.delta_esa_per_upset;
      stream_critical += bits * s.critical_fraction;
    }
  }
  if (d.memory_bits > 0) {
    d.memory_sdc_fraction = d.memory_effective_bits / static_cast<double>(d.memory_bits);
    d.memory_delta_esa_per_upset = mem_esa / static_cast<double>(d.memory_bits);
    d.memory_critical_fraction = mem_critical / static_cast<double>(d.memory_bits);
  }
  if (d.stream_bits > 0) {
    d.stream_sdc_fraction = stream_sdc / static_cast<double>(d.stream_bits);
    d.stream_delta_esa_per_upset = stream_esa / static_cast<double>(d.stream_bits);
    d.stream_critical_fraction = stream_critical / static_cast<double>(d.stream_bits);
  }
  for (const TrialRecord& t : c.trials) {
    ++d.trials;
    d.masked += t.outcome == Outcome::Masked;
    d.sdc += t.outcome == Outcome::Sdc;
    d.detected += t.outcome == Outcome::Detected;
    d.critical += t.critical;
  }
  return d;
}

void plot_vulnerability(const std::string& path, const ExportSeu& r) {
  const auto rows = unit_vulnerability(r.memories, r.baseline);
  constexpr int width = 1100, height = 960, right = width - 30;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const double n = static_cast<double>(std::max<size_t>(rows.size(), 1));
  // Three stacked panels on one x axis (unit index).
  struct Panel {
    const char* ylabel;
    int top, bottom;
  };
  const Panel panels[] = {{"fraction of upsets", 80, 330}, {"ESA increase per upset", 380, 630},
                          {"effective kbit", 680, 890}};
  auto value_range = [&](int p) {
    double lo = 0, hi = 0;
    for (const auto& u : rows)
      for (int t = 0; t < 3; ++t) {
        const double v = p == 0 ? u.sdc_fraction[t] : p == 1 ? u.delta_esa_per_upset[t] : u.effective_bits / 1000;
        if (std::isnan(v)) continue;
        lo = std::min(lo, v);
        hi = std::max(hi, v);
      }
    if (p == 0) hi = std::max(hi, 0.05);
    if (hi <= lo) hi = lo + 1;
    return std::make_pair(lo, hi + 0.08 * (hi - lo));
  };
  int left = 90;
  for (int p = 0; p < 3; ++p) {
    const auto [lo, hi] = value_range(p);
    left = std::max(left, chart::left_margin(chart::Axis{lo, hi, false, panels[p].bottom, panels[p].top}));
  }
  const chart::Axis ax{-0.5, n - 0.5, false, left, right};
  for (int p = 0; p < 3; ++p) {
    const auto [lo, hi] = value_range(p);
    const chart::Axis ay{lo, hi, false, panels[p].bottom, panels[p].top};
    chart::draw_frame(img, ax, ay, p == 0 ? "Single-event upsets: " + r.source.name + " (" +
                                                std::to_string(r.baseline.frames) + " frames)"
                                          : "",
                      p == 2 ? "unit index (dataflow order)" : "", panels[p].ylabel);
    const double slot = (ax.to_px(1) - ax.to_px(0));
    for (const auto& u : rows) {
      if (p == 2) {
        // Effective bits (any SDC) left, critical bits right.
        const int xc = static_cast<int>(ax.to_px(u.index)), half = std::max(1, static_cast<int>(0.35 * slot));
        if (u.effective_bits > 0)
          cv::rectangle(img, {xc - half, ay.px(u.effective_bits / 1000)}, {xc, ay.px(0)}, chart::series_colour(2), cv::FILLED);
        if (u.critical_bits > 0)
          cv::rectangle(img, {xc, ay.px(u.critical_bits / 1000)}, {xc + half, ay.px(0)}, chart::kInk, cv::FILLED);
        continue;
      }
      for (int t = 0; t < 3; ++t) {
        if (std::isnan(u.sdc_fraction[t])) continue;
        const double v = p == 0 ? u.sdc_fraction[t] : u.delta_esa_per_upset[t];
        const int x = static_cast<int>(std::lround(ax.to_px(u.index) + (t - 1) * 0.25 * slot));
        const cv::Scalar& colour = chart::series_colour(t == 2 ? 3 : t);
        cv::circle(img, {x, ay.px(v)}, 4, colour, cv::FILLED, cv::LINE_AA);
        if (p == 0) cv::circle(img, {x, ay.px(u.critical_fraction[t])}, 4, colour, 1, cv::LINE_AA);  // critical: open
      }
    }
  }
  // Legend above the first panel.
  int lx = left;
  for (int t = 0; t < 3; ++t) {
    cv::circle(img, {lx + 8, 58}, 5, chart::series_colour(t == 2 ? 3 : t), cv::FILLED, cv::LINE_AA);
    const std::string label = fault_target_name(kTargets[t]);
    chart::text(img, label, {lx + 20, 63}, chart::kTickScale);
    lx += 40 + chart::text_width(label, chart::kTickScale);
  }
  cv::circle(img, {lx + 8, 58}, 5, chart::kInk, 1, cv::LINE_AA);
  chart::text(img, "open: critical", {lx + 20, 63}, chart::kTickScale);
  lx += 40 + chart::text_width("open: critical", chart::kTickScale);
  cv::rectangle(img, {lx, 52}, {lx + 16, 64}, chart::series_colour(2), cv::FILLED);
  chart::text(img, "bits x SDC fraction", {lx + 22, 63}, chart::kTickScale);
  lx += 40 + chart::text_width("bits x SDC fraction", chart::kTickScale);
  cv::rectangle(img, {lx, 52}, {lx + 16, 64}, chart::kInk, cv::FILLED);
  chart::text(img, "bits x critical fraction", {lx + 22, 63}, chart::kTickScale);
  chart::write_png(path, img);
}

nlohmann::json seu_json(const SeuOptions& o, const std::vector<ExportSeu>& results) {
  using nlohmann::json;
  const CampaignOptions& c = o.campaign;
  json targets = json::array();
  for (FaultTarget t : c.targets) targets.push_back(fault_target_name(t));
  json mitigations = json::array();
  for (Mitigation m : o.mitigations) mitigations.push_back(mitigation_name(m));
  json j = {{"format", "spacequant.seu/1"},
            {"data", o.data},
            {"split", o.split},
            {"images", o.images},
            {"campaign",
             {{"scope", campaign_scope_name(c.scope)},
              {"targets", targets},
              {"units", c.units},
              {"trials", c.trials},
              {"flips", c.flips},
              {"rate", c.rate},
              {"persistence", persistence_name(c.persistence)},
              {"seed", c.seed},
              {"tolerance_deg", c.tolerance_deg},
              {"tolerance_range", c.tolerance_range}}},
            {"protect", o.protect},
            {"mitigations", mitigations},
            {"exports", json::array()}};
  auto campaign_json = [](const DesignMemories& mem, const CampaignResult& cr) {
    const DesignVulnerability d = design_vulnerability(mem, cr);
    json spaces = json::array();
    for (const SpaceSummary& s : cr.spaces) {
      const FaultSpace& sp = mem.spaces[s.space];
      spaces.push_back({{"unit", sp.unit},
                        {"target", fault_target_name(sp.target)},
                        {"stored_bits", s.stored_bits},
                        {"element_bits", sp.element_bits},
                        {"trials", s.trials},
                        {"upsets", s.upsets},
                        {"masked", s.masked},
                        {"sdc", s.sdc},
                        {"detected", s.detected},
                        {"critical", s.critical},
                        {"sdc_fraction", s.sdc_fraction},
                        {"critical_fraction", s.critical_fraction},
                        {"delta_esa_per_upset", s.delta_esa_per_upset},
                        {"max_delta_esa", s.max_delta_esa}});
    }
    return json{{"fault_free_esa", cr.fault_free_esa},
                {"frames", cr.frames},
                {"trials", d.trials},
                {"masked", d.masked},
                {"sdc", d.sdc},
                {"detected", d.detected},
                {"critical", d.critical},
                {"memory_bits", d.memory_bits},
                {"memory_sdc_fraction", d.memory_sdc_fraction},
                {"memory_critical_fraction", d.memory_critical_fraction},
                {"memory_effective_bits", d.memory_effective_bits},
                {"memory_critical_bits", d.memory_critical_bits},
                {"memory_delta_esa_per_upset", d.memory_delta_esa_per_upset},
                {"stream_bits_per_frame", d.stream_bits},
                {"stream_sdc_fraction", d.stream_sdc_fraction},
                {"stream_critical_fraction", d.stream_critical_fraction},
                {"stream_delta_esa_per_upset", d.stream_delta_esa_per_upset},
                {"spaces", spaces}};
  };
  auto resources_json = [](const Resources& r) {
    return json{{"lut", r.lut}, {"bram18", r.bram18}, {"dsp", r.dsp}, {"uram", r.uram}};
  };
  auto budget_json = [&](const BudgetCheck& b) {
    return json{{"total", resources_json(b.total)}, {"utilization", b.utilization}, {"binding", b.binding}, {"fits", b.fits}};
  };
  for (const ExportSeu& r : results) {
    json units = json::array();
    for (const auto& u : unit_vulnerability(r.memories, r.baseline)) {
      json e = {{"index", u.index},         {"unit", u.unit},
                {"kind", u.kind},           {"weight_bits", u.weight_bits},
                {"threshold_bits", u.threshold_bits}, {"stream_bits_per_frame", u.stream_bits},
                {"effective_bits", u.effective_bits}, {"share", u.share},
                {"critical_bits", u.critical_bits}, {"critical_share", u.critical_share}};
      for (int t = 0; t < 3; ++t)
        if (u.ran(kTargets[t])) {
          e[std::string("sdc_fraction_") + fault_target_name(kTargets[t])] = u.sdc_fraction[t];
          e[std::string("critical_fraction_") + fault_target_name(kTargets[t])] = u.critical_fraction[t];
          e[std::string("delta_esa_per_upset_") + fault_target_name(kTargets[t])] = u.delta_esa_per_upset[t];
        }
      units.push_back(e);
    }
    json mit = json::array();
    for (const MitigationResult& m : r.mitigations) {
      json per_unit = json::array();
      for (size_t i = 0; i < m.units.size(); ++i) {
        const UnitMemory before = unit_memory(r.memories, r.baseline, m.units[i]);
        const UnitMemory after = unit_memory(r.memories, m.campaign, m.units[i]);
        per_unit.push_back({{"unit", m.units[i]},
                            {"memory_bits_before", before.bits},
                            {"memory_bits_after", after.bits},
                            {"sdc_fraction_before", before.sdc},
                            {"sdc_fraction_after", after.sdc},
                            {"critical_fraction_before", before.critical},
                            {"critical_fraction_after", after.critical},
                            {"delta_esa_per_upset_before", before.esa},
                            {"delta_esa_per_upset_after", after.esa},
                            {"resources_before", resources_json(m.before.at(i))},
                            {"resources_after", resources_json(m.after.at(i))}});
      }
      mit.push_back({{"mitigation", mitigation_name(m.mitigation)},
                     {"units", per_unit},
                     {"campaign", campaign_json(r.memories, m.campaign)},
                     {"budget", budget_json(m.budget)}});
    }
    j["exports"].push_back({{"name", r.source.name},
                            {"dir", r.source.dir},
                            {"seconds", r.seconds},
                            {"board", r.memories.folding.board.name},
                            {"max_utilization", r.memories.folding.max_utilization},
                            {"budget", budget_json(r.budget)},
                            {"baseline", campaign_json(r.memories, r.baseline)},
                            {"units", units},
                            {"protected_units", r.protected_units},
                            {"mitigations", mit},
                            {"figure", figure_name(r)}});
  }
  return j;
}

std::string seu_trials_csv(const std::vector<ExportSeu>& results) {
  std::ostringstream out;
  out << "export,mitigation,unit,target,trial,upsets,outcome,ecc_corrected,ecc_detected,images_changed,codes_changed,"
         "delta_esa,deviation_eq_deg,deviation_et_m,max_deviation_eq_deg,max_deviation_et_rel,critical\n";
  auto rows = [&](const ExportSeu& r, const char* mitigation, const CampaignResult& c) {
    for (const TrialRecord& t : c.trials) {
      const FaultSpace& sp = r.memories.spaces[t.space];
      out << r.source.name << "," << mitigation << "," << sp.unit << "," << fault_target_name(sp.target) << ","
          << t.trial << "," << t.flips << "," << outcome_name(t.outcome) << "," << t.ecc_corrected << ","
          << t.ecc_detected << "," << t.images_changed << "," << t.codes_changed << "," << fmt("%.9g", t.delta_esa)
          << "," << fmt("%.6g", t.deviation_eq_deg) << "," << fmt("%.6g", t.deviation_et_m) << ","
          << fmt("%.6g", t.max_deviation_eq_deg) << "," << fmt("%.6g", t.max_deviation_et_rel) << "," << t.critical << "\n";
    }
  };
  for (const ExportSeu& r : results) {
    rows(r, "none", r.baseline);
    for (const MitigationResult& m : r.mitigations) rows(r, mitigation_name(m.mitigation), m.campaign);
  }
  return out.str();
}

std::string seu_report_markdown(const SeuOptions& o, const std::vector<ExportSeu>& results) {
  std::ostringstream md;
  md << "# Single-event upsets\n\nCampaign: " << campaign_line(o.campaign, results.empty() ? 0 : results[0].baseline.frames)
     << " (split " << o.split << " of " << o.data << ").\n\n";
  md << "SDC: some output code differs from the fault-free run, unflagged; critical: an SDC that moves some frame's "
        "pose by more than " << fmt("%g", o.campaign.tolerance_deg) << " deg or " << fmt("%g", 100 * o.campaign.tolerance_range)
     << "% of its range from the fault-free pose; masked: every code equal; detected: an ECC word flagged "
        "uncorrectable. Effective bits = stored bits x SDC fraction: an upset rate per bit times it is the SDC rate.\n\n";
  for (const ExportSeu& r : results) {
    const DesignVulnerability d = design_vulnerability(r.memories, r.baseline);
    md << "## " << r.source.name << " (" << r.source.dir << ")\n\n";
    md << "Fault-free ESA score " << fmt("%.4f", r.baseline.fault_free_esa) << " on " << r.baseline.frames
       << " frames; " << d.trials << " trials in " << fmt("%.1f", r.seconds) << " s (with the mitigations). Outcomes: "
       << d.masked << " masked (" << fmt("%.1f", 100.0 * d.masked / std::max(1, d.trials)) << "%), " << d.sdc << " SDC ("
       << fmt("%.1f", 100.0 * d.sdc / std::max(1, d.trials)) << "%; " << d.critical << " critical), " << d.detected
       << " detected.\n\n";
    md << "Memories: " << d.memory_bits << " bits, SDC fraction per upset " << fmt("%.4f", d.memory_sdc_fraction)
       << " (critical " << fmt("%.4f", d.memory_critical_fraction) << "), ESA increase per upset " << fmt("%.2e", d.memory_delta_esa_per_upset) << ", effective bits "
       << fmt("%.0f", d.memory_effective_bits) << ", critical bits " << fmt("%.0f", d.memory_critical_bits)
       << ". Streams: " << d.stream_bits << " bits per frame, SDC fraction "
       << fmt("%.4f", d.stream_sdc_fraction) << " (critical " << fmt("%.4f", d.stream_critical_fraction)
       << "), ESA increase per upset " << fmt("%.2e", d.stream_delta_esa_per_upset)
       << ".\n\n![vulnerability](" << figure_name(r) << ")\n\n";
    const auto rows = unit_vulnerability(r.memories, r.baseline);
    md << "| # | unit | kind | weight bits | threshold bits | stream bits | SDC w | t | a | critical w | t | a | "
          "dESA/upset w | t | a | effective bits | share | critical bits | share |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (const auto& u : rows)
      md << "| " << u.index << " | " << u.unit << " | " << u.kind << " | " << u.weight_bits << " | " << u.threshold_bits
         << " | " << u.stream_bits << " | " << cell(u.sdc_fraction[0]) << " | " << cell(u.sdc_fraction[1]) << " | "
         << cell(u.sdc_fraction[2]) << " | " << cell(u.critical_fraction[0]) << " | " << cell(u.critical_fraction[1])
         << " | " << cell(u.critical_fraction[2]) << " | " << cell(u.delta_esa_per_upset[0], "%.2e") << " | "
         << cell(u.delta_esa_per_upset[1], "%.2e") << " | " << cell(u.delta_esa_per_upset[2], "%.2e") << " | "
         << fmt("%.0f", u.effective_bits) << " | " << fmt("%.1f%%", 100 * u.share) << " | "
         << fmt("%.0f", u.critical_bits) << " | " << fmt("%.1f%%", 100 * u.critical_share) << " |\n";
    std::vector<UnitVulnerability> ranked = rows;
    for (int by_critical = 1; by_critical >= 0; --by_critical) {
      std::sort(ranked.begin(), ranked.end(), [&](const auto& a, const auto& b) {
        return by_critical ? a.critical_bits > b.critical_bits : a.effective_bits > b.effective_bits;
      });
      md << (by_critical ? "\nMost vulnerable memories by critical bits:" : "Most vulnerable by effective bits (any SDC):");
      for (size_t i = 0; i < ranked.size() && i < 5; ++i) {
        const double v = by_critical ? ranked[i].critical_bits : ranked[i].effective_bits;
        if (v <= 0) break;
        md << (i ? ", " : " ") << ranked[i].unit << " " << fmt("%.0f", v) << " ("
           << fmt("%.1f%%", 100 * (by_critical ? ranked[i].critical_share : ranked[i].share)) << ")";
      }
      md << ".\n\n";
    }
    md << "Unprotected design on " << r.memories.folding.board.name << ": LUT " << fmt("%.0f", r.budget.total.lut)
       << ", BRAM18 " << fmt("%.0f", r.budget.total.bram18) << ", DSP " << fmt("%.0f", r.budget.total.dsp)
       << "; utilization " << fmt("%.1f%%", 100 * r.budget.utilization) << " (" << r.budget.binding << ", limit "
       << fmt("%.0f%%", 100 * r.memories.folding.max_utilization) << ").\n\n";
    if (!r.mitigations.empty()) {
      md << "### Mitigations on " << r.protected_units.size() << " unit(s) (--protect " << o.protect << ")\n\n"
         << "| mitigation | unit | memory bits | SDC fraction per upset | critical | dESA per upset | LUT | BRAM18 |\n"
         << "|---|---|---|---|---|---|---|---|\n";
      for (const MitigationResult& m : r.mitigations)
        for (size_t i = 0; i < m.units.size(); ++i) {
          const UnitMemory before = unit_memory(r.memories, r.baseline, m.units[i]);
          const UnitMemory after = unit_memory(r.memories, m.campaign, m.units[i]);
          md << "| " << mitigation_name(m.mitigation) << " | " << m.units[i] << " | " << before.bits << " -> "
             << after.bits << " | " << fmt("%.4f", before.sdc) << " -> " << fmt("%.4f", after.sdc) << " | "
             << fmt("%.4f", before.critical) << " -> " << fmt("%.4f", after.critical) << " | "
             << fmt("%.2e", before.esa) << " -> " << fmt("%.2e", after.esa) << " | " << fmt("%.0f", m.before[i].lut)
             << " -> " << fmt("%.0f", m.after[i].lut) << " | " << fmt("%.0f", m.before[i].bram18) << " -> "
             << fmt("%.0f", m.after[i].bram18) << " |\n";
        }
      md << "\n";
      for (const MitigationResult& m : r.mitigations) {
        const DesignVulnerability dm = design_vulnerability(r.memories, m.campaign);
        md << "- " << mitigation_name(m.mitigation) << ": " << dm.trials << " trials, " << dm.sdc << " SDC, " << dm.detected
           << " detected, " << dm.masked << " masked; design LUT " << fmt("%.0f", m.budget.total.lut) << ", BRAM18 "
           << fmt("%.0f", m.budget.total.bram18) << ", DSP " << fmt("%.0f", m.budget.total.dsp) << ": utilization "
           << fmt("%.1f%%", 100 * m.budget.utilization) << " (" << m.budget.binding << "), "
           << (m.budget.fits ? "fits" : "does NOT fit") << " the board at "
           << fmt("%.0f%%", 100 * r.memories.folding.max_utilization) << ".\n";
      }
      md << "\n";
    }
  }
  if (results.size() > 1) {
    md << "## Bit-width maps compared\n\n| export | memory bits | SDC fraction (memories) | critical fraction | "
          "effective bits | critical bits | dESA per upset (memories) | stream bits per frame | SDC fraction (streams) | "
          "critical fraction | fault-free ESA | LUT | BRAM18 |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (const ExportSeu& r : results) {
      const DesignVulnerability d = design_vulnerability(r.memories, r.baseline);
      md << "| " << r.source.name << " | " << d.memory_bits << " | " << fmt("%.4f", d.memory_sdc_fraction) << " | "
         << fmt("%.4f", d.memory_critical_fraction) << " | " << fmt("%.0f", d.memory_effective_bits) << " | "
         << fmt("%.0f", d.memory_critical_bits) << " | " << fmt("%.2e", d.memory_delta_esa_per_upset) << " | "
         << d.stream_bits << " | " << fmt("%.4f", d.stream_sdc_fraction) << " | "
         << fmt("%.4f", d.stream_critical_fraction) << " | "
         << fmt("%.4f", r.baseline.fault_free_esa) << " | " << fmt("%.0f", r.budget.total.lut) << " | "
         << fmt("%.0f", r.budget.total.bram18) << " |\n";
    }
    md << "\n";
  }
  return md.str();
}

std::vector<std::string> write_seu_outputs(const SeuOptions& o, const std::vector<ExportSeu>& results) {
  std::vector<std::string> files;
  for (const ExportSeu& r : results) {
    plot_vulnerability(join_path(o.out, figure_name(r)), r);
    files.push_back(figure_name(r));
  }
  write_file_atomic(join_path(o.out, "trials.csv"), seu_trials_csv(results));
  write_file_atomic(join_path(o.out, "report.md"), seu_report_markdown(o, results));
  write_json_atomic(join_path(o.out, "seu.json"), seu_json(o, results));
  files.insert(files.end(), {"trials.csv", "report.md", "seu.json"});
  return files;
}

}  // namespace sq
