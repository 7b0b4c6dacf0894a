#include "sensitivity/plot.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "sensitivity/ranking.h"
#include "util/chart.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace {

using chart::Axis;
using chart::kTickScale;
using chart::text;
using chart::text_width;
const cv::Scalar kBaseline(40, 40, 200), kBand(228, 228, 250);

std::string fmt_number(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.4f", v);
  return b;
}

// One method's rows: y is the ESA score (qat, ptq; the first baseline dashed) or the
// predicted loss increase at the probe (hessian, no baseline).
void plot_one(const std::string& path, const std::string& title, const std::string& xlabel,
              const std::vector<SweepRow>& rows, double (*x_of)(const SweepRow&), bool log_x) {
  const bool hessian = !rows.empty() && predicts_loss(rows.front().method);
  auto y_of = [hessian](const SweepRow& r) {
    if (!hessian) return r.esa_score;
    const auto it = r.predicted_delta.find(Probe::parse(r.probe).bits);
    return it == r.predicted_delta.end() ? 0.0 : it->second;
  };
  cv::Mat img(kPlotHeight, kPlotWidth, CV_8UC3, cv::Scalar(255, 255, 255));
  std::vector<const SweepRow*> points;
  const SweepRow* baseline = nullptr;
  double spread_lo = 1e300, spread_hi = -1e300;  // the baselines' ESA: the method's seed spread
  int baselines = 0;
  for (const auto& r : rows) {
    if (r.is_baseline()) {
      if (hessian) continue;
      if (!baseline) baseline = &r;
      spread_lo = std::min(spread_lo, r.esa_score);
      spread_hi = std::max(spread_hi, r.esa_score);
      ++baselines;
    } else if (!log_x || x_of(r) > 0) {
      points.push_back(&r);
    }
  }
  // The legend sits above the plot box, off the data: one row per entry that fits.
  std::map<std::string, int> series;
  for (const auto* r : points) series.emplace(r->method + " probe " + r->probe, static_cast<int>(series.size()));
  std::vector<std::string> legend;
  for (const auto& [name, s] : series) legend.push_back(name);
  if (baseline) legend.push_back("baseline " + baseline->base + " (" + baseline->method + ")");
  const bool band = baselines >= 2 && spread_hi > spread_lo;
  if (band) legend.push_back("baseline spread (" + std::to_string(baselines) + " seeds)");
  int legend_rows = 1, legend_x = 0;
  for (const auto& entry : legend) {
    const int w = 36 + text_width(entry, kTickScale);
    if (legend_x > 0 && legend_x + w > kPlotWidth - 120) ++legend_rows, legend_x = 0;
    legend_x += w;
  }
  const int top = 48 + 20 * legend_rows, bottom = kPlotHeight - 70, right = kPlotWidth - 30;
  double xlo = 1e300, xhi = -1e300, ylo = 1e300, yhi = -1e300;
  for (const auto* r : points) {
    xlo = std::min(xlo, x_of(*r));
    xhi = std::max(xhi, x_of(*r));
    ylo = std::min(ylo, y_of(*r));
    yhi = std::max(yhi, y_of(*r));
  }
  if (baseline) {
    ylo = std::min(ylo, spread_lo);
    yhi = std::max(yhi, spread_hi);
  }
  if (points.empty()) xlo = log_x ? 1 : 0, xhi = log_x ? 10 : 1;
  if (ylo > yhi) ylo = 0, yhi = 1;
  if (log_x) {
    xlo = std::pow(10, std::floor(std::log10(xlo)));
    xhi = std::pow(10, std::ceil(std::log10(xhi * 1.0001)));
  } else {
    const double pad = std::max(0.5, 0.03 * (xhi - xlo));
    xlo -= pad, xhi += pad;
  }
  const double ypad = std::max(1e-3, 0.08 * (yhi - ylo));
  ylo -= ypad, yhi += ypad;
  const Axis ay{ylo, yhi, false, bottom, top};
  const int left = chart::left_margin(ay);
  const Axis ax{xlo, xhi, log_x, left, right};
  if (band) cv::rectangle(img, {left, ay.px(spread_hi)}, {right, ay.px(spread_lo)}, kBand, cv::FILLED);
  chart::draw_frame(img, ax, ay, title, xlabel, hessian ? "predicted loss increase (Hessian)" : "ESA score (validation)");
  if (baseline) {
    const int py = static_cast<int>(std::lround(ay.to_px(baseline->esa_score)));
    for (int x = left; x < right; x += 14) cv::line(img, {x, py}, {std::min(x + 8, right), py}, kBaseline, 2);
  }
  for (const auto* r : points) {
    const int s = series.at(r->method + " probe " + r->probe);
    const cv::Point p(static_cast<int>(std::lround(ax.to_px(x_of(*r)))),
                      static_cast<int>(std::lround(ay.to_px(y_of(*r)))));
    cv::circle(img, p, 5, chart::series_colour(s), cv::FILLED, cv::LINE_AA);
    if (!log_x) text(img, std::to_string(r->layer), {p.x, p.y - 9}, 0.35, 1);
  }
  int lx = 60, ly = 58;  // the rows counted above
  for (size_t e = 0; e < legend.size(); ++e) {
    const int w = 36 + text_width(legend[e], kTickScale);
    if (lx > 60 && lx + w > kPlotWidth - 60) lx = 60, ly += 20;
    if (e < series.size())
      cv::circle(img, {lx + 10, ly - 5}, 5, chart::series_colour(series.at(legend[e])), cv::FILLED, cv::LINE_AA);
    else if (band && e + 1 == legend.size())
      cv::rectangle(img, {lx, ly - 10}, {lx + 22, ly}, kBand, cv::FILLED);
    else
      for (int x = lx; x < lx + 22; x += 14) cv::line(img, {x, ly - 5}, {x + 8, ly - 5}, kBaseline, 2);
    text(img, legend[e], {lx + 28, ly}, kTickScale);
    lx += w;
  }
  chart::write_png(path, img);
}

}  // namespace

