// One allocation as `spacequant allocate` asks for it: a sweep's sensitivities, a policy
// (the paper's rule, or the least predicted loss within a budget), the budget (weight
// memory, or the board's LUT and BRAM18 at a frame rate, or what a given map uses), the
// reference map kept unless the gain exceeds its uncertainty, and the control maps of
// equal cost. The command parses flags into an AllocationJob and writes what comes back.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include "models/layer_table.h"
#include "sensitivity/allocate.h"
#include "sensitivity/controls.h"
#include "sensitivity/fpga_budget.h"
#include "sensitivity/results.h"

namespace sq {

struct AllocationJob {
  std::string sweep;  // sweep directory, results.jsonl or results.csv
  SweepMethod method = SweepMethod::Qat;
  std::string policy = "paper";      // paper | budget
  std::optional<double> width_mult;  // given: must agree with the sweep's model
  bool allow_partial = false;        // unmeasured layers: the largest candidate (budget) or 3 bits (paper)
  int act_bits = 4;                  // activations and shared quantizers
  // Budget policy: exactly one of weight_kbits, budget_of, fpga_budget.
  std::vector<int> weight_candidates{3, 4, 6, 8};
  std::vector<int> act_candidates;   // empty: {act_bits}
  std::optional<double> weight_kbits;
  std::string budget_of;             // a map whose use is the budget (weight memory; with fpga, LUT and BRAM18)
  std::optional<double> fpga_budget;  // a fraction of the board's LUT and BRAM18
  bool fpga = false;                 // budget_of counted on the FPGA
  FpgaTarget target;                 // the FPGA budget's frame rate, clock and board
  double budget_fraction = 1;        // this fraction of the budget
  std::string reference;             // "" = budget_of
  ControlRequest controls;           // control maps of equal cost (budget policy)
};

struct AllocationOutcome {
  LayerTable table;
  std::vector<LayerCost> costs;
  double noise = 0;  // the sweep's baseline spread
  Allocation allocation;
  std::vector<double> budgets;     // per resource (budget policy)
  std::vector<std::string> units;  // the resources' names
  std::vector<ControlMap> controls;
  std::vector<std::string> notes;  // e.g. a reference that does not fit the budget
};

// Checks the job (every error names the flag or file), reads the sweep and allocates.
AllocationOutcome run_allocation(const AllocationJob& job);

// The per-layer table and the summary lines `allocate` prints.
std::string allocation_report(const AllocationJob& job, const AllocationOutcome& outcome);
// One line per control map: its predicted loss, weight memory and budget use.
std::string control_map_line(const ControlMap& m, const AllocationOutcome& outcome);

}  // namespace sq
