// `spacequant seu`: single-event-upset campaigns on one or more exported designs
// (export --format int; the folding of --format hls lays out the memories), on the
// images of a dataset split, with the mitigations evaluated in the same run:
//   1. the design's fault spaces (seu/design_memories.h) under its folding;
//   2. the unprotected campaign (seu/campaign.h) over the chosen targets;
//   3. the units to protect: a list, "all", or "top:K" (the K units whose memories hold
//      the most critical bits, bits x critical fraction, in step 2; then the most
//      effective bits, bits x SDC fraction);
//   4. for each mitigation (ECC, TMR) the same campaign on those units' memories with
//      it, and its cost from the FPGA cost model against the board (seu/mitigation_cost.h);
// then DIR/seu.json, DIR/trials.csv, DIR/report.md and one vulnerability figure per
// export (seu/seu_report.h). Several exports (say the paper's map, int8 and the
// allocated one) give a comparison of their vulnerability.
#pragma once

#include <string>
#include <vector>

#include "seu/campaign.h"
#include "seu/design_memories.h"
#include "seu/mitigation_cost.h"

namespace sq {

struct SeuExport {
  std::string name, dir;  // dir: an export directory (with int/)
};
// "NAME=DIR" or "DIR" (named after its last path component).
SeuExport parse_seu_export(const std::string& text);

struct SeuOptions {
  std::vector<SeuExport> exports;
  std::string data, split = "val";
  int images = 100;
  CampaignOptions campaign;
  std::string protect = "top:3";  // none | all | top:K | unit,unit,...
  std::vector<Mitigation> mitigations{Mitigation::Ecc, Mitigation::Tmr};
  // The folding (as export --format hls made it): DIR/hls/design.json's frame rate and
  // clock when the export has one.
  double target_fps = 250, clock_mhz = 187.5, max_utilization = 0.85;
  std::string board = "zcu104";
  std::string out;
  bool force = false;
};

struct MitigationResult {
  Mitigation mitigation = Mitigation::None;
  std::vector<std::string> units;
  CampaignResult campaign;
  BudgetCheck budget;
  std::vector<Resources> before, after;  // per unit
};

struct ExportSeu {
  SeuExport source;
  DesignMemories memories;  // with the folding
  CampaignResult baseline;
  BudgetCheck budget;       // unprotected
  std::vector<std::string> protected_units;
  std::vector<MitigationResult> mitigations;
  double seconds = 0;
};

// The units `spec` names (none | all | top:K | a comma list), checked against the design.
std::vector<std::string> units_to_protect(const std::string& spec, const DesignMemories& mem,
                                          const CampaignResult& baseline);

std::vector<ExportSeu> run_seu(const SeuOptions& o);

}  // namespace sq
