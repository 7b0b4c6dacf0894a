#include <cstdio>

#include "cli_common.h"
#include "commands.h"
#include "export/dataflow/cost_model.h"
#include "quant/fpga_spacepose_format.h"
#include "sensitivity/allocation_job.h"
#include "util/fs.h"

namespace sq::cli {

int allocate(int argc, char** argv) {
  cxxopts::Options o("spacequant allocate", "Bit-width config from a sensitivity sweep.");
  o.add_options()
    ("sensitivity", "sweep directory, results.jsonl or results.csv", cxxopts::value<std::string>())
    ("out", "bit-width config JSON to write", cxxopts::value<std::string>())
    ("method", "whose rows: qat, ptq, ptq-raw, hessian or hessian-int8", cxxopts::value<std::string>()->default_value("qat"))
    ("policy", "paper or budget", cxxopts::value<std::string>()->default_value("paper"))
    ("weight-kbits", "budget: total weight memory in kbits", cxxopts::value<double>())
    ("budget-of", "budget: what this bit-width config uses (weight memory; with --fpga its LUT and BRAM18); "
                  "also the reference map", cxxopts::value<std::string>())
    ("fpga-budget", "budget: this fraction of the board's LUT and BRAM18 for the conv units at --target-fps",
     cxxopts::value<double>())
    ("fpga", "--budget-of: count the config's FPGA resources, not its weight memory")
    ("reference", "keep this map unless the allocation's predicted gain exceeds its uncertainty "
                  "(default: the --budget-of config)", cxxopts::value<std::string>())
    ("target-fps", "FPGA budget: frame rate of the folding", cxxopts::value<double>()->default_value("250"))
    ("clock-mhz", "FPGA budget: accelerator clock", cxxopts::value<double>()->default_value("187.5"))
    ("board", "FPGA budget: board of the cost model (zcu104, ultra96)", cxxopts::value<std::string>()->default_value("zcu104"))
    ("candidates", "budget: weight bit widths to choose from", cxxopts::value<std::string>()->default_value("3,4,6,8"))
    ("act-bits", "activation and shared quantizer bits", cxxopts::value<int>()->default_value("4"))
    ("act-candidates", "FPGA budget: activation bit widths to choose from (4..8), e.g. 4,5,6,8",
     cxxopts::value<std::string>()->default_value(""))
    ("width-mult", "model width of the sweep (default: read from the sweep's parameter counts; given, it must agree)",
     cxxopts::value<double>())
    ("format", "spacequant (bit-width config) or fpga-spacepose (that repository's bit_width.json)",
     cxxopts::value<std::string>()->default_value("spacequant"))
    ("allow-partial", "layers the sweep did not measure get the largest candidate (budget) or 3 bits (paper)")
    ("budget-fraction", "budget: this fraction of the budget (e.g. 0.7 of --budget-of's)",
     cxxopts::value<double>()->default_value("1"))
    ("uniform", "budget: also write every uniform map that fits (OUT_uniform_wB.json)")
    ("random", "budget: also write K random maps using 99-100% of the budget (OUT_random_K.json)",
     cxxopts::value<int>()->default_value("0"))
    ("random-seed", "seed of the random and shuffled maps", cxxopts::value<uint64_t>()->default_value("1"))
    ("shuffled", "budget: also write K allocations with the sensitivities randomly permuted among the layers "
                 "(OUT_shuffled_K.json)", cxxopts::value<int>()->default_value("0"))
    ("reversed", "budget: also write the allocation with the sensitivity order inverted (OUT_reversed.json)")
    ("force", "overwrite --out");
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "sensitivity");
  require(r, "out");
  const std::string out = r["out"].as<std::string>();
  SQ_CHECK(r.count("force") || !file_exists(out), "'" << out << "' exists; pass --force to overwrite");
  const std::string format = r["format"].as<std::string>();
  SQ_CHECK(format == "spacequant" || format == "fpga-spacepose",
           "--format '" << format << "': allowed: spacequant, fpga-spacepose");
  AllocationJob job;
  job.sweep = r["sensitivity"].as<std::string>();
  job.method = parse_sweep_method(r["method"].as<std::string>());
  job.policy = r["policy"].as<std::string>();
  if (r.count("width-mult")) job.width_mult = r["width-mult"].as<double>();
  job.allow_partial = r.count("allow-partial") > 0;
  job.act_bits = r["act-bits"].as<int>();
  job.weight_candidates = parse_int_list("candidates", r["candidates"].as<std::string>());
  if (!r["act-candidates"].as<std::string>().empty())
    job.act_candidates = parse_int_list("act-candidates", r["act-candidates"].as<std::string>());
  if (r.count("weight-kbits")) job.weight_kbits = r["weight-kbits"].as<double>();
  if (r.count("budget-of")) job.budget_of = r["budget-of"].as<std::string>();
  if (r.count("fpga-budget")) job.fpga_budget = r["fpga-budget"].as<double>();
  job.fpga = r.count("fpga") > 0;
  job.target = {r["target-fps"].as<double>(), r["clock-mhz"].as<double>(), board_by_name(r["board"].as<std::string>())};
  job.budget_fraction = r["budget-fraction"].as<double>();
  if (r.count("reference")) job.reference = r["reference"].as<std::string>();
  job.controls.uniform = r.count("uniform") > 0;
  job.controls.reversed = r.count("reversed") > 0;
  job.controls.random = r["random"].as<int>();
  job.controls.shuffled = r["shuffled"].as<int>();
  job.controls.seed = r["random-seed"].as<uint64_t>();

  const AllocationOutcome outcome = run_allocation(job);
  for (const std::string& note : outcome.notes) std::printf("%s\n", note.c_str());
  const std::string stem = out.size() > 5 && out.substr(out.size() - 5) == ".json" ? out.substr(0, out.size() - 5) : out;
  for (const ControlMap& m : outcome.controls) {
    const std::string path = stem + "_" + m.name + ".json";
    SQ_CHECK(r.count("force") || !file_exists(path), "'" << path << "' exists; pass --force to overwrite");
    write_json_atomic(path, m.allocation.config.to_json());
    std::printf("%s: wrote %s\n", control_map_line(m, outcome).c_str(), path.c_str());
  }
  std::printf("%s", allocation_report(job, outcome).c_str());
  const BitWidthConfig& config = outcome.allocation.config;
  write_json_atomic(out, format == "fpga-spacepose" ? config_to_fpga_spacepose(config, outcome.table) : config.to_json());
  std::printf("wrote %s (%s)\n", out.c_str(), format.c_str());
  return 0;
}

}  // namespace sq::cli
