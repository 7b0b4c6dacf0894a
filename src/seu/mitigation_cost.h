// What protecting a unit costs on the FPGA, priced with the same cost model as the
// folding (export/dataflow/cost_model.h), so that a protected design can be checked against
// the board:
//   ECC   every word of the unit's weight and threshold memories grows by the SECDED
//         check bits of each 64-bit chunk (seu/secded.h): the memory is priced again at
//         the wider width (block RAM by FINN's table, LUTRAM by its c2 / thr terms), plus
//         one decoder per chunk read each cycle (per PE): (c) parity trees over half the
//         codeword, ceil((n/2 - 1) / 5) LUT6 each, one correcting LUT per data bit
//         (ceil((r + 1) / 5) LUT6 with r Hamming bits) and 2 for the status flags
//         (our estimate; block-RAM's built-in ECC would cost no LUTs, but needs 72-bit
//         words). The weights are ROMs: no encoder at run time.
//   TMR   the unit three times (LUT, BRAM18, DSP, URAM) and a majority voter (one LUT)
//         per bit of its output word (PE x output bits).
#pragma once

#include <string>
#include <vector>

#include "export/dataflow/folding.h"

namespace sq {

enum class Mitigation { None, Ecc, Tmr };
const char* mitigation_name(Mitigation m);  // "none", "ecc", "tmr"
Mitigation parse_mitigation(const std::string& name);

// LUTs of one SECDED decoder over d data bits.
int64_t secded_decoder_luts(int data_bits);
// The unit's resources with the mitigation (None: as folded).
Resources mitigated_resources(const FoldedUnit& fu, Mitigation m);

struct BudgetCheck {
  Resources total;
  double utilization = 0;  // the largest fraction of the board any resource takes
  std::string binding;     // "LUT", "BRAM18", "URAM" or "DSP"
  bool fits = true;        // utilization <= the plan's max_utilization
};
// The folded design's totals with `units` mitigated (names from plan.units; an unknown
// name is an error listing them).
BudgetCheck check_budget(const FoldingPlan& plan, const std::vector<std::string>& units, Mitigation m);

}  // namespace sq
