#include <algorithm>
#include <cstdio>
#include <memory>
#include <set>

#include "cli_common.h"
#include "commands.h"
#include "export/dataflow/cost_model.h"
#include "quant/fpga_spacepose_format.h"
#include "sensitivity/allocate.h"
#include "sensitivity/controls.h"
#include "sensitivity/fpga_budget.h"
#include "util/fs.h"

namespace sq::cli {

int allocate(int argc, char** argv) {
  cxxopts::Options o("spacequant allocate", "Bit-width config from a sensitivity sweep.");
  o.add_options()
    ("sensitivity", "sweep directory, results.jsonl or results.csv", cxxopts::value<std::string>())
    ("out", "bit-width config JSON to write", cxxopts::value<std::string>())
    ("method", "whose rows: qat, ptq, ptq-raw, hessian or hessian-int8", cxxopts::value<std::string>()->default_value("qat"))
    ("policy", "paper or budget", cxxopts::value<std::string>()->default_value("paper"))
    ("weight-kbits", "budget: total weight memory in kbits", cxxopts::value<double>())
    ("budget-of", "budget: what this bit-width config uses (weight memory; with --fpga its LUT and BRAM18); "
                  "also the reference map", cxxopts::value<std::string>())
    ("fpga-budget", "budget: this fraction of the board's LUT and BRAM18 for the conv units at --target-fps",
     cxxopts::value<double>())
    ("fpga", "--budget-of: count the config's FPGA resources, not its weight memory")
    ("reference", "keep this map unless the allocation's predicted gain exceeds its uncertainty "
                  "(default: the --budget-of config)", cxxopts::value<std::string>())
    ("target-fps", "FPGA budget: frame rate of the folding", cxxopts::value<double>()->default_value("250"))
    ("clock-mhz", "FPGA budget: accelerator clock", cxxopts::value<double>()->default_value("187.5"))
    ("board", "FPGA budget: board of the cost model (zcu104, ultra96)", cxxopts::value<std::string>()->default_value("zcu104"))
    ("candidates", "budget: weight bit widths to choose from", cxxopts::value<std::string>()->default_value("3,4,6,8"))
    ("act-bits", "activation and shared quantizer bits", cxxopts::value<int>()->default_value("4"))
    ("act-candidates", "FPGA budget: activation bit widths to choose from (4..8), e.g. 4,5,6,8",
     cxxopts::value<std::string>()->default_value(""))
    ("width-mult", "model width of the sweep (default: read from the sweep's parameter counts; given, it must agree)",
     cxxopts::value<double>())
    ("format", "spacequant (bit-width config) or fpga-spacepose (that repository's bit_width.json)",
     cxxopts::value<std::string>()->default_value("spacequant"))
    ("allow-partial", "layers the sweep did not measure get the largest candidate (budget) or 3 bits (paper)")
    ("budget-fraction", "budget: this fraction of the budget (e.g. 0.7 of --budget-of's)",
     cxxopts::value<double>()->default_value("1"))
    ("uniform", "budget: also write every uniform map that fits (OUT_uniform_wB.json)")
    ("random", "budget: also write K random maps using 99-100% of the budget (OUT_random_K.json)",
     cxxopts::value<int>()->default_value("0"))
    ("random-seed", "seed of the random and shuffled maps", cxxopts::value<uint64_t>()->default_value("1"))
    ("shuffled", "budget: also write K allocations with the sensitivities randomly permuted among the layers "
                 "(OUT_shuffled_K.json)", cxxopts::value<int>()->default_value("0"))
    ("reversed", "budget: also write the allocation with the sensitivity order inverted (OUT_reversed.json)")
    ("force", "overwrite --out");
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "sensitivity");
  require(r, "out");
  const std::string out = r["out"].as<std::string>();
  SQ_CHECK(r.count("force") || !file_exists(out), "'" << out << "' exists; pass --force to overwrite");
  const std::string policy = r["policy"].as<std::string>(), format = r["format"].as<std::string>();
  SQ_CHECK(policy == "paper" || policy == "budget", "--policy '" << policy << "': allowed: paper, budget");
  SQ_CHECK(format == "spacequant" || format == "fpga-spacepose", "--format '" << format << "': allowed: spacequant, fpga-spacepose");
  const SweepMethod method = parse_sweep_method(r["method"].as<std::string>());
  const std::string src = r["sensitivity"].as<std::string>();
  SQ_CHECK(file_exists(results_path(src)), "--sensitivity: '" << results_path(src) << "' does not exist");
  double noise = 0;
  const auto rows = read_sweep_results(src);
  SQ_CHECK(!rows.empty(), "--sensitivity: '" << results_path(src) << "' holds no sweep rows");
  // The sweep's model; --width-mult only confirms it.
  ModelConfig mc;
  mc.width_mult = sweep_width_mult(rows, mc, results_path(src));
  if (r.count("width-mult")) {
    const double given = r["width-mult"].as<double>();
    ModelConfig asked = mc;
    asked.width_mult = given;
    SQ_CHECK(LayerTable::build(asked).total_params() == LayerTable::build(mc).total_params(),
             "--width-mult " << given << ": the sweep '" << results_path(src) << "' measured a model of width " << mc.width_mult);
    mc.width_mult = given;
  }
  const LayerTable table = LayerTable::build(mc);
  const auto costs = layer_costs(rows, table, method, &noise);
  const auto missing = unmeasured_layers(costs);
  if (!missing.empty()) {
    std::string list;
    for (int i : missing) list += (list.empty() ? "" : ",") + std::to_string(i);
    const size_t diverged = read_diverged_runs(src).size();
    SQ_CHECK(r.count("allow-partial"), "'" << results_path(src) << "': the sweep has no " << sweep_method_name(method) << " weight probe for layers " << list
                                           << (diverged ? " (" + std::to_string(diverged) + " run(s) diverged: diverged.jsonl)" : std::string())
                                           << "; run them (sensitivity run --method " << sweep_method_name(method)
                                           << " --layers ...) or pass --allow-partial");
  }
  const int act_bits = r["act-bits"].as<int>();
  Allocation a;
  std::vector<double> budgets;
  std::vector<std::string> units;
  if (policy == "paper") {
    SQ_CHECK(!r.count("uniform") && !r.count("reversed") && r["random"].as<int>() == 0 && r["shuffled"].as<int>() == 0 &&
                 r["budget-fraction"].as<double>() == 1,
             "--uniform, --random, --reversed, --shuffled and --budget-fraction need --policy budget (controls of equal cost)");
    a = allocate_paper(costs, table);
  } else {
    SQ_CHECK(r.count("weight-kbits") + r.count("budget-of") + r.count("fpga-budget") == 1,
             "--policy budget needs one of --weight-kbits K, --budget-of CFG or --fpga-budget FRACTION");
    const double fraction = r["budget-fraction"].as<double>();
    SQ_CHECK(fraction > 0 && fraction <= 1, "--budget-fraction " << fraction << " is outside (0, 1]");
    AllocationRequest req;
    req.weight_candidates = parse_int_list("candidates", r["candidates"].as<std::string>());
    req.shared_act_bits = act_bits;
    req.act_candidates = r["act-candidates"].as<std::string>().empty()
                             ? std::vector<int>{act_bits}
                             : parse_int_list("act-candidates", r["act-candidates"].as<std::string>());
    if (!missing.empty()) {
      req.fixed.assign(costs.size(), 0);
      for (int i : missing) req.fixed[i] = *std::max_element(req.weight_candidates.begin(), req.weight_candidates.end());
    }
    std::unique_ptr<BudgetCosts> budget_costs;
    const bool fpga = r.count("fpga-budget") || r.count("fpga");
    if (fpga) {
      const Board board = board_by_name(r["board"].as<std::string>());
      std::vector<BitWidthConfig> priced;  // --budget-of (its resources are the budget) and --reference
      if (r.count("budget-of")) priced.push_back(BitWidthConfig::load(r["budget-of"].as<std::string>(), table));
      if (r.count("reference")) priced.push_back(BitWidthConfig::load(r["reference"].as<std::string>(), table));
      std::vector<int> acts = req.act_candidates;
      acts.push_back(act_bits);  // projections take the shared quantizer's bits
      const BudgetCosts bc = fpga_costs(table, req.weight_candidates, acts,
                                        {r["target-fps"].as<double>(), r["clock-mhz"].as<double>(), board}, priced);
      if (r.count("budget-of")) {
        budgets = map_fpga_cost(bc, priced.front());
      } else {
        const double f = r["fpga-budget"].as<double>();
        SQ_CHECK(f > 0 && f <= 1, "--fpga-budget " << f << " is not a fraction of the board; allowed: (0, 1]");
        budgets = {f * board.capacity.lut, f * board.capacity.bram18};
      }
      for (double& b : budgets) b *= fraction;
      a = allocate_with_costs(costs, table, bc, budgets, req);
      units = bc.units;
      budget_costs = std::make_unique<BudgetCosts>(bc);
    } else {
      budgets = {r.count("weight-kbits") ? r["weight-kbits"].as<double>()
                                         : weight_kbits(BitWidthConfig::load(r["budget-of"].as<std::string>(), table), table)};
      budgets[0] *= fraction;
      budget_costs = std::make_unique<BudgetCosts>(weight_memory_costs(table));
      a = allocate_with_costs(costs, table, *budget_costs, budgets, req);
      units = {"kbits"};
    }
    const std::string reference = r.count("reference") ? r["reference"].as<std::string>()
                                  : r.count("budget-of") ? r["budget-of"].as<std::string>() : "";
    if (!reference.empty()) {
      // A reference over a tightened budget cannot be kept.
      const BitWidthConfig ref = BitWidthConfig::load(reference, table);
      const std::vector<double> ref_used = map_fpga_cost(*budget_costs, ref);
      bool fits = true;
      for (size_t i = 0; i < budgets.size(); ++i) fits = fits && ref_used[i] <= budgets[i] + 1e-9;
      if (fits) a = keep_reference_unless_better(a, costs, table, ref);
      else std::printf("the reference map '%s' does not fit this budget: not kept\n", reference.c_str());
    }
    ControlRequest which;
    which.uniform = r.count("uniform") > 0;
    which.reversed = r.count("reversed") > 0;
    which.random = r["random"].as<int>();
    which.shuffled = r["shuffled"].as<int>();
    which.seed = r["random-seed"].as<uint64_t>();
    const std::vector<ControlMap> controls = control_maps(costs, table, *budget_costs, budgets, req, which);
    const std::string stem = out.size() > 5 && out.substr(out.size() - 5) == ".json" ? out.substr(0, out.size() - 5) : out;
    for (const ControlMap& m : controls) {
      const std::string path = stem + "_" + m.name + ".json";
      SQ_CHECK(r.count("force") || !file_exists(path), "'" << path << "' exists; pass --force to overwrite");
      write_json_atomic(path, m.allocation.config.to_json());
      std::printf("control %-12s predicted loss %.4f, weight memory %.1f kbits", m.name.c_str(), m.allocation.predicted_loss,
                  m.allocation.weight_kbits);
      for (size_t i = 0; i < budgets.size(); ++i)
        std::printf(", %.1f of %.1f %s", m.allocation.budget_used[i], budgets[i], units[i].c_str());
      std::printf(": wrote %s\n", path.c_str());
    }
  }
  std::printf("%-4s %-22s %-9s %8s %5s %4s %10s %8s\n", "idx", "layer", "role", "params", "wbits", "abits", "pred.loss", "sigma");
  for (const auto& l : table.layers()) {
    const int w = a.weight_bits[l.index], ab = a.act_bits[l.index];
    std::printf("%-4d %-22s %-9s %8lld %5d %4d %10.4f %8.4f\n", l.index, l.name.c_str(), layer_role_name(l.role),
                static_cast<long long>(l.params), w, ab,
                predicted_loss(costs[l.index], w) + predicted_act_loss(costs[l.index], ab), predicted_sigma(costs[l.index], w));
  }
  std::printf("method %s (baseline spread %.4f); policy %s: weight memory %.1f kbits", sweep_method_name(method), noise,
              policy.c_str(), a.weight_kbits);
  for (size_t i = 0; i < a.budget_used.size(); ++i)
    std::printf("; budget %.1f %s, used %.1f", budgets[i], units[i].c_str(), a.budget_used[i]);
  std::printf("\npredicted loss %.4f +- %.4f", a.predicted_loss, a.predicted_sigma);
  if (a.difference_sigma > 0 || a.kept_reference)
    std::printf("; the reference map's %.4f: %s (difference sigma %.4f)", a.reference_loss,
                a.kept_reference ? "gain inside the uncertainty, the reference map is kept" : "the allocation is better",
                a.difference_sigma);
  std::printf("\n");
  write_json_atomic(out, format == "fpga-spacepose" ? config_to_fpga_spacepose(a.config, table) : a.config.to_json());
  std::printf("wrote %s (%s)\n", out.c_str(), format.c_str());
  return 0;
}

}  // namespace sq::cli
