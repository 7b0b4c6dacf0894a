#include "study/report.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <thread>

#include "export/engine_agreement.h"
#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "study/study.h"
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
  return model + ", " + std::to_string(std::thread::hardware_concurrency()) + " threads";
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
  out << "## Table I analogue (validation split)\n\n";
  if (rows.empty()) {
    out << "(the eval stage has not run yet)\n\n";
    return;
  }
  const double float_esa = rows[0].at("esa_score");
  const std::map<std::string, std::string> paper{{"Int8 QAT", "+3.7%"}, {"paper mixed QAT", "+39%"}};
  out << "| model | ESA score | e_q (deg) | e_t (m) | ESA vs Float32 | the paper |\n|---|---|---|---|---|---|\n";
  for (const auto& r : rows) {
    const std::string name = r.at("name");
    const double esa = r.at("esa_score");
    const auto p = paper.find(name);
    out << "| " << name << " | " << fmt("%.4f", esa) << " | " << fmt("%.2f", r.at("e_q_deg").get<double>()) << " | "
        << fmt("%.3f", r.at("e_t_m").get<double>()) << " | "
        << (name == "Float32" ? std::string("-") : fmt("%+.1f%%", 100 * (esa / float_esa - 1))) << " | "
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
  const std::string path = join_path(dir, "export/hls/folding.md");
  if (!file_exists(path)) {
    out << "(the export stage has not run yet)\n\n";
    return;
  }
  // The totals; the per-unit table stays in the file.
  std::istringstream md(read_text_file(path));
  for (std::string line; std::getline(md, line);)
    if (line.rfind("target", 0) == 0 || line.rfind("estimated on", 0) == 0 || line.rfind("FIFOs", 0) == 0)
      out << "- " << line << "\n";
  out << "\nPer unit: `export/hls/folding.md`; folding by unit: `export/hls/folding.json`; HLS C++: "
         "`export/hls/top.cpp`.\n\n";
}

}  // namespace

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
  bit_map(out, dir, config);
  folding(out, dir);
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
