#include <cstdio>

#include "cli_common.h"
#include "commands.h"
#include "seu/seu_report.h"
#include "seu/seu_run.h"
#include "util/cpus.h"
#include "util/strings.h"

namespace sq::cli {

int seu(int argc, char** argv) {
  cxxopts::Options o("spacequant seu",
                     "Single-event-upset campaigns on exported integer designs: upsets in weight and threshold memories "
                     "and on the streams between units, per layer or across the design, with ECC and TMR evaluated in "
                     "the same run; writes seu.json, trials.csv, report.md and vulnerability figures.");
  o.add_options()
    ("export", "export directory (export --format int[,hls]), or NAME=DIR; repeat to compare bit-width maps",
     cxxopts::value<std::vector<std::string>>())
    ("data", "dataset ROOT[:DOMAIN] (labelled)", cxxopts::value<std::string>())
    ("out", "output directory", cxxopts::value<std::string>())
    ("split", "val, train or test", cxxopts::value<std::string>()->default_value("val"))
    ("images", "frames per trial (the split's first N)", cxxopts::value<int>()->default_value("100"))
    ("targets", "weights, thresholds, activations (comma list)",
     cxxopts::value<std::string>()->default_value("weights,thresholds,activations"))
    ("units", "only these units (comma list; default every unit)", cxxopts::value<std::string>()->default_value(""))
    ("scope", "layer: trials per fault space; design: trials over the whole design",
     cxxopts::value<std::string>()->default_value("layer"))
    ("trials", "trials per fault space (layer) or in all (design)", cxxopts::value<int>()->default_value("100"))
    ("flips", "upsets per trial (0: draw them from --rate)", cxxopts::value<int>()->default_value("1"))
    ("rate", "upsets per bit per frame (with --flips 0)", cxxopts::value<double>()->default_value("0"))
    ("persistence", "memory upsets: persistent (until scrubbed after the trial) or transient (one frame)",
     cxxopts::value<std::string>()->default_value("persistent"))
    ("protect", "units to protect: none, all, top:K (most effective bits) or a comma list",
     cxxopts::value<std::string>()->default_value("top:3"))
    ("mitigations", "ecc, tmr (comma list)", cxxopts::value<std::string>()->default_value("ecc,tmr"))
    ("seed", "campaign seed", cxxopts::value<uint64_t>()->default_value("1"))
    ("tolerance-deg", "an SDC is critical past this attitude change of a frame (deg)",
     cxxopts::value<double>()->default_value("1"))
    ("tolerance-range", "... or this position change, relative to the range",
     cxxopts::value<double>()->default_value("0.01"))
    ("fps", "folding: target frame rate (DIR/hls/design.json's when present)",
     cxxopts::value<double>()->default_value("250"))
    ("clock", "folding: clock in MHz (DIR/hls/design.json's when present)",
     cxxopts::value<double>()->default_value("187.5"))
    ("board", "zcu104 or ultra96", cxxopts::value<std::string>()->default_value("zcu104"))
    ("max-utilization", "of every board resource", cxxopts::value<double>()->default_value("0.85"))
    ("force", "write into a non-empty --out");
  add_thread_options(o, false);
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "export");
  require(r, "data");
  require(r, "out");
  set_threads(read_threads(r));
  SeuOptions s;
  for (const auto& e : r["export"].as<std::vector<std::string>>()) s.exports.push_back(parse_seu_export(e));
  s.data = r["data"].as<std::string>();
  s.out = r["out"].as<std::string>();
  s.split = r["split"].as<std::string>();
  s.images = r["images"].as<int>();
  s.campaign.targets.clear();
  for (const auto& t : split_list(r["targets"].as<std::string>())) s.campaign.targets.push_back(parse_fault_target(t));
  s.campaign.units = split_list(r["units"].as<std::string>());
  s.campaign.scope = parse_campaign_scope(r["scope"].as<std::string>());
  s.campaign.trials = r["trials"].as<int>();
  s.campaign.flips = r["flips"].as<int>();
  s.campaign.rate = r["rate"].as<double>();
  s.campaign.persistence = parse_persistence(r["persistence"].as<std::string>());
  s.campaign.seed = r["seed"].as<uint64_t>();
  s.campaign.tolerance_deg = r["tolerance-deg"].as<double>();
  s.campaign.tolerance_range = r["tolerance-range"].as<double>();
  s.protect = r["protect"].as<std::string>();
  s.mitigations.clear();
  for (const auto& m : split_list(r["mitigations"].as<std::string>())) s.mitigations.push_back(parse_mitigation(m));
  s.target_fps = r["fps"].as<double>();
  s.clock_mhz = r["clock"].as<double>();
  s.board = r["board"].as<std::string>();
  s.max_utilization = r["max-utilization"].as<double>();
  s.force = r.count("force") > 0;
  SQ_CHECK(!s.campaign.targets.empty(), "--targets: give at least one of weights, thresholds, activations");
  SQ_CHECK(s.images > 0, "--images " << s.images << " must be positive");
  SQ_CHECK(s.campaign.flips >= 0, "--flips " << s.campaign.flips << " must be 0 or more");
  SQ_CHECK(s.campaign.rate >= 0, "--rate " << s.campaign.rate << " must be 0 or more");
  const auto results = run_seu(s);
  for (const auto& e : results) {
    const DesignVulnerability d = design_vulnerability(e.memories, e.baseline);
    std::printf("%s: %d trials in %.1f s on %lld frames: %d masked, %d SDC (%d critical), %d detected; memory SDC "
                "fraction %.4f, stream SDC fraction %.4f\n",
                e.source.name.c_str(), d.trials, e.seconds, static_cast<long long>(e.baseline.frames), d.masked, d.sdc,
                d.critical, d.detected, d.memory_sdc_fraction, d.stream_sdc_fraction);
  }
  std::printf("wrote %s/report.md, seu.json, trials.csv and the vulnerability figures\n", s.out.c_str());
  return 0;
}

}  // namespace sq::cli
