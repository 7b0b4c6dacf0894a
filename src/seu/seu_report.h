// What `spacequant seu` writes into its output directory:
//   seu.json                 the options, and per export: the fault-free ESA, the outcome
//                            counts, every fault space's summary, the per-unit table, the
//                            protected units and each mitigation's campaign and cost
//   trials.csv               one row per trial (export, mitigation, unit, target, trial,
//                            upsets, outcome, ECC counts, images / codes changed, delta
//                            ESA, deviation from the fault-free poses)
//   report.md                the tables a designer reads, with the figures
//   vulnerability_<name>.png per unit (x: its index in dataflow order): the SDC fraction
//                            per upset (filled) and the critical fraction (open) and the
//                            ESA degradation per upset for each target,
//                            and the effective bits (bits x SDC fraction) of its memories,
//                            the number an upset rate per bit multiplies into an SDC rate.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "seu/seu_run.h"

namespace sq {

// One unit's row: its spaces' results side by side (NaN where a target was not run).
struct UnitVulnerability {
  std::string unit, kind;
  int index = 0;
  int64_t weight_bits = 0, threshold_bits = 0, stream_bits = 0;  // stored; the stream's per frame
  double sdc_fraction[3], critical_fraction[3], delta_esa_per_upset[3];  // by FaultTarget
  UnitVulnerability();
  bool ran(FaultTarget t) const;
  double effective_bits = 0;  // sum over its memories of bits x SDC fraction
  double critical_bits = 0;   // sum over its memories of bits x critical fraction
  double share = 0;           // of the design's memory effective bits
  double critical_share = 0;  // of the design's memory critical bits
};
std::vector<UnitVulnerability> unit_vulnerability(const DesignMemories& mem, const CampaignResult& c);

// Totals over the spaces run: bits, SDC fraction per upset weighted by bits, mean
// delta ESA per upset weighted by bits; memories (weights + thresholds) or streams.
struct DesignVulnerability {
  int64_t memory_bits = 0, stream_bits = 0;
  double memory_sdc_fraction = 0, stream_sdc_fraction = 0;
  double memory_critical_fraction = 0, stream_critical_fraction = 0;
  double memory_effective_bits = 0, memory_critical_bits = 0;
  double memory_delta_esa_per_upset = 0, stream_delta_esa_per_upset = 0;
  int trials = 0, masked = 0, sdc = 0, detected = 0, critical = 0;
};
DesignVulnerability design_vulnerability(const DesignMemories& mem, const CampaignResult& c);

void plot_vulnerability(const std::string& path, const ExportSeu& r);
nlohmann::json seu_json(const SeuOptions& o, const std::vector<ExportSeu>& results);
std::string seu_trials_csv(const std::vector<ExportSeu>& results);
std::string seu_report_markdown(const SeuOptions& o, const std::vector<ExportSeu>& results);
// All of the above into o.out (each file atomically); returns the files written.
std::vector<std::string> write_seu_outputs(const SeuOptions& o, const std::vector<ExportSeu>& results);

}  // namespace sq
