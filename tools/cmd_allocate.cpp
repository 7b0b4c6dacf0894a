#include <cstdio>

#include "cli_common.h"
#include "commands.h"
#include "export/hls/layer_cost.h"
#include "sensitivity/allocate.h"
#include "util/fs.h"

namespace sq::cli {

int allocate(int argc, char** argv) {
  cxxopts::Options o("spacequant allocate", "Bit-width config from a sensitivity sweep.");
  o.add_options()
    ("sensitivity", "sweep directory or results.jsonl", cxxopts::value<std::string>())
    ("out", "bit-width config JSON to write", cxxopts::value<std::string>())
    ("policy", "paper or budget", cxxopts::value<std::string>()->default_value("paper"))
    ("weight-kbits", "budget: total weight memory in kbits", cxxopts::value<double>())
    ("budget-of", "budget: the weight memory of this bit-width config (e.g. paper)", cxxopts::value<std::string>())
    ("lut-budget", "budget: LUTs of the 52 conv units folded for --target-fps (FPGA cost model)", cxxopts::value<double>())
    ("target-fps", "--lut-budget: frame rate of the folding", cxxopts::value<double>()->default_value("250"))
    ("clock-mhz", "--lut-budget: accelerator clock", cxxopts::value<double>()->default_value("187.5"))
    ("board", "--lut-budget: board of the cost model (zcu104, ultra96)", cxxopts::value<std::string>()->default_value("zcu104"))
    ("candidates", "budget: weight bit widths to choose from", cxxopts::value<std::string>()->default_value("3,4,6,8"))
    ("act-bits", "budget: activation and shared quantizer bits", cxxopts::value<int>()->default_value("4"))
    ("width-mult", "model width of the sweep", cxxopts::value<double>()->default_value("1.0"))
    ("allow-partial", "layers the sweep did not measure get the largest candidate (budget) or 3 bits (paper)")
    ("force", "overwrite --out");
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "sensitivity");
  require(r, "out");
  const std::string out = r["out"].as<std::string>();
  SQ_CHECK(r.count("force") || !file_exists(out), "'" << out << "' exists; pass --force to overwrite");
  const std::string policy = r["policy"].as<std::string>();
  SQ_CHECK(policy == "paper" || policy == "budget", "--policy '" << policy << "': allowed: paper, budget");
  ModelConfig mc;
  mc.width_mult = r["width-mult"].as<double>();
  const LayerTable table = LayerTable::build(mc);
  const std::string src = r["sensitivity"].as<std::string>();
  SQ_CHECK(file_exists(results_path(src)), "--sensitivity: '" << results_path(src) << "' does not exist");
  const auto costs = layer_costs(read_sweep_results(src), table);
  const auto missing = unmeasured_layers(costs);
  std::vector<int> fixed;
  if (!missing.empty()) {
    std::string list;
    for (int i : missing) list += (list.empty() ? "" : ",") + std::to_string(i);
    SQ_CHECK(r.count("allow-partial"), "the sweep has no weight probe for layers " << list
                                           << "; run them (sensitivity run --layers ...) or pass --allow-partial");
  }
  Allocation a;
  double budget = 0;
  std::string budget_unit = "kbits";
  if (policy == "paper") {
    a = allocate_paper(costs, table);
  } else {
    SQ_CHECK(r.count("weight-kbits") + r.count("budget-of") + r.count("lut-budget") == 1,
             "--policy budget needs one of --weight-kbits K, --budget-of CFG or --lut-budget L");
    std::vector<int> candidates;
    for (double b : parse_number_list("candidates", r["candidates"].as<std::string>()))
      candidates.push_back(static_cast<int>(b));
    if (!missing.empty()) {
      fixed.assign(costs.size(), 0);
      for (int i : missing) fixed[i] = *std::max_element(candidates.begin(), candidates.end());
    }
    const int act_bits = r["act-bits"].as<int>();
    if (r.count("lut-budget")) {
      budget = r["lut-budget"].as<double>();
      const BudgetCosts luts = lut_costs(table, candidates, act_bits, r["target-fps"].as<double>(),
                                         r["clock-mhz"].as<double>(), board_by_name(r["board"].as<std::string>()));
      a = allocate_with_costs(costs, table, luts, budget, candidates, act_bits, fixed);
      budget_unit = "LUTs";
    } else {
      budget = r.count("weight-kbits") ? r["weight-kbits"].as<double>()
                                       : weight_kbits(BitWidthConfig::load(r["budget-of"].as<std::string>(), table), table);
      a = allocate_budget(costs, table, budget, candidates, act_bits, fixed);
    }
  }
  std::printf("%-4s %-22s %-9s %8s %5s %10s\n", "idx", "layer", "role", "params", "bits", "pred.loss");
  for (const auto& l : table.layers())
    std::printf("%-4d %-22s %-9s %8lld %5d %10.4f\n", l.index, l.name.c_str(), layer_role_name(l.role),
                static_cast<long long>(l.params), a.weight_bits[l.index], predicted_loss(costs[l.index], a.weight_bits[l.index]));
  std::printf("policy %s: weight memory %.1f kbits", policy.c_str(), a.weight_kbits);
  if (policy == "budget") std::printf("; budget %.1f %s, used %.1f", budget, budget_unit.c_str(), a.budget_used);
  std::printf(", predicted ESA loss %.4f\n", a.predicted_loss);
  write_json_atomic(out, a.config.to_json());
  std::printf("wrote %s\n", out.c_str());
  return 0;
}

}  // namespace sq::cli
