#include "codesign/codesign.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "codesign/measure.h"
#include "export/dataflow/cost_model.h"
#include "export/exporter.h"
#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "sensitivity/allocate.h"
#include "sensitivity/controls.h"
#include "sensitivity/fpga_budget.h"
#include "sensitivity/method_choice.h"
#include "sensitivity/results.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace {

constexpr const char* kFormat = "spacequant.codesign/1";

std::string rate_text(double fps) {
  char b[32];
  std::snprintf(b, sizeof b, "%g", fps);
  return b;
}

// What must agree between a codesign and its --resume (the training's own record is
// compare-maps', checked there).
nlohmann::json recorded_config(const CodesignConfig& c) {
  return {{"format", kFormat},
          {"sensitivity", c.sensitivity},
          {"method", c.method},
          {"rates", c.rates},
          {"board", c.board},
          {"clock_mhz", c.clock_mhz},
          {"allocation_budget", c.allocation_budget},
          {"max_utilization", c.max_utilization},
          {"deploy_size", {c.deploy_h, c.deploy_w}},
          {"weight_candidates", c.weight_candidates},
          {"act_candidates", c.act_candidates},
          {"shared_act_bits", c.shared_act_bits},
          {"uniform_control", c.uniform_control},
          {"random_controls", c.random_controls},
          {"control_seed", c.control_seed},
          {"reference", c.reference},
          {"reference_fps", c.reference_fps}};
}

void check_config(const CodesignConfig& c) {
  SQ_CHECK(!c.out.empty(), "codesign: --out is required");
  SQ_CHECK(!c.rates.empty(), "codesign: --rates is empty; give frame rates, e.g. 250,500,1000");
  for (size_t i = 0; i < c.rates.size(); ++i) {  // sorted
    SQ_CHECK(c.rates[i] > 0 && std::isfinite(c.rates[i]), "codesign: --rates: " << c.rates[i] << " is not a frame rate above 0");
    SQ_CHECK(i == 0 || c.rates[i] != c.rates[i - 1], "codesign: --rates names " << c.rates[i] << " twice");
  }
  board_by_name(c.board);  // names the boards it knows
  SQ_CHECK(c.clock_mhz > 0, "codesign: --clock-mhz " << c.clock_mhz << " is not above 0");
  SQ_CHECK(c.allocation_budget > 0 && c.allocation_budget <= 1,
           "codesign: --allocation-budget " << c.allocation_budget << " is not a share of the board; allowed: (0, 1]");
  SQ_CHECK(c.max_utilization > 0 && c.max_utilization <= 1,
           "codesign: --max-utilization " << c.max_utilization << " is not a share of the board; allowed: (0, 1]");
  SQ_CHECK(c.random_controls >= 0 && c.random_controls <= 20, "codesign: --random " << c.random_controls << " is outside 0..20");
  SQ_CHECK((c.deploy_h > 0) == (c.deploy_w > 0), "codesign: --deploy-size " << c.deploy_h << "x" << c.deploy_w << " names one side");
  SQ_CHECK(c.measure_frames >= 0 && c.measure_frames <= 1000, "codesign: --measure-frames " << c.measure_frames << " is outside 0..1000");
  SQ_CHECK(c.synth_timeout_s >= 0, "codesign: --synth-timeout " << c.synth_timeout_s << " is negative");
  SQ_CHECK(c.reference_fps > 0, "codesign: --reference-fps " << c.reference_fps << " is not above 0");
  if (c.method != "auto") parse_sweep_method(c.method);  // names the methods there are
  SQ_CHECK(!c.sensitivity.empty(), "codesign: --sensitivity (the sweep the allocation reads) is required");
  SQ_CHECK(file_exists(results_path(c.sensitivity)), "codesign: --sensitivity: '" << results_path(c.sensitivity) << "' does not exist");
}

