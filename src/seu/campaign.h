// Fault-injection campaigns: trials of single-event upsets drawn from a seed, each run
// through the fault simulator (seu/fault_simulator.h) and scored against the labels and
// against the fault-free run.
//   scope layer   `trials` trials in each fault space (unit x target) on its own: a
//                 per-layer vulnerability with the same precision everywhere;
//   scope design  `trials` trials over every chosen space at once, each upset landing on
//                 a bit drawn uniformly from all of them (so layers are hit in proportion
//                 to their bits).
// A trial holds `flips` upsets, or with a rate a Poisson number of mean
// rate x bits x frames, each arriving at a uniform frame. Memory upsets (weights,
// thresholds) are persistent (present from their frame to the end of the trial: the
// memory is scrubbed between trials) or transient (one frame); stream upsets
// (activations) always last one frame. Under TMR an upset hits one of the three copies,
// under ECC a codeword bit. Trial t of space s draws from splitmix64 of (seed, the
// space's name, t): a trial is reproducible alone and does not depend on the threads or
// on which other spaces run.
// Outcomes: detected (an ECC chunk flagged an uncorrectable word: the frame is known to
// be bad), silent data corruption (SDC: some output code differs, nothing flagged), or
// masked (every output code equals the fault-free run's). An SDC is also critical when
// some frame's pose moved from the fault-free pose by more than the tolerance (attitude
// in degrees, position relative to the fault-free range).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "data/pose.h"
#include "seu/fault_simulator.h"
#include "seu/pose_readout.h"

namespace sq {

enum class Persistence { Persistent, Transient };
enum class CampaignScope { Layer, Design };
const char* persistence_name(Persistence p);
Persistence parse_persistence(const std::string& name);  // errors name the value and what is allowed
const char* campaign_scope_name(CampaignScope s);
CampaignScope parse_campaign_scope(const std::string& name);

struct CampaignOptions {
  std::vector<FaultTarget> targets{FaultTarget::Weights, FaultTarget::Thresholds, FaultTarget::Activations};
  std::vector<std::string> units;  // only these units' spaces (empty: every unit)
  CampaignScope scope = CampaignScope::Layer;
  int trials = 100;
  int flips = 1;     // upsets per trial; 0: drawn from `rate`
  double rate = 0;   // upsets per bit per frame (with flips 0)
  Persistence persistence = Persistence::Persistent;  // of memory upsets
  uint64_t seed = 1;
  double tolerance_deg = 1.0, tolerance_range = 0.01;  // what makes an SDC critical
};

enum class Outcome { Masked, Sdc, Detected };
const char* outcome_name(Outcome o);  // "masked", "sdc", "detected"

struct TrialRecord {
  size_t space = 0;  // layer scope: the space; design scope: the first upset's (or the first space)
  int trial = 0;
  int64_t flips = 0;
  Outcome outcome = Outcome::Masked;
  int64_t ecc_corrected = 0, ecc_detected = 0;
  int64_t images_changed = 0, codes_changed = 0;
  double delta_esa = 0;  // ESA score of the faulty run minus the fault-free run's (labels)
  // Mean over all frames of the pose's distance from the fault-free pose.
  double deviation_eq_deg = 0, deviation_et_m = 0;
  // The largest over frames: attitude (deg) and position relative to the fault-free range.
  double max_deviation_eq_deg = 0, max_deviation_et_rel = 0;
  bool critical = false;  // an SDC beyond the tolerance in some frame
};

struct SpaceSummary {
  size_t space = 0;
  int64_t stored_bits = 0;  // all copies (x3 under TMR), codeword bits under ECC; per frame for streams
  int trials = 0, masked = 0, sdc = 0, detected = 0, critical = 0;
  double sdc_fraction = 0;          // sdc / trials: the space's AVF per upset
  double critical_fraction = 0;     // critical / trials
  double delta_esa_per_upset = 0;   // mean delta_esa / flips
  double max_delta_esa = 0;
  int64_t upsets = 0;
};

struct CampaignResult {
  CampaignOptions options;
  int64_t frames = 0;
  double fault_free_esa = 0;
  std::vector<TrialRecord> trials;
  std::vector<SpaceSummary> spaces;  // the spaces with trials, in design order
};

// The spaces of `mem` the options select (targets, units), in design order; an unknown
// unit name is an error listing the design's units.
std::vector<size_t> selected_spaces(const DesignMemories& mem, const CampaignOptions& o);

// The upsets of one trial over `spaces` (with the protection's copies and ECC bits).
std::vector<Fault> draw_trial(const DesignMemories& mem, const std::vector<size_t>& spaces, const Protection& p,
                              const CampaignOptions& o, int64_t frames, uint64_t seed);
// Trial t's seed over spaces whose first is `space_key` ("" in design scope).
uint64_t trial_seed(uint64_t seed, const std::string& space_key, int trial);
std::string space_key(const FaultSpace& s);  // "<unit>/<target>"

// Runs the campaign on the simulator's frames; `truth` holds one labelled pose per frame.
CampaignResult run_campaign(const FaultSimulator& sim, const PoseReadout& readout, const std::vector<Pose>& truth,
                            const CampaignOptions& o, const Protection& p = {});

}  // namespace sq
