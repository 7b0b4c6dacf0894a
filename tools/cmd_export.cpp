#include <cstdio>

#include "cli_common.h"
#include "commands.h"
#include "export/exporter.h"

namespace sq::cli {

int export_model(int argc, char** argv) {
  cxxopts::Options o("spacequant export", "Export a quantized checkpoint: QONNX, the integer dataflow graph, the FPGA folding.");
  o.add_options()
    ("checkpoint", "quantized checkpoint (.pt)", cxxopts::value<std::string>())
    ("out", "output directory (appears whole or not at all)", cxxopts::value<std::string>())
    ("format", "comma-separated: qonnx, int, hls, rtl, finn", cxxopts::value<std::string>()->default_value("qonnx,int"))
    ("target-fps", "hls, rtl, finn: frame rate the folding must reach", cxxopts::value<double>()->default_value("250"))
    ("clock-mhz", "hls, rtl, finn: clock of the accelerator", cxxopts::value<double>()->default_value("187.5"))
    ("board", "hls, rtl, finn: resources are reported against this board (zcu104, ultra96)",
     cxxopts::value<std::string>()->default_value("zcu104"))
    ("max-utilization", "hls, rtl, finn: the folding keeps LUT, BRAM18, URAM and DSP under this fraction of the board",
     cxxopts::value<double>()->default_value("0.85"))
    ("deploy-size", "HxW: the graph and designs for this input size; the weights are the same (default: the size "
                    "the checkpoint was trained at)", cxxopts::value<std::string>()->default_value(""))
    ("backbone-only", "QONNX without the float heads")
    ("batch", "QONNX: the static batch dimension of its input and outputs", cxxopts::value<int64_t>()->default_value("1"))
    ("force", "replace an existing, non-empty --out");
  cxxopts::ParseResult r;
  if (!parse_or_help(o, argc, argv, r)) return 0;
  require(r, "checkpoint");
  require(r, "out");
  ExportOptions opt;
  opt.checkpoint = r["checkpoint"].as<std::string>();
  opt.out = r["out"].as<std::string>();
  opt.formats = parse_export_formats(r["format"].as<std::string>());
  opt.backbone_only = r.count("backbone-only") > 0;
  opt.qonnx_batch = r["batch"].as<int64_t>();
  opt.force = r.count("force") > 0;
  opt.target_fps = r["target-fps"].as<double>();
  opt.clock_mhz = r["clock-mhz"].as<double>();
  opt.board = r["board"].as<std::string>();
  opt.max_utilization = r["max-utilization"].as<double>();
  read_deploy_size(r, opt.input_h, opt.input_w);
  const ExportResult res = export_checkpoint(opt);
  std::printf("%s", datatype_report(res.graph).c_str());
  const Value& out = res.graph.value(res.graph.output);
  std::printf("backbone output '%s': %s, scale %.9g\n", out.name.c_str(), out.type.name().c_str(), out.scale);
  if (res.folding) std::printf("\n%s\n%s", folding_report(*res.folding).c_str(), fifo_report(*res.fifos).c_str());
  for (const auto& f : res.files) std::printf("wrote %s/%s\n", opt.out.c_str(), f.c_str());
  return 0;
}

}  // namespace sq::cli
