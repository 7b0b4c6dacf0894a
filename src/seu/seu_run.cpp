#include "seu/seu_run.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "export/engine/export_split.h"
#include "export/dataflow/units.h"
#include "export/formats/int_format.h"
#include "seu/fault_simulator.h"
#include "seu/pose_readout.h"
#include "seu/seu_report.h"
#include "util/error.h"
#include "train/evaluation.h"
#include "util/fs.h"
#include "util/strings.h"

namespace sq {

SeuExport parse_seu_export(const std::string& text) {
  SQ_CHECK(!text.empty(), "--export: empty value (allowed DIR or NAME=DIR)");
  const auto eq = text.find('=');
  if (eq != std::string::npos) {
    SQ_CHECK(eq > 0 && eq + 1 < text.size(), "--export '" << text << "': allowed DIR or NAME=DIR");
    return {text.substr(0, eq), text.substr(eq + 1)};
  }
  std::string dir = text;
  while (dir.size() > 1 && dir.back() == '/') dir.pop_back();
  const auto slash = dir.find_last_of('/');
  return {slash == std::string::npos ? dir : dir.substr(slash + 1), text};
}

std::vector<std::string> units_to_protect(const std::string& spec, const DesignMemories& mem,
                                          const CampaignResult& baseline) {
  if (spec.empty() || spec == "none") return {};
  std::vector<std::string> memory_units;  // units with weight or threshold memories
  for (const auto& s : mem.spaces)
    if (s.is_memory() && std::find(memory_units.begin(), memory_units.end(), s.unit) == memory_units.end())
      memory_units.push_back(s.unit);
  if (spec == "all") return memory_units;
  if (spec.rfind("top:", 0) == 0) {
    int k = 0;
    try {
      k = std::stoi(spec.substr(4));
    } catch (...) {
    }
    SQ_CHECK(k > 0, "--protect '" << spec << "': top:K needs a positive K");
    // Ranked by critical bits (bits x critical fraction over the unit's memories), then
    // by effective bits (bits x SDC fraction).
    std::map<std::string, std::pair<double, double>> bits;
    for (const SpaceSummary& s : baseline.spaces) {
      const FaultSpace& sp = mem.spaces[s.space];
      if (!sp.is_memory()) continue;
      bits[sp.unit].first += static_cast<double>(s.stored_bits) * s.critical_fraction;
      bits[sp.unit].second += static_cast<double>(s.stored_bits) * s.sdc_fraction;
    }
    SQ_CHECK(!bits.empty(), "--protect '" << spec << "': the campaign upset no memory (targets weights or thresholds)");
    std::vector<std::pair<std::pair<double, double>, std::string>> ranked;
    for (const auto& [unit, b] : bits) ranked.push_back({{-b.first, -b.second}, unit});
    std::sort(ranked.begin(), ranked.end());
    std::vector<std::string> out;
    for (int i = 0; i < k && i < static_cast<int>(ranked.size()); ++i) out.push_back(ranked[i].second);
    return out;
  }
  const std::vector<std::string> out = split_list(spec);
  for (const auto& name : out)
    SQ_CHECK(std::find(memory_units.begin(), memory_units.end(), name) != memory_units.end(),
             "--protect: unit '" << name << "' has no weight or threshold memory in the design; allowed: none, all, "
                                 << "top:K or units of " << join_list(memory_units));
  return out;
}

namespace {

FoldingPlan design_folding(const ExportGraph& g, const SeuOptions& o, const std::string& dir) {
  double fps = o.target_fps, clock = o.clock_mhz;
  const std::string design = join_path(join_path(dir, "hls"), "design.json");
  if (file_exists(design)) {  // the folding export --format hls chose
    const nlohmann::json d = read_json_file(design);
    fps = d.at("target_fps").get<double>();
    clock = d.at("clock_mhz").get<double>();
  }
  return solve_folding(dataflow_units(g), fps, clock, board_by_name(o.board), o.max_utilization);
}

std::vector<Pose> labelled_poses(const Batch& b, const std::string& data) {
  std::vector<Pose> out;
  for (int64_t i = 0; i < b.q.size(0); ++i) {
    out.push_back(pose_from_row(b.q, b.t, i));
    SQ_CHECK(out.back().t.norm() > 0,
             "seu: image '" << b.filenames.at(i) << "' of '" << data << "' has no pose label (ESA needs labels)");
    out.back().q.normalize();
  }
  return out;
}

}  // namespace

std::vector<ExportSeu> run_seu(const SeuOptions& o) {
  SQ_CHECK(!o.exports.empty(), "seu: give --export DIR");
  SQ_CHECK(!o.out.empty(), "seu: give --out DIR");
  std::map<std::string, int> names;
  for (const auto& e : o.exports) SQ_CHECK(++names[e.name] == 1, "seu: two exports named '" << e.name << "' (use NAME=DIR)");
  prepare_output_dir(o.out, o.force, "seu");
  std::vector<ExportSeu> results;
  for (const SeuExport& ex : o.exports) {
    const auto t0 = std::chrono::steady_clock::now();
    const std::string int_dir = join_path(ex.dir, "int");
    SQ_CHECK(file_exists(join_path(int_dir, "graph.json")),
             "seu: '" << int_dir << "/graph.json' is missing: export '" << ex.dir << "' with --format int");
    const ExportGraph g = read_int_graph(int_dir);
    ExportSeu r;
    r.source = ex;
    r.memories = design_memories(g, design_folding(g, o, ex.dir));
    const Batch batch = export_split_batch(o.data, ex.dir, o.split, o.images, "seu");
    const std::vector<Pose> truth = labelled_poses(batch, o.data);
    const FaultSimulator sim(g, r.memories, batch.images);
    const PoseReadout readout(g);
    r.baseline = run_campaign(sim, readout, truth, o.campaign);
    r.budget = check_budget(r.memories.folding, {}, Mitigation::None);
    r.protected_units = units_to_protect(o.protect, r.memories, r.baseline);
    for (Mitigation m : o.mitigations) {
      if (r.protected_units.empty() || m == Mitigation::None) break;
      MitigationResult mr;
      mr.mitigation = m;
      mr.units = r.protected_units;
      Protection p;
      (m == Mitigation::Ecc ? p.ecc : p.tmr).insert(mr.units.begin(), mr.units.end());
      CampaignOptions c = o.campaign;
      c.targets.erase(std::remove(c.targets.begin(), c.targets.end(), FaultTarget::Activations), c.targets.end());
      if (c.targets.empty()) break;  // streams are not what ECC or TMR of a unit protects
      if (c.scope == CampaignScope::Layer) c.units = mr.units;
      mr.campaign = run_campaign(sim, readout, truth, c, p);
      mr.budget = check_budget(r.memories.folding, mr.units, m);
      for (const auto& name : mr.units)
        for (const FoldedUnit& fu : r.memories.folding.units)
          if (fu.unit.name == name) {
            mr.before.push_back(mitigated_resources(fu, Mitigation::None));
            mr.after.push_back(mitigated_resources(fu, m));
          }
      r.mitigations.push_back(std::move(mr));
    }
    r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    results.push_back(std::move(r));
  }
  write_seu_outputs(o, results);
  return results;
}

}  // namespace sq
