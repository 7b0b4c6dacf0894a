#include "seu/campaign.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <map>

#include "util/checksum.h"
#include "util/error.h"
#include "util/random.h"
#include "util/strings.h"

namespace sq {

const char* persistence_name(Persistence p) { return p == Persistence::Persistent ? "persistent" : "transient"; }

Persistence parse_persistence(const std::string& name) {
  if (name == "persistent") return Persistence::Persistent;
  if (name == "transient") return Persistence::Transient;
  SQ_FAIL("--persistence '" << name << "': allowed persistent, transient");
}

const char* campaign_scope_name(CampaignScope s) { return s == CampaignScope::Layer ? "layer" : "design"; }

CampaignScope parse_campaign_scope(const std::string& name) {
  if (name == "layer") return CampaignScope::Layer;
  if (name == "design") return CampaignScope::Design;
  SQ_FAIL("--scope '" << name << "': allowed layer, design");
}

const char* outcome_name(Outcome o) {
  switch (o) {
    case Outcome::Masked: return "masked";
    case Outcome::Sdc: return "sdc";
    case Outcome::Detected: return "detected";
  }
  return "?";
}

std::string space_key(const FaultSpace& s) { return s.unit + "/" + fault_target_name(s.target); }

uint64_t trial_seed(uint64_t seed, const std::string& key, int trial) {
  Fnv1a h;
  h.add(key);
  return splitmix64(splitmix64(seed ^ h.value()) ^ static_cast<uint64_t>(trial));
}

std::vector<size_t> selected_spaces(const DesignMemories& mem, const CampaignOptions& o) {
  for (const auto& u : o.units)
    SQ_CHECK(std::find(mem.units.begin(), mem.units.end(), u) != mem.units.end(),
             "seu: unit '" << u << "' is not in the design; its units: " << join_list(mem.units));
  std::vector<size_t> out;
  for (size_t s = 0; s < mem.spaces.size(); ++s) {
    const FaultSpace& sp = mem.spaces[s];
    const bool target = std::find(o.targets.begin(), o.targets.end(), sp.target) != o.targets.end();
    const bool unit = o.units.empty() || std::find(o.units.begin(), o.units.end(), sp.unit) != o.units.end();
    if (target && unit && sp.elements > 0) out.push_back(s);
  }
  return out;
}

std::vector<Fault> draw_trial(const DesignMemories& mem, const std::vector<size_t>& spaces, const Protection& p,
                              const CampaignOptions& o, int64_t frames, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<int64_t> bits;  // every copy's
  int64_t total = 0;
  for (size_t s : spaces) {
    const FaultSpace& sp = mem.spaces[s];
    bits.push_back(sp.stored_bits(p.ecc_on(sp)) * p.copies(sp));
    total += bits.back();
  }
  SQ_CHECK(total > 0, "seu: no bits to upset in the chosen spaces");
  const int64_t count = o.flips > 0 ? o.flips : draw_poisson(rng, o.rate * static_cast<double>(total) * frames);
  std::vector<Fault> faults;
  for (int64_t k = 0; k < count; ++k) {
    int64_t at = static_cast<int64_t>(draw_below(rng, static_cast<uint64_t>(total)));
    size_t i = 0;
    while (at >= bits[i]) at -= bits[i++];
    const FaultSpace& sp = mem.spaces[spaces[i]];
    const int64_t per_copy = sp.stored_bits(p.ecc_on(sp));
    Fault f;
    f.space = spaces[i];
    f.replica = static_cast<int>(at / per_copy);
    f.bit = at % per_copy;
    // K upsets in persistent memory are there from the first frame; drawn at a rate each
    // arrives at a frame of its own. A stream code lives one frame.
    const bool one_frame = !sp.is_memory() || o.persistence == Persistence::Transient;
    const int64_t arrival = o.flips > 0 && !one_frame ? 0 : static_cast<int64_t>(draw_below(rng, frames));
    f.first_frame = arrival;
    f.last_frame = one_frame ? arrival : frames - 1;
    faults.push_back(f);
  }
  return faults;
}

CampaignResult run_campaign(const FaultSimulator& sim, const PoseReadout& readout, const std::vector<Pose>& truth,
                            const CampaignOptions& o, const Protection& p) {
  SQ_CHECK(o.trials > 0, "seu: --trials " << o.trials << " must be positive");
  SQ_CHECK(o.flips > 0 || o.rate > 0, "seu: give --flips K > 0 or --rate R > 0");
  const int64_t n = sim.frames();
  SQ_CHECK(static_cast<int64_t>(truth.size()) == n, "seu: " << truth.size() << " labels for " << n << " frames");
  const DesignMemories& mem = sim.memories();
  CampaignResult res;
  res.options = o;
  res.frames = n;
  const std::vector<Pose> golden = readout.poses(sim.golden_output());
  std::vector<double> golden_terms(n);
  double sum = 0;
  for (int64_t i = 0; i < n; ++i) sum += golden_terms[i] = esa_terms(golden[i], truth[i]);
  res.fault_free_esa = sum / static_cast<double>(n);
  const std::vector<size_t> spaces = selected_spaces(mem, o);
  SQ_CHECK(!spaces.empty(), "seu: no fault space matches the chosen targets and units");
  // The trial list: (spaces drawn from, key, trial index).
  struct Job {
    std::vector<size_t> spaces;
    std::string key;
    int trial;
  };
  std::vector<Job> jobs;
  if (o.scope == CampaignScope::Layer) {
    for (size_t s : spaces)
      for (int t = 0; t < o.trials; ++t) jobs.push_back({{s}, space_key(mem.spaces[s]), t});
  } else {
    for (int t = 0; t < o.trials; ++t) jobs.push_back({spaces, "", t});
  }
  res.trials.resize(jobs.size());
  at::parallel_for(0, static_cast<int64_t>(jobs.size()), 1, [&](int64_t begin, int64_t end) {
    for (int64_t j = begin; j < end; ++j) {
      const Job& job = jobs[j];
      const auto faults = draw_trial(mem, job.spaces, p, o, n, trial_seed(o.seed, job.key, job.trial));
      const FaultEffect e = sim.run(faults, p);
      TrialRecord& r = res.trials[j];
      r.space = faults.empty() ? job.spaces.front() : faults.front().space;
      r.trial = job.trial;
      r.flips = static_cast<int64_t>(faults.size());
      r.ecc_corrected = e.ecc_corrected;
      r.ecc_detected = e.ecc_detected;
      r.images_changed = static_cast<int64_t>(e.changed_images.size());
      r.codes_changed = e.codes_changed;
      r.outcome = e.ecc_detected > 0 ? Outcome::Detected : e.output_changed() ? Outcome::Sdc : Outcome::Masked;
      if (!e.output_changed()) continue;
      const std::vector<Pose> faulty = readout.poses(e.changed_codes);
      double d_esa = 0, d_eq = 0, d_et = 0;
      for (size_t k = 0; k < faulty.size(); ++k) {
        const int64_t i = e.changed_images[k];
        d_esa += esa_terms(faulty[k], truth[i]) - golden_terms[i];
        const double eq = quat_angle(faulty[k].q, golden[i].q) * 180.0 / std::acos(-1.0);
        const double et = (faulty[k].t - golden[i].t).norm();
        d_eq += eq;
        d_et += et;
        r.max_deviation_eq_deg = std::max(r.max_deviation_eq_deg, eq);
        r.max_deviation_et_rel = std::max(r.max_deviation_et_rel, et / std::max(golden[i].t.norm(), 1e-9));
      }
      r.critical = r.outcome == Outcome::Sdc &&
                   (r.max_deviation_eq_deg > o.tolerance_deg || r.max_deviation_et_rel > o.tolerance_range);
      r.delta_esa = d_esa / static_cast<double>(n);
      r.deviation_eq_deg = d_eq / static_cast<double>(n);
      r.deviation_et_m = d_et / static_cast<double>(n);
    }
  });
  std::map<size_t, SpaceSummary> by_space;
  for (size_t s : spaces) {
    SpaceSummary& sum_s = by_space[s];
    sum_s.space = s;
    const FaultSpace& sp = mem.spaces[s];
    sum_s.stored_bits = sp.stored_bits(p.ecc_on(sp)) * p.copies(sp);
  }
  for (const TrialRecord& r : res.trials) {
    SpaceSummary& s = by_space[r.space];
    ++s.trials;
    s.upsets += r.flips;
    s.masked += r.outcome == Outcome::Masked;
    s.sdc += r.outcome == Outcome::Sdc;
    s.detected += r.outcome == Outcome::Detected;
    s.critical += r.critical;
    s.delta_esa_per_upset += r.delta_esa;
    s.max_delta_esa = std::max(s.max_delta_esa, r.delta_esa);
  }
  for (auto& [space, s] : by_space) {
    if (s.trials == 0) continue;
    s.sdc_fraction = static_cast<double>(s.sdc) / s.trials;
    s.critical_fraction = static_cast<double>(s.critical) / s.trials;
    s.delta_esa_per_upset = s.upsets > 0 ? s.delta_esa_per_upset / static_cast<double>(s.upsets) : 0;
    res.spaces.push_back(s);
  }
  return res;
}

}  // namespace sq