struct Design {
  double rate = 0;
  std::string role;      // reference, alloc, uniform, random
  std::string name;      // its map file's stem
  std::string trained;   // the compare-maps map it was trained as (identical maps train once)
  BitWidthConfig bits;
  std::vector<double> layer_cost;  // LUT, BRAM18 of the layers' units at its rate
};

// The layers' units at `rate` priced for every bit width the maps may take.
BudgetCosts costs_at(const CodesignConfig& c, const LayerTable& table, const BitWidthConfig& reference, double rate) {
  std::vector<int> acts = c.act_candidates;
  acts.push_back(c.shared_act_bits);
  return fpga_costs(table, c.weight_candidates, acts, {rate, c.clock_mhz, board_by_name(c.board)}, {reference});
}

// The pair of `name` and the reference in the comparison, as `name` - reference.
nlohmann::json verdict_against(const nlohmann::json& comparison, const std::string& name, const std::string& ref) {
  for (const auto& p : comparison.at("pairs")) {
    const bool forward = p.at("a") == name && p.at("b") == ref, backward = p.at("a") == ref && p.at("b") == name;
    if (!forward && !backward) continue;
    nlohmann::json v = {{"verdict", p.at("verdict")}};
    if (p.contains("reason")) v["reason"] = p.at("reason");
    if (p.contains("difference")) {
      const double s = forward ? 1 : -1;
      v["difference"] = s * p.at("difference").get<double>();
      for (const char* k : {"ci95", "ci90"}) {
        const double lo = s * p.at(k).at(0).get<double>(), hi = s * p.at(k).at(1).get<double>();
        v[k] = {std::min(lo, hi), std::max(lo, hi)};
      }
      if (backward) {
        const std::string w = p.at("verdict");
        v["verdict"] = w == "better" ? "worse" : w == "worse" ? "better" : w;
      }
    }
    return v;
  }
  return {{"verdict", "not compared"}};
}

bool no_worse(const nlohmann::json& row) {
  if (!row.contains("against_reference")) return false;
  const std::string v = row.at("against_reference").at("verdict");
  return v == "equivalent" || v == "better";
}

// The one-line answer: the highest rate whose allocated design fits and is no worse
// than the reference, and what the next rate costs.
nlohmann::json answer_of(const nlohmann::json& rows, const std::vector<double>& rates) {
  std::map<double, const nlohmann::json*> alloc;
  for (const auto& r : rows)
    if (r.at("role") == "alloc") alloc[r.at("fps").get<double>()] = &r;
  double best = 0;
  for (double rate : rates) {
    auto it = alloc.find(rate);
    if (it == alloc.end()) continue;
    const nlohmann::json& r = *it->second;
    if (r.at("design").at("fits").get<bool>() && no_worse(r)) best = std::max(best, rate);
  }
  nlohmann::json a = {{"highest_fps", best}};
  std::ostringstream line;
  if (best > 0) {
    line << "The fastest design at the reference's accuracy: " << rate_text(best) << " FPS ("
         << alloc.at(best)->at("against_reference").at("verdict").get<std::string>() << ", "
         << alloc.at(best)->at("map").get<std::string>() << ").";
  } else {
    line << "No rate's allocated design fits and is equivalent to or better than the reference.";
  }
  auto next = std::upper_bound(rates.begin(), rates.end(), best);
  if (next != rates.end()) {
    a["next_fps"] = *next;
    auto it = alloc.find(*next);
    if (it == alloc.end()) {
      line << " At " << rate_text(*next) << " FPS no map fits the allocation's budget.";
    } else {
      const nlohmann::json& r = *it->second;
      const nlohmann::json& v = r.at("against_reference");
      line << " At " << rate_text(*next) << " FPS: ";
      if (!r.at("design").at("fits").get<bool>())
        line << "the design does not fit (" << r.at("design").at("binding").get<std::string>() << " at "
             << std::lround(100 * r.at("design").at("utilization").get<double>()) << "%)";
      else
        line << v.at("verdict").get<std::string>();
      if (v.contains("difference")) {
        char b[96];
        std::snprintf(b, sizeof b, ", ESA %+.4f [%+.4f, %+.4f] against the reference", v.at("difference").get<double>(),
                      v.at("ci95").at(0).get<double>(), v.at("ci95").at(1).get<double>());
        line << b;
        a["next_esa_cost"] = v.at("difference");
      }
      line << ".";
    }
  }
  a["line"] = line.str();
  return a;
}

}  // namespace

