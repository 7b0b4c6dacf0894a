#include "study/report.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "codesign/codesign.h"
#include "export/engine/engine_agreement.h"
#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "sensitivity/ranking.h"
#include "sensitivity/results.h"
#include "study/study.h"
#include "util/cpus.h"
#include "util/fs.h"

namespace sq {

namespace fs = std::filesystem;

namespace {

std::string machine() {
  std::ifstream cpu("/proc/cpuinfo");
  std::string line, model = "unknown CPU";
  while (std::getline(cpu, line))
    if (line.rfind("model name", 0) == 0) {
      model = line.substr(line.find(':') + 2);
      break;
    }
  const int cpus = affinity_cpus();  // the process's CPUs, not the machine's
  return model + ", " + std::to_string(cpus) + " CPU" + (cpus == 1 ? "" : "s") + " (of " +
         std::to_string(online_cpus()) + ")";
}

std::string fmt(const char* f, double v) {
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

void table_one(std::ostringstream& out, const std::string& dir) {
  std::vector<nlohmann::json> rows;
  if (file_exists(join_path(dir, "eval.json"))) {
    const nlohmann::json eval = read_json_file(join_path(dir, "eval.json"));
    for (const auto& r : eval.at("rows")) rows.push_back(r);
  }
  nlohmann::json csim, agreement;
  if (file_exists(join_path(dir, "eval.json"))) agreement = read_json_file(join_path(dir, "eval.json")).value("agreement", nlohmann::json());
  if (file_exists(join_path(dir, "csim.json"))) {
    csim = read_json_file(join_path(dir, "csim.json"));
    rows.push_back(csim.at("metrics"));
  }
  nlohmann::json rtlsim;
  if (file_exists(join_path(dir, "rtlsim.json"))) rtlsim = read_json_file(join_path(dir, "rtlsim.json"));
  // rtlsim's rows cover only the frames it simulated: the allocated model's row on the
  // same images stands above it.
  if (rtlsim.contains("metrics")) {
    rows.push_back(rtlsim.at("reference_metrics"));
    rows.push_back(rtlsim.at("metrics"));
  }
  out << "## Table I analogue (validation split)\n\n";
  if (rows.empty()) {
    out << "(the eval stage has not run yet)\n\n";
    return;
  }
  const double float_esa = rows[0].at("esa_score");
  // A row over fewer images (rtlsim's) is not compared with Float32's.
  auto same_images = [&](const nlohmann::json& r) { return r.value("count", 0) == rows[0].value("count", 0); };
  const std::map<std::string, std::string> paper{{"Int8 QAT", "+3.7%"}, {"paper mixed QAT", "+39%"}};
  out << "| model | ESA score | e_q (deg) | e_t (m) | ESA vs Float32 | the paper |\n|---|---|---|---|---|---|\n";
  for (const auto& r : rows) {
    const std::string name = r.at("name");
    const double esa = r.at("esa_score");
    const auto p = paper.find(name);
    out << "| " << name << " | " << fmt("%.4f", esa) << " | " << fmt("%.2f", r.at("e_q_deg").get<double>()) << " | "
        << fmt("%.3f", r.at("e_t_m").get<double>()) << " | "
        << (name == "Float32" || !same_images(r) ? std::string("-") : fmt("%+.1f%%", 100 * (esa / float_esa - 1))) << " | "
        << (p == paper.end() ? "" : p->second) << " |\n";
  }
  auto esa_of = [&](const std::string& name) {
    for (const auto& r : rows)
      if (r.at("name") == name) return r.at("esa_score").get<double>();
    return -1.0;
  };
  const double mixed = esa_of("allocated mixed QAT"), integer = esa_of("allocated, integer engine");
  out << "\nThe integer engine's row " << (mixed >= 0 && integer == mixed ? "equals" : "DIFFERS FROM")
      << " the allocated mixed row (ESA " << fmt("%.6f", integer) << " against " << fmt("%.6f", mixed) << ")";
  if (!csim.is_null()) {
    const double csim_esa = esa_of("allocated, csim (HLS C++)");
    out << "; the csim row " << (csim_esa == mixed ? "equals" : "DIFFERS FROM") << " it too: csim ran the HLS C++ on "
        << csim.at("images").get<int>() << " images, " << csim.at("mismatches").get<int64_t>() << " of "
        << csim.at("codes").get<int64_t>() << " output codes differ from the integer engine, ESA " << fmt("%.6f", csim_esa);
    if (csim.contains("first_mismatches") && !csim.at("first_mismatches").empty())
      out << " (first: " << csim.at("first_mismatches").at(0).dump() << ")";
  }
  out << ".\n\n";
  if (!rtlsim.is_null()) {
    const nlohmann::json& rt = rtlsim;
    if (rt.contains("skipped")) {
      out << "rtlsim: skipped (" << rt.at("skipped").get<std::string>() << ").\n\n";
    } else {
      out << "rtlsim (the same design as Verilog, cycle by cycle, Verilator): " << rt.at("frames").get<int>()
          << " validation frames back to back, " << rt.at("mismatches").get<int64_t>() << " of "
          << rt.at("codes").get<int64_t>() << " output codes differ from the integer engine";
      if (rt.contains("metrics")) {
        const double sim = rt.at("metrics").at("esa_score"), ref = rt.at("reference_metrics").at("esa_score");
        out << "; its row " << (sim == ref ? "equals" : "DIFFERS FROM") << " the allocated model's on the same frames (ESA "
            << fmt("%.6f", sim) << " against " << fmt("%.6f", ref) << ")";
      }
      out << "; measured " << fmt("%.1f", rt.at("fps").get<double>()) << " FPS (" << rt.at("interval_cycles").get<int64_t>()
          << " clocks a frame) against the folding's " << fmt("%.1f", rt.at("estimated_fps").get<double>()) << " FPS ("
          << rt.at("estimated_cycles_per_frame").get<int64_t>() << " clocks, " << rt.at("estimated_bottleneck").get<std::string>()
          << "); first-frame latency " << rt.at("latency_cycles").get<int64_t>() << " clocks.";
      int64_t full = 0, n = 0;
      for (const auto& f : rt.at("fifos")) {
        ++n;
        full += f.at("max_occupancy").get<int64_t>() >= f.at("depth").get<int64_t>();
      }
      out << " " << full << " of " << n << " FIFOs reached their depth.\n\n";
    }
  }
  if (!agreement.is_null()) {
    // Every quantized value of the allocated model on every validation image: the
    // mixed rows are the exact evaluation, so this is what makes the rows equal.
    out << "Value by value on " << agreement.at("images").get<int64_t>() << " validation images: "
        << describe_comparison(agreement.at("integer_vs_exact"), "the integer graph") << ". For comparison, "
        << describe_comparison(agreement.at("fake_quant_vs_exact"), "training's fake-quant forward")
        << " (why no evaluation uses it).\n\n";
  }
}

void figures(std::ostringstream& out, const std::string& dir) {
  out << "## Layer sensitivity (Figure 3 analogue)\n\n";
  const std::string sdir = join_path(dir, "sensitivity");
  std::vector<std::string> pngs;
  if (fs::is_directory(sdir))
    for (const auto& e : fs::directory_iterator(sdir))
      if (e.path().extension() == ".png") pngs.push_back(e.path().filename().string());
  std::sort(pngs.begin(), pngs.end());
  if (pngs.empty()) out << "(the sensitivity stage has not run yet)\n";
  for (const auto& f : pngs) out << "![" << f << "](sensitivity/" << f << ")\n";
  out << "\nPer-layer results: `sensitivity/results.csv`, `sensitivity/report.md`.\n\n";
  const std::vector<DivergedRun> diverged = read_diverged_runs(sdir);
  if (!diverged.empty()) {
    out << "Diverged after their retries (no row, so missing from the rankings; `sensitivity/diverged.jsonl`):\n\n";
    for (const auto& d : diverged) out << "- " << d.text() << "\n";
    out << "\n";
  }
}

double mean(const std::vector<double>& v) {
  double m = 0;
  for (double x : v) m += x / v.size();
  return m;
}

double sample_std(const std::vector<double>& v) {
  if (v.size() < 2) return 0.0;
  double m = 0, s = 0;
  for (double x : v) m += x / v.size();
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / (v.size() - 1));
}

void methods(std::ostringstream& out, const std::string& dir) {
  const std::string sdir = join_path(dir, "sensitivity");
  if (!file_exists(results_path(sdir))) return;
  const auto rows = read_sweep_results(sdir);
  const auto rankings = rank_methods(rows);
  out << "### Sensitivity methods\n\n"
         "qat: the paper's (probe, QAT fine-tuning, ESA); ptq: probe the int8 model, re-estimate batch norm, ESA "
         "(no training); hessian: HAWQ-V2's trace x quantization error (predicted loss increase). The five most "
         "sensitive layers of each, with the baseline's seed spread:\n\n"
      << "| method | layers | baseline spread | top 5 (layer: delta) |\n|---|---|---|---|\n";
  for (const auto& m : rankings) {
    out << "| " << m.method << " | " << m.layers.size() << " | "
        << (m.baselines.size() >= 2 ? fmt("%.4f", m.spread) : std::string("-")) << " | ";
    for (size_t k = 0; k < m.layers.size() && k < 5; ++k)
      out << (k ? ", " : "") << m.layers[k].row.layer << " (" << m.layers[k].row.role << "): "
          << fmt("%+.3g", m.layers[k].delta);
    out << " |\n";
  }
  const auto agree = method_agreements(rankings);
  out << "\nRank agreement (Spearman rho over the layers both measured):";
  if (agree.empty()) out << " none measured by two methods.";
  for (const auto& a : agree)
    out << " " << a.a << " vs " << a.b << " " << fmt("%.2f", a.rho) << " on " << a.layers << " layers;";
  out << "\n\n";
}

void allocation(std::ostringstream& out, const std::string& dir) {
  out << "## Allocation against the paper map\n\n";
  const std::string path = join_path(dir, "allocation.json"), eval_path = join_path(dir, "eval.json");
  if (!file_exists(path) || !file_exists(eval_path)) {
    out << "(the allocate and eval stages have not run yet)\n\n";
    return;
  }
  const nlohmann::json a = read_json_file(path), eval = read_json_file(eval_path);
  auto esa = [&](const char* key, const std::string& name) {
    for (const auto& r : eval.at(key))
      if (r.at("name") == name) return r.at("esa_score").get<double>();
    return -1.0;
  };
  const std::vector<double> paper{esa("rows", "paper mixed QAT"), esa("seed_rows", "paper mixed QAT, seed 2")},
      alloc{esa("rows", "allocated mixed QAT"), esa("seed_rows", "allocated mixed QAT, seed 2")},
      fpga{esa("seed_rows", "allocated (FPGA budget) mixed QAT"), esa("seed_rows", "allocated (FPGA budget) mixed QAT, seed 2")};
  const nlohmann::json f = a.value("fpga", nlohmann::json::object());
  const double paper_mean = mean(paper);
  out << "Sensitivities of method `" << a.at("method").get<std::string>() << "`"
      << (a.contains("method_reason") ? " (chosen: " + a.at("method_reason").get<std::string>() + ")" : std::string())
      << "; the same Float32 model, two seeds "
      << "each (the second seed changes the training order, not the split). Budgets: the paper map's weight memory, "
      << "and the LUT and BRAM18 of its units folded for the target frame rate"
      << (f.empty() ? "" : " (" + fmt("%.0f", f.at("budget_lut").get<double>()) + " LUT, " +
                               fmt("%.0f", f.at("budget_bram18").get<double>()) + " BRAM18)")
      << ".\n\n| map | weight kbits | predicted loss | ESA seed 1 | ESA seed 2 | mean |\n|---|---|---|---|---|---|\n"
      << "| paper | " << fmt("%.1f", a.at("paper_weight_kbits").get<double>()) << " | "
      << fmt("%.4g", a.at("paper_predicted_loss").get<double>()) << " | " << fmt("%.4f", paper[0]) << " | "
      << fmt("%.4f", paper[1]) << " | " << fmt("%.4f", paper_mean) << " |\n";
  struct Candidate {
    std::string name;
    const nlohmann::json* info;
    std::vector<double> esa;
  };
  std::vector<Candidate> maps{{"allocated, equal weight memory", &a, alloc}};
  if (!f.empty()) maps.push_back({"allocated, equal LUT and BRAM18", &f, fpga});
  for (const auto& m : maps)
    out << "| " << m.name << " | " << fmt("%.1f", m.info->at("weight_kbits").get<double>()) << " | "
        << fmt("%.4g", m.info->at("predicted_loss").get<double>()) << " +- "
        << fmt("%.2g", m.info->at("predicted_sigma").get<double>()) << " | " << fmt("%.4f", m.esa[0]) << " | "
        << fmt("%.4f", m.esa[1]) << " | " << fmt("%.4f", mean(m.esa)) << " |\n";
  out << "\n";
  for (const auto& m : maps) {
    const MapComparison cmp = compare_maps(paper, m.esa);
    out << "- " << m.name << ": ";
    if (m.info->at("kept_paper_map").get<bool>()) {
      out << "**tied by construction**: the best allocation's predicted gain over the paper map ("
          << fmt("%.4g", a.at("paper_predicted_loss").get<double>() - m.info->at("best_predicted_loss").get<double>())
          << ") is inside its uncertainty (" << fmt("%.4g", m.info->at("difference_sigma").get<double>())
          << "), so the allocator kept the paper map; the rows differ only by training noise.\n";
    } else {
      out << "**the allocation " << cmp.verdict << "**: mean ESA " << fmt("%.4f", cmp.allocated_mean) << " against "
          << fmt("%.4f", cmp.paper_mean) << ", a difference of " << fmt("%+.4f", cmp.difference) << " ("
          << fmt("%+.1f%%", 100 * cmp.difference / cmp.paper_mean) << " of the paper's ESA; positive = better) against "
          << "a seed spread of " << fmt("%.4f", cmp.sigma) << " (sigma of the difference of the means); "
          << (cmp.verdict == "tied" ? "the difference is inside the spread" : "the difference exceeds the spread")
          << ". Two seeds each make this weak evidence either way.\n";
    }
  }
  out << "\n";
  out << "Quantizer health on the validation split (`spacequant inspect`):\n\n";
  const nlohmann::json diagnostics = eval.value("diagnostics", nlohmann::json::object());  // items() needs it alive
  for (const auto& item : diagnostics.items()) {
    const auto& d = item.value();
    const auto& w = d.at("warnings");
    int dead = 0, clipping = 0;
    for (const auto& q : d.at("quantizers")) {
      dead += q.at("dead").get<bool>();
      clipping += q.at("heavy_clipping").get<bool>();
    }
    out << "- `" << item.key() << "`: " << d.at("quantizers").size() << " quantizers, " << dead << " dead, " << clipping
        << " clipping heavily; " << d.at("distinct_outputs").get<int>() << " distinct backbone outputs on "
        << d.at("images").get<int>() << " images"
        << (d.at("constant_output").get<bool>() ? " -- **COLLAPSED: the output is constant**" : "")
        << (w.empty() ? "" : "; first warning: " + w.at(0).get<std::string>()) << "\n";
  }
  out << "\n";
}

void bit_map(std::ostringstream& out, const std::string& dir, const nlohmann::json& config) {
  out << "## Bit-width map\n\n";
  const std::string path = join_path(dir, "allocated.json");
  if (!file_exists(path)) {
    out << "(the allocate stage has not run yet)\n\n";
    return;
  }
  const StudyConfig c = study_config_from_json(config, join_path(dir, "study.json"));
  const LayerTable table = LayerTable::build(c.model);
  const BitWidthConfig paper = BitWidthConfig::preset("paper", table), allocated = BitWidthConfig::load(path, table);
  out << "Weight bits per layer: the paper's config and the one allocated from this sweep within the same weight "
         "memory (layers the sweep did not measure keep the paper's bits).\n\n"
      << "| idx | layer | role | params | paper | allocated |\n|---|---|---|---|---|---|\n";
  for (const auto& l : table.layers()) {
    const int a = allocated.layer(l.index).weight_bits, pb = paper.layer(l.index).weight_bits;
    out << "| " << l.index << " | " << l.name << " | " << layer_role_name(l.role) << " | " << l.params << " | " << pb
        << " | " << (a == pb ? std::to_string(a) : "**" + std::to_string(a) + "**") << " |\n";
  }
  out << "\n";
}

void folding(std::ostringstream& out, const std::string& dir) {
  out << "## Folding and resources (allocated model)\n\n";
  const std::string path = join_path(dir, "export/export.json");
  const nlohmann::json e = file_exists(path) ? read_json_file(path) : nlohmann::json::object();
  if (!file_exists(path)) {
    out << "(the export stage has not run yet)\n\n";
    return;
  }
  if (!e.contains("folding")) {  // an export written before export.json had the folding's numbers
    out << "(this export's export.json has no folding summary; the totals are in `export/hls/folding.md`)\n\n";
    return;
  }
  // The totals (export.json's folding summary); the per-unit table stays in folding.md.
  std::istringstream totals(e.at("folding").at("text").get<std::string>());
  for (std::string line; std::getline(totals, line);) out << "- " << line << "\n";
  if (e.contains("fifos"))
    out << "- FIFOs: " << e["fifos"]["count"].get<int64_t>() << ", " << e["fifos"]["bits"].get<int64_t>()
        << " bits in all; simulated frame interval " << e["fifos"]["frame_interval"].get<int64_t>() << " cycles\n";
  out << "\nPer unit: `export/hls/folding.md`; folding by unit: `export/hls/folding.json`; HLS C++: "
         "`export/hls/top.cpp`.\n\n";
}

}  // namespace

MapComparison compare_maps(const std::vector<double>& paper, const std::vector<double>& allocated) {
  MapComparison m;
  m.paper_mean = mean(paper);
  m.allocated_mean = mean(allocated);
  m.difference = m.paper_mean - m.allocated_mean;
  const double sp = sample_std(paper), sa = sample_std(allocated);
  m.sigma = std::sqrt(sp * sp / paper.size() + sa * sa / allocated.size());
  m.verdict = std::abs(m.difference) <= m.sigma ? "tied" : m.difference > 0 ? "won" : "lost";
  return m;
}

// The compare stage: per budget the allocation's verdict against every other map, from
// the paired CIs, then the Pareto figure and table.
void comparison(std::ostringstream& out, const std::string& dir, const nlohmann::json& config) {
  out << "## Does the allocation beat maps of equal cost?\n\n";
  if (!config.contains("compare") || config["compare"]["budgets"].empty()) {
    out << "(no compare stage in this study)\n\n";
    return;
  }
  if (!file_exists(join_path(dir, "compare/pareto.md"))) {
    out << "(the compare stage has not run yet)\n\n";
    return;
  }
  const auto& k = config["compare"];
  out << "Every map trained by QAT (" << k["epochs"] << " epochs) from the Float32 model with " << k["seeds"]
      << " paired seeds, each run selected on the validation split and scored on a split no selection saw; the "
         "verdicts come from the paired 95% CI over seeds and images (equivalent: the 90% CI inside the margin). ESA: "
         "lower is better.\n\n";
  for (const auto& b : k["budgets"]) {
    const std::string tag = compare_budget_tag(b.get<double>());
    const std::string path = join_path(dir, "compare/" + tag + "/comparison.json");
    if (!file_exists(path)) continue;
    const nlohmann::json j = read_json_file(path);
    double kbits = 0, esa = 0;
    std::string diverged;
    nlohmann::json ci = nlohmann::json::array({0, 0});
    for (const auto& m : j.at("maps"))
      if (m.at("name") == "allocated") {
        kbits = m.at("weight_kbits");
        esa = m.value("esa_mean", 0.0);
        diverged = m.value("diverged", std::string());
        if (m.contains("esa_ci95")) ci = m["esa_ci95"];
      }
    out << "- **" << fmt("%.3g", b.get<double>()) << " of the paper map's weight memory** (" << fmt("%.1f", kbits)
        << " kbits; report split " << j.at("report_split").value("split", std::string("?")) << "): the allocation's ESA ";
    if (diverged.empty())
      out << fmt("%.4f", esa) << " [" << fmt("%.4f", ci.at(0).get<double>()) << ", " << fmt("%.4f", ci.at(1).get<double>())
          << "]";
    else
      out << "**diverged** (" << diverged << ")";
    for (const auto& pr : j.at("pairs"))
      if (pr.at("a") == "allocated")
        out << "; against " << pr.at("b").get<std::string>() << " **" << pr.at("verdict").get<std::string>() << "** ("
            << pr.at("reason").get<std::string>() << ")";
    for (const auto& m : j.at("maps"))
      if (m.contains("diverged") && m.at("name") != "allocated")
        out << "; " << m.at("diverged").get<std::string>() << " (its verdicts: diverged)";
    out << ". Details: `compare/" << tag << "/report.md`.\n";
  }
  out << "\n![ESA against weight memory](compare/pareto_kbits.png)\n\n"
      << read_text_file(join_path(dir, "compare/pareto.md")) << "\n";
}

// The codesign stage's frontier: its answer, table and figure (codesign/frontier.md).
void codesign(std::ostringstream& out, const std::string& dir, const nlohmann::json& config) {
  if (!config.contains("codesign") || config["codesign"]["rates"].empty()) return;
  out << "## How fast at the paper map's accuracy? (codesign)\n\n";
  const std::string path = join_path(dir, "codesign/frontier.json");
  if (!file_exists(path)) {
    out << "(the codesign stage has not run yet)\n\n";
    return;
  }
  std::string md = frontier_markdown(read_json_file(path));
  md = md.substr(md.find('\n') + 1);  // its own title
  out << md << "\n![ESA against frame rate](codesign/frontier.png)\n\nDetails: `codesign/frontier.md`.\n\n";
}

std::string study_report(const std::string& dir, const nlohmann::json& state) {
  std::ostringstream out;
  const nlohmann::json& config = state.at("config");
  out << "# spacequant study\n\nData `" << config.at("data").get<std::string>() << "`, scale `"
      << config.at("scale").get<std::string>() << "`: " << config.at("model").at("image_h") << "x"
      << config.at("model").at("image_w") << " input, width " << config.at("model").at("width_mult") << ", Float32 "
      << config.at("float_epochs") << " epochs, QAT " << config.at("qat_epochs") << " epochs, sweep "
      << config.at("sweep_epochs") << " epoch(s) per layer on layers "
      << (config.at("sweep_layers").get<std::string>().empty() ? "0-51" : config.at("sweep_layers").get<std::string>())
      << ". Machine: " << machine() << ".\n\n";
  table_one(out, dir);
  figures(out, dir);
  methods(out, dir);
  allocation(out, dir);
  bit_map(out, dir, config);
  folding(out, dir);
  comparison(out, dir, config);
  codesign(out, dir, config);
  out << "## Stage times\n\n| stage | seconds |\n|---|---|\n";
  double total = 0;
  for (const auto& s : study_stages()) {
    if (!state.at("stages").contains(s)) continue;
    const double sec = state["stages"][s]["seconds"];
    total += sec;
    out << "| " << s << " | " << fmt("%.0f", sec) << " |\n";
  }
  out << "| all | " << fmt("%.0f", total) << " |\n";
  return out.str();
}

}  // namespace sq
