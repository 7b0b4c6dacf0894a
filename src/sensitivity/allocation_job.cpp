#include "sensitivity/allocation_job.h"

#include <algorithm>
#include <cstdarg>
#include <cstdio>
#include <memory>
#include <sstream>

#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace {

// printf into a string of whatever length it needs.
__attribute__((format(printf, 1, 2))) std::string format(const char* fmt, ...) {
  va_list args, again;
  va_start(args, fmt);
  va_copy(again, args);
  std::string out(static_cast<size_t>(std::max(0, std::vsnprintf(nullptr, 0, fmt, args))), '\0');
  std::vsnprintf(out.data(), out.size() + 1, fmt, again);
  va_end(again);
  va_end(args);
  return out;
}

// The sweep's model (its width from the rows' parameter counts); a given width must agree.
ModelConfig sweep_model(const AllocationJob& job, const std::vector<SweepRow>& rows) {
  ModelConfig mc;
  mc.width_mult = sweep_width_mult(rows, mc, results_path(job.sweep));
  if (job.width_mult) {
    ModelConfig asked = mc;
    asked.width_mult = *job.width_mult;
    SQ_CHECK(LayerTable::build(asked).total_params() == LayerTable::build(mc).total_params(),
             "--width-mult " << *job.width_mult << ": the sweep '" << results_path(job.sweep)
                             << "' measured a model of width " << mc.width_mult);
    mc.width_mult = *job.width_mult;
  }
  return mc;
}

void check_policy(const AllocationJob& job) {
  SQ_CHECK(job.policy == "paper" || job.policy == "budget", "--policy '" << job.policy << "': allowed: paper, budget");
  const ControlRequest& w = job.controls;
  if (job.policy == "paper") {
    SQ_CHECK(!w.uniform && !w.reversed && w.random == 0 && w.shuffled == 0 && job.budget_fraction == 1,
             "--uniform, --random, --reversed, --shuffled and --budget-fraction need --policy budget (controls of equal "
             "cost)");
    return;
  }
  SQ_CHECK(int(job.weight_kbits.has_value()) + int(!job.budget_of.empty()) + int(job.fpga_budget.has_value()) == 1,
           "--policy budget needs one of --weight-kbits K, --budget-of CFG or --fpga-budget FRACTION");
  SQ_CHECK(job.budget_fraction > 0 && job.budget_fraction <= 1,
           "--budget-fraction " << job.budget_fraction << " is outside (0, 1]");
  if (job.fpga_budget)
    SQ_CHECK(*job.fpga_budget > 0 && *job.fpga_budget <= 1,
             "--fpga-budget " << *job.fpga_budget << " is not a fraction of the board; allowed: (0, 1]");
}

// The budget policy: the budget, its costs, the allocation and the kept reference.
void allocate_within_budget(const AllocationJob& job, const std::vector<int>& missing, AllocationOutcome& o) {
  const LayerTable& table = o.table;
  AllocationRequest req;
  req.weight_candidates = job.weight_candidates;
  req.shared_act_bits = job.act_bits;
  req.act_candidates = job.act_candidates.empty() ? std::vector<int>{job.act_bits} : job.act_candidates;
  if (!missing.empty()) {
    req.fixed.assign(o.costs.size(), 0);
    for (int i : missing) req.fixed[i] = *std::max_element(req.weight_candidates.begin(), req.weight_candidates.end());
  }
  std::unique_ptr<BudgetCosts> budget_costs;
  if (job.fpga_budget || job.fpga) {
    std::vector<BitWidthConfig> priced;  // budget_of (its resources are the budget) and the reference
    if (!job.budget_of.empty()) priced.push_back(BitWidthConfig::load(job.budget_of, table));
    if (!job.reference.empty()) priced.push_back(BitWidthConfig::load(job.reference, table));
    std::vector<int> acts = req.act_candidates;
    acts.push_back(job.act_bits);  // projections take the shared quantizer's bits
    budget_costs = std::make_unique<BudgetCosts>(fpga_costs(table, req.weight_candidates, acts, job.target, priced));
    o.budgets = job.budget_of.empty()
                    ? std::vector<double>{*job.fpga_budget * job.target.board.capacity.lut,
                                          *job.fpga_budget * job.target.board.capacity.bram18}
                    : map_fpga_cost(*budget_costs, priced.front());
  } else {
    budget_costs = std::make_unique<BudgetCosts>(weight_memory_costs(table));
    o.budgets = {job.weight_kbits ? *job.weight_kbits : weight_kbits(BitWidthConfig::load(job.budget_of, table), table)};
  }
  for (double& b : o.budgets) b *= job.budget_fraction;
  o.units = budget_costs->units;
  o.allocation = allocate_with_costs(o.costs, table, *budget_costs, o.budgets, req);
  const std::string reference = !job.reference.empty() ? job.reference : job.budget_of;
  if (!reference.empty()) {
    // A reference over a tightened budget cannot be kept.
    const BitWidthConfig ref = BitWidthConfig::load(reference, table);
    const std::vector<double> ref_used = map_fpga_cost(*budget_costs, ref);
    bool fits = true;
    for (size_t i = 0; i < o.budgets.size(); ++i) fits = fits && ref_used[i] <= o.budgets[i] + 1e-9;
    if (fits) o.allocation = keep_reference_unless_better(o.allocation, o.costs, table, ref);
    else o.notes.push_back("the reference map '" + reference + "' does not fit this budget: not kept");
  }
  o.controls = control_maps(o.costs, table, *budget_costs, o.budgets, req, job.controls);
}

}  // namespace