std::vector<std::string> plot_sweep(const std::string& dir, const std::vector<SweepRow>& rows) {
  SQ_CHECK(!rows.empty(), "sensitivity plot: '" << results_path(dir) << "' has no rows");
  std::vector<std::string> paths;
  for (SweepMethod m : all_sweep_methods()) {
    std::vector<SweepRow> mine;
    for (const auto& r : rows)
      if (r.method == sweep_method_name(m)) mine.push_back(r);
    if (mine.empty()) continue;
    // The paper's method keeps the figure names it always had.
    const std::string prefix = m == SweepMethod::Qat ? "" : std::string(sweep_method_name(m)) + "_";
    const std::string how = std::string(" (") + sweep_method_name(m) + ")";
    const std::string y = predicts_loss(m) ? "Sensitivity: predicted loss increase" : "Sensitivity: ESA score";
    paths.push_back(join_path(dir, prefix + "esa_vs_index.png"));
    plot_one(paths.back(), y + " with one layer probed" + how, "layer index", mine,
             [](const SweepRow& r) { return static_cast<double>(r.layer); }, false);
    paths.push_back(join_path(dir, prefix + "esa_vs_params.png"));
    plot_one(paths.back(), y + " vs layer size" + how, "weight parameters of the layer (log)", mine,
             [](const SweepRow& r) { return static_cast<double>(r.params); }, true);
    paths.push_back(join_path(dir, prefix + "esa_vs_macs.png"));
    plot_one(paths.back(), y + " vs layer compute" + how, "MACs of the layer (log)", mine,
             [](const SweepRow& r) { return static_cast<double>(r.macs); }, true);
  }
  return paths;
}

