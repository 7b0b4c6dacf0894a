#include <cstdio>
#include <nlohmann/json.hpp>

#include "cli_common.h"
#include "codesign/codesign.h"
#include "util/strings.h"
#include "commands.h"

namespace sq::cli {

int codesign(int argc, char** argv) {
  const CodesignConfig d;
  cxxopts::Options o("spacequant codesign",
                     "The fastest design on a board at the reference map's accuracy: for each frame rate, bits allocated\n"
                     "from a sensitivity sweep within the board's LUT and BRAM18 at that rate, with uniform and random\n"
                     "controls; every map trained with paired seeds and compared with the reference (the paper map at\n"
                     "250 FPS); every design folded at its rate; the fastest design at the reference's accuracy exported, simulated\n"
                     "(rtlsim) and synthesized (synth-rtl). frontier.md / .json / .png in --out.");
  o.add_options()
    ("sensitivity", "sweep directory or results file the allocation reads", cxxopts::value<std::string>())
    ("out", "codesign directory", cxxopts::value<std::string>())
    ("method", "whose sensitivities: auto (the one the sweep's repeats or QAT drops rank best), qat, ptq, ptq-raw, hessian "
               "or hessian-int8", cxxopts::value<std::string>()->default_value(d.method))
    ("rates", "frame rates, comma-separated", cxxopts::value<std::string>()->default_value("250,375,500,750,1000"))
    ("board", "zcu104 or ultra96", cxxopts::value<std::string>()->default_value(d.board))
    ("clock-mhz", "accelerator clock", cxxopts::value<double>()->default_value("187.5"))
    ("allocation-budget", "share of the board's LUT and BRAM18 the layers' units may take at each rate",
     cxxopts::value<double>()->default_value("0.85"))
    ("max-utilization", "a whole design fits within this share of every resource", cxxopts::value<double>()->default_value("0.85"))
    ("candidates", "weight bit widths to choose from", cxxopts::value<std::string>()->default_value("2,3,4,6,8"))
    ("act-candidates", "activation bit widths to choose from (4..8)", cxxopts::value<std::string>()->default_value("4"))
    ("act-bits", "the shared quantizers' bits", cxxopts::value<int>()->default_value("4"))
    ("no-uniform", "no uniform control")
    ("random", "random controls of equal cost per rate", cxxopts::value<int>()->default_value(std::to_string(d.random_controls)))
    ("random-seed", "seed of the random controls", cxxopts::value<uint64_t>()->default_value("1"))
    ("reference", "the map to match: a preset or a bit-width config file", cxxopts::value<std::string>()->default_value(d.reference))
    ("reference-fps", "the reference's frame rate", cxxopts::value<double>()->default_value("250"))
    ("deploy-size", "HxW the designs are priced and folded for (default: the training's input size; ESA is measured at "
                    "the training's)", cxxopts::value<std::string>()->default_value(""))
    ("measure-frames", "the chosen design: frames through its Verilog by rtlsim (0: no rtlsim)",
     cxxopts::value<int>()->default_value(std::to_string(d.measure_frames)))
    ("no-synth", "the chosen design: no synth-rtl (Yosys) of its blocks")
    ("synth-timeout", "seconds one Yosys run may take", cxxopts::value<int>()->default_value(std::to_string(d.synth_timeout_s)))
    ("synth-units", "the chosen design: synth-rtl of only these units (comma-separated; default: every block)",
     cxxopts::value<std::string>()->default_value(""))
    ("jobs", "Verilator's, the compiler's and Yosys's processes", cxxopts::value<int>()->default_value(std::to_string(d.jobs)))
    ("resume", "continue --out: train only what is missing")
    ("force", "start --out over");
  add_paired_comparison_options(o);
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  for (const char* f : {"sensitivity", "out", "data", "init"}) require(r, f);
  CodesignConfig c;
  read_paired_comparison_options(r, c.compare);
  c.sensitivity = r["sensitivity"].as<std::string>();
  c.out = r["out"].as<std::string>();
  c.method = r["method"].as<std::string>();
  c.rates = parse_number_list("rates", r["rates"].as<std::string>());  // run_codesign checks them
  c.board = r["board"].as<std::string>();
  c.clock_mhz = r["clock-mhz"].as<double>();
  c.allocation_budget = r["allocation-budget"].as<double>();
  c.max_utilization = r["max-utilization"].as<double>();
  c.weight_candidates = parse_int_list("candidates", r["candidates"].as<std::string>());
  c.act_candidates = parse_int_list("act-candidates", r["act-candidates"].as<std::string>());
  c.shared_act_bits = r["act-bits"].as<int>();
  c.uniform_control = r.count("no-uniform") == 0;
  c.random_controls = r["random"].as<int>();
  c.control_seed = r["random-seed"].as<uint64_t>();
  c.reference = r["reference"].as<std::string>();
  c.reference_fps = r["reference-fps"].as<double>();
  read_deploy_size(r, c.deploy_h, c.deploy_w);
  c.measure_frames = r["measure-frames"].as<int>();
  c.measure_synthesis = r.count("no-synth") == 0;
  c.synth_timeout_s = r["synth-timeout"].as<int>();
  c.jobs = r["jobs"].as<int>();
  c.synth_units = split_list(r["synth-units"].as<std::string>());
  c.resume = r.count("resume") > 0;
  c.force = r.count("force") > 0;
  (void)run_codesign(c);
  return 0;
}

}  // namespace sq::cli