AllocationOutcome run_allocation(const AllocationJob& job) {
  check_policy(job);
  const std::string results = results_path(job.sweep);
  SQ_CHECK(file_exists(results), "--sensitivity: '" << results << "' does not exist");
  const auto rows = read_sweep_results(job.sweep);
  SQ_CHECK(!rows.empty(), "--sensitivity: '" << results << "' holds no sweep rows");
  AllocationOutcome o{LayerTable::build(sweep_model(job, rows))};
  o.costs = layer_costs(rows, o.table, job.method, &o.noise);
  const auto missing = unmeasured_layers(o.costs);
  if (!missing.empty()) {
    std::string list;
    for (int i : missing) list += (list.empty() ? "" : ",") + std::to_string(i);
    const size_t diverged = read_diverged_runs(job.sweep).size();
    SQ_CHECK(job.allow_partial,
             "'" << results << "': the sweep has no " << sweep_method_name(job.method) << " weight probe for layers "
                 << list
                 << (diverged ? " (" + std::to_string(diverged) + " run(s) diverged: diverged.jsonl)" : std::string())
                 << "; run them (sensitivity run --method " << sweep_method_name(job.method)
                 << " --layers ...) or pass --allow-partial");
  }
  if (job.policy == "paper") o.allocation = allocate_paper(o.costs, o.table);
  else allocate_within_budget(job, missing, o);
  return o;
}

std::string control_map_line(const ControlMap& m, const AllocationOutcome& o) {
  std::string line = format("control %-12s predicted loss %.4f, weight memory %.1f kbits", m.name.c_str(),
                            m.allocation.predicted_loss, m.allocation.weight_kbits);
  for (size_t i = 0; i < o.budgets.size(); ++i)
    line += format(", %.1f of %.1f %s", m.allocation.budget_used[i], o.budgets[i], o.units[i].c_str());
  return line;
}

std::string allocation_report(const AllocationJob& job, const AllocationOutcome& o) {
  const Allocation& a = o.allocation;
  std::string out = format("%-4s %-22s %-9s %8s %5s %4s %10s %8s\n", "idx", "layer", "role", "params", "wbits", "abits",
                           "pred.loss", "sigma");
  for (const auto& l : o.table.layers()) {
    const int w = a.weight_bits[l.index], ab = a.act_bits[l.index];
    out += format("%-4d %-22s %-9s %8lld %5d %4d %10.4f %8.4f\n", l.index, l.name.c_str(), layer_role_name(l.role),
                  static_cast<long long>(l.params), w, ab,
                  predicted_loss(o.costs[l.index], w) + predicted_act_loss(o.costs[l.index], ab),
                  predicted_sigma(o.costs[l.index], w));
  }
  out += format("method %s (baseline spread %.4f); policy %s: weight memory %.1f kbits", sweep_method_name(job.method),
                o.noise, job.policy.c_str(), a.weight_kbits);
  for (size_t i = 0; i < a.budget_used.size(); ++i)
    out += format("; budget %.1f %s, used %.1f", o.budgets[i], o.units[i].c_str(), a.budget_used[i]);
  out += format("\npredicted loss %.4f +- %.4f", a.predicted_loss, a.predicted_sigma);
  if (a.difference_sigma > 0 || a.kept_reference)
    out += format("; the reference map's %.4f: %s (difference sigma %.4f)", a.reference_loss,
                  a.kept_reference ? "gain inside the uncertainty, the reference map is kept" : "the allocation is better",
                  a.difference_sigma);
  return out + "\n";
}

}  // namespace sq