namespace {

std::string fmt_rho(double v) {
  if (std::isnan(v)) return "-";
  char b[32];
  std::snprintf(b, sizeof b, "%.2f", v);
  return b;
}

void method_tables(std::ostringstream& os, const std::vector<MethodRanking>& rankings) {
  char buf[360];
  for (const auto& m : rankings) {
    const bool hessian = predicts_loss(m.method);
    os << "## Method " << m.method << "\n\n";
    if (m.method == sweep_method_name(SweepMethod::Hessian)) {
      os << "Predicted loss increase at the probe: Tr(H) / n x ||Q(W) - W||^2 (HAWQ-V2, the Float32 model), +- the "
            "Hutchinson standard error; most sensitive first.\n\n";
    } else if (hessian) {
      os << "Predicted loss increase at the probe: Tr(H) / n x the error left after the per-channel rescale batch norm "
            "absorbs, min_a ||a Q_b(W_c) - Q_8(W_c)||^2, with the Hessian of the int8 QAT model (fake quantizers "
            "straight through), +- the Hutchinson standard error; most sensitive first.\n\n";
    } else {
      os << "Baseline ESA";
      for (double b : m.baselines) os << " " << fmt_number(b);
      if (m.baselines.size() >= 2) os << " (seed spread " << fmt_number(m.spread) << ")";
      os << ". Layers ranked by the ESA their probe costs (mean run ESA over the R repeats - mean baseline ESA); a "
            "delta not above its sigma (the spread x sqrt(1/R + 1/baselines)) is noise.\n\n";
    }
    os << "| rank | layer | name | role | params | MACs | probe | R | " << (hessian ? "val loss" : "ESA")
       << " | delta | sigma | above noise |\n|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    int rank = 1;
    for (const auto& l : m.layers) {
      const SweepRow& r = l.row;
      std::snprintf(buf, sizeof buf, "| %d | %d | %s | %s | %lld | %lld | %s | %d | %.4f | %+.4g | %.4g | %s |\n", rank++,
                    r.layer, r.name.c_str(), r.role.c_str(), static_cast<long long>(r.params),
                    static_cast<long long>(r.macs), r.probe.c_str(), r.merged_repeats,
                    hessian ? r.val_loss : r.esa_score, l.delta, l.sigma, l.delta > l.sigma ? "yes" : "no");
      os << buf;
    }
    os << "\n";
  }
}

void reliability_tables(std::ostringstream& os, const std::vector<MethodRanking>& rankings, int top_k) {
  const auto reliabilities = test_retest(rankings, top_k);
  os << "## Test-retest reliability\n\n"
        "Spearman rho between two repeats of a method with different seeds (qat: training order and augmentation; "
        "ptq: the batch-norm re-estimation images; hessian: the batches and Rademacher vectors), over every layer "
        "both measured and over the union of each repeat's top "
     << top_k << " (the layers an allocation gives more bits). A method agrees with another at most sqrt(r_a r_b).\n\n";
  if (reliabilities.empty()) {
    os << "(no method measured the same layers twice: `sensitivity run --repeat 1`)\n\n";
  } else {
    os << "| method | probe | repeats | layers | Spearman rho | Spearman@top-" << top_k << " |\n|---|---|---|---|---|---|\n";
    for (const auto& r : reliabilities)
      os << "| " << r.method << " | " << r.probe << " | " << r.repeat_a << " vs " << r.repeat_b << " | " << r.layers
         << " | " << fmt_rho(r.rho) << " | " << fmt_rho(r.rho_top) << " |\n";
    os << "\n";
  }
  const auto agreements = method_agreements(rankings, top_k, reliabilities);
  os << "## Agreement between methods\n\n";
  if (agreements.empty()) {
    os << "(no two methods measured 3 or more of the same layers with the same probe)\n\n";
    return;
  }
  os << "Spearman rho over the layers both measured (the mean over repeats), over the union of their top " << top_k
     << ", and the ceiling sqrt(r_a r_b) their test-retest reliabilities allow.\n\n"
     << "| methods | probe | layers | Spearman rho | Spearman@top-" << top_k << " | ceiling |\n|---|---|---|---|---|---|\n";
  for (const auto& a : agreements)
    os << "| " << a.a << " vs " << a.b << " | " << a.probe << " | " << a.layers << " | " << fmt_rho(a.rho) << " | "
       << fmt_rho(a.rho_top) << " | " << fmt_rho(a.ceiling) << " |\n";
  os << "\n";
}

void per_bit_tables(std::ostringstream& os, const std::vector<SweepRow>& rows) {
  const auto checks = per_bit_checks(rows);
  if (checks.empty()) return;
  os << "## Hessian predictions against measured per-bit drops\n\n"
        "The layers a post-training probe measured at two or more weight bit widths: the validation-loss increase "
        "(probe - mean baseline; ptq: batch norm re-estimated, ptq-raw: as trained) against each Hessian method's "
        "predicted increase at the same bits.\n\n"
        "| method | measured by | layers | points | Spearman rho (all points) | Spearman over layers, per bit width | "
        "median predicted / measured |\n|---|---|---|---|---|---|---|\n";
  std::vector<std::string> columns;  // "measured: ptq", "hessian", ... in first-seen order
  std::map<std::pair<int, int>, std::map<std::string, double>> cells;  // (layer, bits) -> column -> value
  const auto column = [&](const std::string& name) {
    if (std::find(columns.begin(), columns.end(), name) == columns.end()) columns.push_back(name);
    return name;
  };
  for (const auto& c : checks) {
    os << "| " << c.method << " | " << c.measured_by << " | " << c.layers << " | " << c.points.size() << " | "
       << fmt_rho(c.rho) << " | ";
    bool first = true;
    for (const auto& [bits, rho] : c.rho_at_bits) {
      os << (first ? "" : ", ") << bits << " bits " << fmt_rho(rho);
      first = false;
    }
    if (first) os << "-";
    char ratio[32];
    std::snprintf(ratio, sizeof ratio, "%.3g", c.median_ratio);
    os << " | " << (std::isnan(c.median_ratio) ? "-" : ratio) << " |\n";
    const std::string measured = column("measured: " + c.measured_by), predicted = column(c.method);
    for (const auto& p : c.points) {
      cells[{p.layer, p.bits}][measured] = p.measured;
      cells[{p.layer, p.bits}][predicted] = p.predicted;
    }
  }
  os << "\n| layer | weight bits | ";
  for (const auto& name : columns) os << name << " | ";
  os << "\n|---|---|";
  for (size_t i = 0; i < columns.size(); ++i) os << "---|";
  os << "\n";
  char buf[64];
  for (const auto& [key, row] : cells) {
    os << "| " << key.first << " | " << key.second << " | ";
    for (const auto& name : columns) {
      if (const auto it = row.find(name); it != row.end()) {
        std::snprintf(buf, sizeof buf, name.rfind("measured", 0) == 0 ? "%+.4g" : "%.4g", it->second);
        os << buf << " | ";
      } else {
        os << "- | ";
      }
    }
    os << "\n";
  }
  os << "\n";
}

}  // namespace

void write_sweep_report(const std::string& path, const std::vector<SweepRow>& rows, int top_k,
                        const std::vector<DivergedRun>& diverged) {
  const auto rankings = rank_methods(rows);
  std::ostringstream os;
  os << "# Layer sensitivity\n\n";
  method_tables(os, rankings);
  reliability_tables(os, rankings, top_k);
  per_bit_tables(os, rows);
  if (!diverged.empty()) {
    os << "## Diverged runs\n\nThese runs diverged after their retries (`diverged.jsonl`); they have no row, so "
          "their layers are missing from the rankings above:\n\n";
    for (const auto& d : diverged) os << "- " << d.text() << "\n";
    os << "\n";
  }
  write_file_atomic(path, os.str());
}

}  // namespace sq
