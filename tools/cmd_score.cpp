// spacequant score --pred FILE.csv --labels FILE.json [--json OUT]: ESA metrics of a
// Kelvins submission against a SPEED label file (docs/model.md).
#include <cstdio>
#include <nlohmann/json.hpp>

#include "cli_common.h"
#include "commands.h"
#include "train/metrics.h"
#include "util/fs.h"

namespace sq::cli {

int score(int argc, char** argv) {
  cxxopts::Options o("spacequant score",
                     "Score a Kelvins submission CSV (rows filename,q0,q1,q2,q3,x,y,z; no header) against a "
                     "SPEED label file. Prints {esa_score, e_q_deg, e_t_m, e_t_norm, count}.");
  o.add_options()
    ("pred", "submission CSV", cxxopts::value<std::string>())
    ("labels", "SPEED label JSON (e.g. ROOT/train.json); every labeled image needs one prediction",
     cxxopts::value<std::string>())
    ("json", "also write the metrics to this JSON file", cxxopts::value<std::string>());
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "pred");
  require(r, "labels");

  const PoseMetrics m = score_submission(r["pred"].as<std::string>(), r["labels"].as<std::string>());
  const nlohmann::json j = metrics_to_json(m);
  if (r.count("json")) write_json_atomic(r["json"].as<std::string>(), j);
  std::printf("%s\n", j.dump(2).c_str());
  return 0;
}

}  // namespace sq::cli