nlohmann::json run_codesign(const CodesignConfig& config) {
  CodesignConfig c = config;
  std::sort(c.rates.begin(), c.rates.end());
  check_config(c);
  // Everything an input can be wrong about is checked before anything is written.
  const ModelConfig trained_model = with_init_model(c.compare).train.model;
  const LayerTable table = LayerTable::build(trained_model);
  // The hardware is priced at the deployment's input size (the weights are the same).
  const LayerTable deploy_table = LayerTable::build(at_input_size(trained_model, c.deploy_h, c.deploy_w, "codesign --deploy-size"));
  const BitWidthConfig reference = BitWidthConfig::load(c.reference, table);
  SQ_CHECK(!reference.is_float(), "codesign: --reference '" << c.reference << "' is Float32");
  const std::string record = join_path(c.out, "codesign.json");
  if (c.resume) {
    SQ_CHECK(file_exists(record), "codesign --resume: '" << record << "' does not exist (start without --resume)");
    const nlohmann::json before = read_json_file(record);
    SQ_CHECK(before == recorded_config(c), "codesign --resume: '" << record << "' was written with other settings:\n"
                                                                  << before.dump(1) << "\nnow:\n" << recorded_config(c).dump(1));
  } else {
    SQ_CHECK(c.force || !file_exists(record), "codesign: '" << c.out << "' holds a codesign; pass --resume or --force");
    if (c.force)  // codesign's own outputs only
      for (const char* f : {"maps", "compare", "chosen", "frontier.json", "frontier.md", "frontier.png", "codesign.json"})
        std::filesystem::remove_all(join_path(c.out, f));
    std::filesystem::create_directories(c.out);
    write_json_atomic(record, recorded_config(c));
  }
  const auto rows = read_sweep_results(c.sensitivity);
  SQ_CHECK(!rows.empty(), "codesign: --sensitivity '" << results_path(c.sensitivity) << "' holds no sweep rows");
  // --method auto: the method the sweep's own measurements rank best.
  const MethodChoice choice = c.method == "auto" ? choose_allocation_method(rows, table)
                                                 : MethodChoice{c.method, c.method + ": as asked (--method)"};
  const SweepMethod method = parse_sweep_method(choice.method);
  std::printf("codesign: sensitivities of %s\n", choice.reason.c_str());
  const std::vector<LayerCost> costs = layer_costs(rows, table, method);
  const auto missing = unmeasured_layers(costs);
  SQ_CHECK(missing.empty(), "codesign: the sweep '" << results_path(c.sensitivity) << "' has no " << sweep_method_name(method)
                                                    << " weight probe for " << missing.size()
                                                    << " layer(s) (the first: " << missing.front() << ")");
  const Board board = board_by_name(c.board);

  // The maps: per rate the allocation and its controls, written once (deterministic:
  // a resume writes the same files).
  AllocationRequest req;
  req.weight_candidates = c.weight_candidates;
  req.act_candidates = c.act_candidates;
  req.shared_act_bits = c.shared_act_bits;
  std::vector<Design> designs;
  nlohmann::json unallocated = nlohmann::json::array();
  {
    Design ref;
    ref.rate = c.reference_fps;
    ref.role = "reference";
    ref.name = "reference";
    ref.bits = reference;
    ref.layer_cost = map_fpga_cost(costs_at(c, deploy_table, reference, c.reference_fps), reference);
    designs.push_back(ref);
  }
  std::filesystem::create_directories(join_path(c.out, "maps"));
  for (double rate : c.rates) {
    const BudgetCosts bc = costs_at(c, deploy_table, reference, rate);
    const std::vector<double> budgets = {c.allocation_budget * board.capacity.lut, c.allocation_budget * board.capacity.bram18};
    const std::string prefix = "r" + rate_text(rate) + "_";
    std::vector<std::pair<std::string, Allocation>> maps;
    try {
      maps.push_back({"alloc", allocate_with_costs(costs, table, bc, budgets, req)});
    } catch (const Error& e) {
      // This rate is reported, not fatal: the other rates go on.
      unallocated.push_back({{"fps", rate}, {"reason", e.what()}});
      std::printf("codesign: %s FPS: %s\n", rate_text(rate).c_str(), e.what());
      continue;
    }
    ControlRequest which;
    which.random = c.random_controls;
    which.seed = c.control_seed;
    if (c.uniform_control) {
      const std::vector<ControlMap> uniform = uniform_controls(costs, table, bc, budgets, req);
      if (!uniform.empty()) maps.push_back({"uniform", uniform.back().allocation});  // the most bits that fit
    }
    try {
      int k = 0;
      for (const ControlMap& m : random_controls(costs, table, bc, budgets, req, c.random_controls, c.control_seed))
        maps.push_back({"random" + std::to_string(++k), m.allocation});
    } catch (const Error& e) {
      std::printf("codesign: %s FPS: no random controls (%s)\n", rate_text(rate).c_str(), e.what());
    }
    for (const auto& [role, a] : maps) {
      Design d;
      d.rate = rate;
      d.role = role.rfind("random", 0) == 0 ? "random" : role;
      d.name = prefix + role;
      d.bits = a.config;
      d.layer_cost = map_fpga_cost(bc, a.config);
      write_json_atomic(join_path(c.out, "maps/" + d.name + ".json"), a.config.to_json());
      designs.push_back(d);
    }
  }
  SQ_CHECK(designs.size() > 1, "codesign: no rate has a map that fits " << c.allocation_budget << " of the " << c.board
                                                                         << "'s LUT and BRAM18: " << unallocated.dump());

  // Identical maps train once, under the first design's name.
  std::map<std::string, std::string> trained_as;
  CompareMapsConfig cm = c.compare;
  cm.out = join_path(c.out, "compare");
  cm.maps.clear();
  for (Design& d : designs) {
    const std::string key = d.bits.to_json().dump();
    auto [it, fresh] = trained_as.emplace(key, d.name);
    d.trained = it->second;
    if (fresh)
      cm.maps.push_back({d.name, d.role == "reference" ? c.reference : join_path(c.out, "maps/" + d.name + ".json")});
  }
  SQ_CHECK(cm.maps.size() >= 2, "codesign: every rate's maps equal the reference; nothing to compare");
  cm.target_fps = c.reference_fps;
  cm.clock_mhz = c.clock_mhz;
  cm.board = c.board;
  cm.resume = c.resume && file_exists(join_path(cm.out, "config.json"));
  cm.force = !cm.resume;
  const nlohmann::json comparison = run_compare_maps(cm);

  // Each design folded at its rate, from its first seed's checkpoint.
  std::map<std::string, const nlohmann::json*> scored;
  for (const auto& m : comparison.at("maps")) scored[m.at("name").get<std::string>()] = &m;
  nlohmann::json rows_json = nlohmann::json::array();
  for (const Design& d : designs) {
    nlohmann::json row = {{"fps", d.rate},
                          {"role", d.role},
                          {"map", d.name},
                          {"trained_as", d.trained},
                          {"config", d.role == "reference" ? c.reference : "maps/" + d.name + ".json"},
                          {"weight_kbits", weight_kbits(d.bits, table)},
                          {"layer_cost", {{"lut", d.layer_cost.at(0)}, {"bram18", d.layer_cost.at(1)}}}};
    const std::string ckpt = join_path(cm.out, "runs/" + d.trained + "/seed1/best.pt");
    if (file_exists(ckpt)) {
      try {
        const FoldingPlan p = fold_checkpoint(ckpt, d.rate, c.clock_mhz, c.board, c.max_utilization, c.deploy_h, c.deploy_w);
        row["design"] = folding_summary_json(p);  // export.json's form of a folding
        row["design"]["from"] = ckpt;
      } catch (const Error& e) {
        // One design that cannot be folded is reported, the frontier goes on.
        row["design"] = {{"fits", false}, {"binding", std::string("not folded: ") + e.what()}, {"utilization", 0.0}};
        std::printf("codesign: %s: %s\n", d.name.c_str(), e.what());
      }
    } else {
      row["design"] = {{"fits", false}, {"binding", "not folded: no trained checkpoint"}, {"utilization", 0.0}};
    }
    const nlohmann::json& m = *scored.at(d.trained);
    if (m.contains("esa_mean")) {
      row["esa_mean"] = m.at("esa_mean");
      row["esa_ci95"] = m.at("esa_ci95");
    }
    if (m.contains("diverged")) row["diverged"] = m.at("diverged");
    if (d.role != "reference") row["against_reference"] = verdict_against(comparison, d.trained, designs.front().trained);
    rows_json.push_back(row);
  }
  nlohmann::json frontier = {{"format", kFormat},
                             {"config", recorded_config(c)},
                             {"seeds", cm.seeds},
                             {"margin", cm.margin},
                             {"report_split", comparison.at("report_split")},
                             {"allocation_method", {{"method", choice.method}, {"reason", choice.reason}}},
                             {"designs", rows_json},
                             {"unallocated", unallocated}};
  frontier["answer"] = answer_of(rows_json, c.rates);
  const auto write_frontier = [&] {
    write_json_atomic(join_path(c.out, "frontier.json"), frontier);
    write_file_atomic(join_path(c.out, "frontier.md"), frontier_markdown(frontier));
    write_frontier_figure(frontier, join_path(c.out, "frontier.png"));
  };
  write_frontier();  // before the measurement, which can take long

  // The chosen design: the answer's; without one the reference's.
  if (c.measure_frames > 0 || c.measure_synthesis) {
    const double best = frontier["answer"]["highest_fps"].get<double>();
    const nlohmann::json* chosen = nullptr;
    for (const auto& r : rows_json)
      if (best > 0 ? r.at("role") == "alloc" && r.at("fps").get<double>() == best : r.at("role") == "reference") chosen = &r;
    DesignMeasurementOptions m;
    m.dir = join_path(c.out, "chosen");
    m.checkpoint = join_path(cm.out, "runs/" + chosen->at("trained_as").get<std::string>() + "/seed1/best.pt");
    m.data = c.compare.train.data;
    m.fps = chosen->at("fps").get<double>();
    m.clock_mhz = c.clock_mhz;
    m.board = c.board;
    m.max_utilization = c.max_utilization;
    m.input_h = c.deploy_h;
    m.input_w = c.deploy_w;
    m.frames = c.measure_frames;
    m.synthesize = c.measure_synthesis;
    m.synth_timeout_s = c.synth_timeout_s;
    m.synth_units = c.synth_units;
    m.jobs = c.jobs;
    nlohmann::json measured = {{"map", chosen->at("map")},
                               {"fps", m.fps},
                               {"why", best > 0 ? "the answer's design" : "no allocated design is at the reference's accuracy: the reference's"}};
    if (file_exists(m.checkpoint)) {
      measured.update(measure_design(m));
    } else {
      measured["export_error"] = "no trained checkpoint '" + m.checkpoint + "'";
    }
    frontier["chosen"] = measured;
    write_frontier();
  }
  std::printf("%s\nwrote %s/frontier.md, frontier.json, frontier.png\n", frontier["answer"]["line"].get<std::string>().c_str(),
              c.out.c_str());
  return frontier;
}

}  // namespace sq
