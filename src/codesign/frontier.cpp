// The frontier's table and figure (codesign.h), from frontier.json.
#include <algorithm>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <opencv2/imgproc.hpp>
#include <set>
#include <sstream>

#include "codesign/codesign.h"
#include "util/chart.h"
#include "util/error.h"
#include "util/strings.h"

namespace sq {

namespace {

std::string esa_cell(const nlohmann::json& d) {
  if (d.contains("diverged")) return "diverged";
  if (!d.contains("esa_mean")) return "(incomplete)";
  return format_double("%.4f", d.at("esa_mean").get<double>()) + " [" + format_double("%.4f", d.at("esa_ci95").at(0).get<double>()) + ", " +
         format_double("%.4f", d.at("esa_ci95").at(1).get<double>()) + "]";
}

std::string verdict_cell(const nlohmann::json& d) {
  if (!d.contains("against_reference")) return "(the reference)";
  const nlohmann::json& v = d.at("against_reference");
  std::string s = v.at("verdict").get<std::string>();
  if (v.contains("difference"))
    s += " " + format_double("%+.4f", v.at("difference").get<double>()) + " [" + format_double("%+.4f", v.at("ci95").at(0).get<double>()) + ", " +
         format_double("%+.4f", v.at("ci95").at(1).get<double>()) + "]";
  return s;
}

std::string design_cell(const nlohmann::json& d) {
  const nlohmann::json& g = d.at("design");
  if (!g.contains("total")) return g.at("binding").get<std::string>();
  const nlohmann::json& r = g.at("total");
  return format_double("%.0f", r.at("lut").get<double>()) + " LUT, " + format_double("%.0f", r.at("bram18").get<double>()) + " BRAM18, " +
         format_double("%.0f", r.at("dsp").get<double>()) + " DSP; " + format_double("%.0f", 100 * g.at("utilization").get<double>()) + "% " +
         g.at("binding").get<std::string>() + (g.at("fits").get<bool>() ? ", fits" : ", **does not fit**") + "; " +
         format_double("%.1f", g.at("fps").get<double>()) + " FPS estimated";
}

enum class Role { Reference, Alloc, Uniform, Random };
Role role_of(const std::string& r) {
  return r == "reference" ? Role::Reference : r == "alloc" ? Role::Alloc : r == "uniform" ? Role::Uniform : Role::Random;
}
const char* role_label(Role r) {
  switch (r) {
    case Role::Reference: return "reference map";
    case Role::Alloc: return "allocated";
    case Role::Uniform: return "uniform";
    case Role::Random: return "random, equal cost";
  }
  return "?";
}

// Filled where the design fits, hollow where it does not.
void marker(cv::Mat& img, cv::Point at, Role r, bool fits) {
  const cv::Scalar ink = r == Role::Reference ? chart::kInk
                         : r == Role::Alloc   ? chart::series_colour(0)
                         : r == Role::Uniform ? chart::series_colour(1)
                                              : chart::series_colour(2);
  const int fill = fits ? cv::FILLED : 2;
  switch (r) {
    case Role::Reference: cv::rectangle(img, at - cv::Point(6, 6), at + cv::Point(6, 6), ink, fill, cv::LINE_AA); break;
    case Role::Alloc: cv::circle(img, at, 6, ink, fill, cv::LINE_AA); break;
    case Role::Uniform: {
      std::vector<cv::Point> p{at + cv::Point(0, -7), at + cv::Point(7, 0), at + cv::Point(0, 7), at + cv::Point(-7, 0)};
      if (fits) cv::fillConvexPoly(img, p, ink, cv::LINE_AA);
      else cv::polylines(img, p, true, ink, 2, cv::LINE_AA);
      break;
    }
    case Role::Random: cv::drawMarker(img, at, ink, cv::MARKER_CROSS, 12, fits ? 3 : 1, cv::LINE_AA); break;
  }
}

// Where the designs are at another input size than the training's.
std::string deploy_note(const nlohmann::json& config) {
  if (!config.contains("deploy_size") || config.at("deploy_size").at(0).get<int>() <= 0) return "";
  return " The designs are priced and folded for " + std::to_string(config.at("deploy_size").at(0).get<int>()) + "x" +
         std::to_string(config.at("deploy_size").at(1).get<int>()) +
         " input (--deploy-size); the ESA is measured at the training's input size.";
}

// The chosen design's rtlsim and synth-rtl, in a few lines.
void chosen_section(std::ostringstream& out, const nlohmann::json& m) {
  out << "\n## The chosen design measured\n\n`" << m.at("map").get<std::string>() << "` at " << format_double("%g", m.at("fps").get<double>())
      << " FPS (" << m.at("why").get<std::string>() << "), exported as Verilog to chosen/export/.\n\n";
  if (m.contains("export_error")) {
    out << "- Not exported: " << m.at("export_error").get<std::string>() << "\n";
    return;
  }
  if (m.contains("rtlsim")) {
    const nlohmann::json& r = m.at("rtlsim");
    if (r.contains("error"))
      out << "- rtlsim failed: " << r.at("error").get<std::string>() << "\n";
    else
      out << "- rtlsim (Verilator): " << r.at("frames").get<int>() << " frames, " << r.at("codes").get<int64_t>() << " codes, "
          << r.at("mismatches").get<int64_t>() << " differ from the integer engine"
          << (r.at("bit_exact").get<bool>() ? " (bit-exact)" : " (**not bit-exact**)") << "; "
          << format_double("%.1f", r.at("fps").get<double>()) << " FPS measured (" << r.at("interval_cycles").get<int64_t>()
          << " clocks a frame), " << format_double("%.1f", r.at("estimated_fps").get<double>()) << " estimated (chosen/rtlsim.json).\n";
  }
  if (m.contains("synthesis")) {
    const nlohmann::json& y = m.at("synthesis");
    if (y.contains("error")) {
      out << "- synth-rtl failed: " << y.at("error").get<std::string>() << "\n";
    } else {
      const nlohmann::json& u = y.at("utilization");
      const bool partial = y.contains("units") && !y.at("units").empty();
      out << "- synth-rtl (" << y.at("yosys").get<std::string>() << ", "
          << (partial ? "only the blocks of " + y.at("units").dump() + ", a part of the design" : std::string("every block"))
          << " out of context): "
          << format_double("%.0f", y.at("lut").get<double>()) << " LUT (" << format_double("%.1f", 100 * u.at("lut").get<double>()) << "%), "
          << format_double("%.0f", y.at("bram18").get<double>()) << " BRAM18 (" << format_double("%.1f", 100 * u.at("bram18").get<double>())
          << "%), " << format_double("%.0f", y.at("dsp").get<double>()) << " DSP (" << format_double("%.1f", 100 * u.at("dsp").get<double>())
          << "%) of the board; the cost model " << format_double("%.0f", y.at("model").at("lut").get<double>()) << " LUT, "
          << format_double("%.0f", y.at("model").at("bram18").get<double>()) << " BRAM18; deepest block "
          << y.at("levels").get<int>() << " logic levels (limit " << y.at("level_limit").get<int>() << ")";
      if (y.at("timed_out").get<int64_t>() > 0) out << "; **" << y.at("timed_out").get<int64_t>() << " blocks not mapped in time, not in the totals**";
      out << " (chosen/export/rtl/synthesis.md).\n";
    }
  }
}

}  // namespace

std::string frontier_markdown(const nlohmann::json& f) {
  std::ostringstream out;
  const nlohmann::json& c = f.at("config");
  out << "# Co-design frontier: frame rate against accuracy on the " << c.at("board").get<std::string>() << "\n\n"
      << "**" << f.at("answer").at("line").get<std::string>() << "**\n\n"
      << "Each rate's maps are allocated from the sweep's `" << f.at("allocation_method").at("method").get<std::string>()
      << "` sensitivities (" << f.at("allocation_method").at("reason").get<std::string>() << ") within " << format_double("%.0f", 100 * c.at("allocation_budget").get<double>())
      << "% of the board's LUT and BRAM18 for the layers' units at that rate (cost model); every map is trained by QAT with "
      << f.at("seeds").get<int>() << " paired seed(s) and scored on `"
      << f.at("report_split").value("split", std::string("?")) << "` (" << f.at("report_split").value("images", 0)
      << " images); verdicts against the reference (`" << c.at("reference").get<std::string>() << "` at "
      << format_double("%g", c.at("reference_fps").get<double>()) << " FPS) by paired bootstrap CIs and TOST with margin "
      << format_double("%g", f.at("margin").get<double>()) << " ESA (lower ESA is better). A design fits when its whole folded design "
      << "(units, width converters, FIFOs; the first seed's checkpoint) takes at most "
      << format_double("%.0f", 100 * c.at("max_utilization").get<double>()) << "% of every resource." << deploy_note(c) << "\n\n"
      << "| FPS | design | map | weight kbits | the layers' units (LUT, BRAM18) | the whole design | ESA [95% CI] | "
         "against the reference (ESA difference [95% CI]) |\n|---|---|---|---|---|---|---|---|\n";
  for (const auto& d : f.at("designs")) {
    out << "| " << format_double("%g", d.at("fps").get<double>()) << " | " << role_label(role_of(d.at("role"))) << " | `"
        << d.at("map").get<std::string>() << "`"
        << (d.at("trained_as") != d.at("map") ? " (= `" + d.at("trained_as").get<std::string>() + "`)" : std::string()) << " | "
        << format_double("%.1f", d.at("weight_kbits").get<double>()) << " | " << format_double("%.0f", d.at("layer_cost").at("lut").get<double>())
        << ", " << format_double("%.0f", d.at("layer_cost").at("bram18").get<double>()) << " | " << design_cell(d) << " | "
        << esa_cell(d) << " | " << verdict_cell(d) << " |\n";
  }
  if (!f.at("unallocated").empty()) {
    out << "\nRates with no map within the allocation's budget:\n\n";
    for (const auto& u : f.at("unallocated"))
      out << "- " << format_double("%g", u.at("fps").get<double>()) << " FPS: " << u.at("reason").get<std::string>() << "\n";
  }
  if (f.contains("chosen")) chosen_section(out, f.at("chosen"));
  out << "\nThe figure: frontier.png (ESA with its 95% CI against the frame rate; filled markers fit the board, "
         "hollow ones do not).\n";
  return out.str();
}

void write_frontier_figure(const nlohmann::json& f, const std::string& path) {
  struct Point {
    double fps, mean, low, high;
    Role role;
    bool fits;
  };
  std::vector<Point> points;
  for (const auto& d : f.at("designs")) {
    if (!d.contains("esa_mean")) continue;
    points.push_back({d.at("fps").get<double>(), d.at("esa_mean").get<double>(), d.at("esa_ci95").at(0).get<double>(),
                      d.at("esa_ci95").at(1).get<double>(), role_of(d.at("role")), d.at("design").at("fits").get<bool>()});
  }
  SQ_CHECK(!points.empty(), "frontier figure: no design has all its seeds scored");
  double xlo = 1e300, xhi = -1e300, ylo = 1e300, yhi = -1e300;
  for (const auto& p : points) {
    xlo = std::min(xlo, p.fps), xhi = std::max(xhi, p.fps);
    ylo = std::min(ylo, p.low), yhi = std::max(yhi, p.high);
  }
  const double xpad = std::max(0.06 * (xhi - xlo), 10.0), ypad = std::max(0.08 * (yhi - ylo), 1e-3);
  const int width = 760, height = 500, top = 70, bottom = height - 60, right = width - 30;
  cv::Mat img(height, width, CV_8UC3, cv::Scalar(255, 255, 255));
  const chart::Axis ay{ylo - ypad, yhi + ypad, false, bottom, top};
  const chart::Axis ax{xlo - xpad, xhi + xpad, false, chart::left_margin(ay), right};
  chart::draw_frame(img, ax, ay, "Accuracy against frame rate on the " + f.at("config").at("board").get<std::string>(),
                    "frame rate the design is folded for (FPS)", "ESA score (lower is better), 95% CI");
  // The reference's ESA as a line across, the allocated designs joined.
  for (const auto& p : points)
    if (p.role == Role::Reference) cv::line(img, {ax.p0, ay.px(p.mean)}, {ax.p1, ay.px(p.mean)}, chart::kGrid * 0.8, 1, cv::LINE_AA);
  std::vector<cv::Point> front;
  for (const auto& p : points)
    if (p.role == Role::Alloc) front.push_back({ax.px(p.fps), ay.px(p.mean)});
  std::sort(front.begin(), front.end(), [](const cv::Point& a, const cv::Point& b) { return a.x < b.x; });
  if (front.size() > 1) cv::polylines(img, front, false, chart::series_colour(0), 2, cv::LINE_AA);
  std::set<Role> roles;
  for (const auto& p : points) {
    // Controls beside their rate's allocation, so that the bars do not hide each other.
    const int shift = p.role == Role::Uniform ? 9 : p.role == Role::Random ? -9 : 0;
    const int px = ax.px(p.fps) + shift;
    cv::line(img, {px, ay.px(p.low)}, {px, ay.px(p.high)}, chart::kGrid * 0.6, 1, cv::LINE_AA);
    marker(img, {px, ay.px(p.mean)}, p.role, p.fits);
    roles.insert(p.role);
  }
  int lx = ax.p0 + 8;
  for (Role r : roles) {
    marker(img, {lx + 6, top - 22}, r, true);
    chart::text(img, role_label(r), {lx + 16, top - 17}, chart::kTickScale);
    lx += 28 + chart::text_width(role_label(r), chart::kTickScale);
  }
  chart::text(img, "hollow: does not fit", {lx + 6, top - 17}, chart::kTickScale);
  chart::write_png(path, img);
}

}  // namespace sq
