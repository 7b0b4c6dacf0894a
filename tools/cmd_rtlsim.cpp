#include <cstdio>
#include <nlohmann/json.hpp>

#include "cli_common.h"
#include "commands.h"
#include "export/hls/csim.h"
#include "export/rtl/rtlsim.h"
#include "util/fs.h"

namespace sq::cli {

int rtlsim(int argc, char** argv) {
  cxxopts::Options o("spacequant rtlsim",
                     "Verilate the exported Verilog (export --format rtl) and stream dataset images through it back to "
                     "back: every output code must equal the integer engine's (exit status 0 only then, and no deadlock). "
                     "Measures latency, frame interval, FIFO occupancy and stalls.");
  o.add_options()
    ("export", "export directory (export --format rtl)", cxxopts::value<std::string>())
    ("data", "dataset ROOT[:DOMAIN]", cxxopts::value<std::string>())
    ("split", "val, train or test", cxxopts::value<std::string>()->default_value("val"))
    ("count", "frames to stream", cxxopts::value<int>()->default_value("3"))
    ("backpressure", "probability that the output is not ready in a clock", cxxopts::value<double>()->default_value("0"))
    ("bubbles", "probability that an input beat is held back a clock", cxxopts::value<double>()->default_value("0"))
    ("seed", "of the stalls and bubbles", cxxopts::value<uint64_t>()->default_value("1"))
    ("fifo-depths", "exported, N (every FIFO), STREAM=D,... or FILE.json", cxxopts::value<std::string>()->default_value("exported"))
    ("size-fifos", "FIFO sizing: every FIFO a frame deep, each one's highest occupancy is its depth (written to "
                   "DIR/rtl/fifo_depths_rtlsim.json)")
    ("stall-limit", "clocks without progress that are a deadlock (0: 4 estimated frames + 10,000)",
     cxxopts::value<uint64_t>()->default_value("0"))
    ("build-dir", "where to verilate (default DIR/rtl/build)", cxxopts::value<std::string>())
    ("jobs", "Verilator's and the compiler's processes", cxxopts::value<int>()->default_value("2"))
    ("json", "also write the report here", cxxopts::value<std::string>());
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "export");
  require(r, "data");
  RtlsimOptions opt;
  opt.export_dir = r["export"].as<std::string>();
  if (r.count("build-dir")) opt.build_dir = r["build-dir"].as<std::string>();
  opt.jobs = r["jobs"].as<int>();
  opt.backpressure = r["backpressure"].as<double>();
  opt.bubbles = r["bubbles"].as<double>();
  opt.seed = r["seed"].as<uint64_t>();
  opt.fifo_depths = r["fifo-depths"].as<std::string>();
  opt.size_fifos = r.count("size-fifos") > 0;
  opt.stall_limit = r["stall-limit"].as<uint64_t>();
  const auto images = csim_images(r["data"].as<std::string>(), opt.export_dir, r["split"].as<std::string>(),
                                  r["count"].as<int>());
  const RtlsimReport rep = run_rtlsim(opt, images);
  std::printf("%s: %s in %.1f s, simulated %d frames in %.2f s\n%s", rep.executable.c_str(),
              rep.rebuilt ? "verilated" : "up to date", rep.build_seconds, rep.frames, rep.run_seconds,
              rtlsim_report_text(rep).c_str());
  if (opt.size_fifos && !rep.deadlock) {
    const std::string path = join_path(join_path(opt.export_dir, "rtl"), "fifo_depths_rtlsim.json");
    write_json_atomic(path, rtl_fifo_depths(rep));
    std::printf("FIFO depths from RTL simulation: %s (rtlsim --fifo-depths %s runs with them)\n", path.c_str(), path.c_str());
  }
  if (r.count("json")) write_json_atomic(r["json"].as<std::string>(), rtlsim_report_json(rep));
  return rep.bit_exact() ? 0 : 1;
}

}  // namespace sq::cli
