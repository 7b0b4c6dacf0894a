#include "export/exporter.h"

#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>

#include "export/ir/from_model.h"
#include "export/hls/codegen.h"
#include "export/rtl/codegen.h"
#include "export/finn/folding_config.h"
#include "export/finn/build_script.h"
#include "export/finn/streamlined_model.h"
#include "export/dataflow/units.h"
#include "export/formats/int_format.h"
#include "export/ir/passes.h"
#include "export/formats/qonnx.h"
#include "quant/quantized_ursonet.h"
#include "train/checkpoint.h"
#include "util/checksum.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {

std::vector<ExportFormat> parse_export_formats(const std::string& list) {
  std::vector<ExportFormat> out;
  std::stringstream ss(list);
  for (std::string f; std::getline(ss, f, ',');) {
    if (f == "qonnx") out.push_back(ExportFormat::Qonnx);
    else if (f == "int") out.push_back(ExportFormat::Int);
    else if (f == "hls") out.push_back(ExportFormat::Hls);
    else if (f == "rtl") out.push_back(ExportFormat::Rtl);
    else if (f == "finn") out.push_back(ExportFormat::Finn);
    else SQ_FAIL("--format '" << f << "' is not an export format; allowed: qonnx, int, hls, rtl, finn (comma-separated)");
  }
  SQ_CHECK(!out.empty(), "--format is empty; allowed: qonnx, int, hls, rtl, finn (comma-separated)");
  return out;
}

FoldingPlan fold_checkpoint(const std::string& checkpoint, double target_fps, double clock_mhz, const std::string& board,
                            double max_utilization, int input_h, int input_w) {
  LoadedCheckpoint loaded = load_checkpoint(checkpoint, input_h, input_w);
  SQ_CHECK(loaded.model->quantized(), "folding: checkpoint '" << checkpoint << "' is Float32; a design needs a quantized one");
  loaded.model->to(torch::kCPU);
  loaded.model->eval();
  const ExportGraph graph = streamline(build_export_graph(*loaded.model));
  return solve_folding(dataflow_units(graph), target_fps, clock_mhz, board_by_name(board), max_utilization);
}

ExportResult export_checkpoint(const ExportOptions& o) {
  SQ_CHECK(o.qonnx_batch >= 1, "export: --batch " << o.qonnx_batch << " is not a batch size; allowed: 1 or more "
                                                  "(the QONNX model's static batch dimension, default 1)");
  LoadedCheckpoint loaded = load_checkpoint(o.checkpoint, o.input_h, o.input_w);
  SQ_CHECK(loaded.model->quantized(), "export: checkpoint '" << o.checkpoint
                                                            << "' is Float32; export needs a quantized checkpoint (train --bits CFG --init "
                                                            << o.checkpoint << ")");
  loaded.model->to(torch::kCPU);
  loaded.model->eval();
  const ExportGraph frontend = build_export_graph(*loaded.model);
  ExportResult result;
  result.graph = streamline(frontend);

  const Board board = board_by_name(o.board);  // bad names fail before anything is written
  StagedDir dir(o.out, o.force, "export directory");
  nlohmann::json formats = nlohmann::json::array();
  std::vector<ExportFormat> wanted = o.formats;
  const auto has = [&](ExportFormat f) { return std::find(wanted.begin(), wanted.end(), f) != wanted.end(); };
  // csim and rtlsim check the designs against the integer graph: hls and rtl bring int
  // along, written first (rtl/design.json records its fingerprint).
  if ((has(ExportFormat::Hls) || has(ExportFormat::Rtl)) && !has(ExportFormat::Int)) wanted.push_back(ExportFormat::Int);
  std::stable_partition(wanted.begin(), wanted.end(), [](ExportFormat f) { return f == ExportFormat::Int; });
  // A generator's files under DIR/sub, and the folding report beside them.
  auto write_files = [&](const std::string& sub, const std::map<std::string, std::string>& files) {
    for (const auto& [path, text] : files) {
      const std::string file = join_path(sub, path);
      std::filesystem::create_directories(std::filesystem::path(file).parent_path());
      write_file_atomic(file, text);
    }
    write_file_atomic(join_path(sub, "folding.md"), folding_report(*result.folding) + "\n" + fifo_report(*result.fifos));
  };
  // hls, rtl and finn share one folding and FIFO simulation.
  auto fold = [&]() {
    if (!result.folding) {
      result.folding = solve_folding(dataflow_units(result.graph), o.target_fps, o.clock_mhz, board, o.max_utilization);
      result.fifos = simulate_fifos(*result.folding);
    }
  };
  for (ExportFormat f : wanted) {
    if (f == ExportFormat::Finn) {
      fold();
      const std::string sub = join_path(dir.path(), "finn");
      std::filesystem::create_directories(sub);
      write_qonnx(frontend, join_path(sub, "model.onnx"), true, o.qonnx_batch, QonnxInput::Codes);
      write_finn_streamlined_model(result.graph, join_path(sub, "model_streamlined.onnx"));
      const std::vector<FinnNode> nodes = finn_nodes(*result.folding, *result.fifos);
      write_json_atomic(join_path(sub, "folding_config.json"), finn_folding_config(nodes));
      FinnBuildSettings build;
      build.finn_board = board.finn_name;
      build.part = board.part;
      build.clock_mhz = o.clock_mhz;
      build.target_fps = o.target_fps;
      build.hardware_nodes = static_cast<int64_t>(nodes.size());
      write_file_atomic(join_path(sub, "build.py"), finn_build_script(build));
      for (const char* f : {"finn/model.onnx", "finn/model_streamlined.onnx", "finn/folding_config.json", "finn/build.py"})
        result.files.push_back(f);
      formats.push_back("finn");
    } else if (f == ExportFormat::Qonnx) {
      write_qonnx(frontend, join_path(dir.path(), "model.onnx"), o.backbone_only, o.qonnx_batch);
      result.files.push_back("model.onnx");
      formats.push_back("qonnx");
    } else if (f == ExportFormat::Int) {
      const std::string sub = join_path(dir.path(), "int");
      std::filesystem::create_directories(sub);
      write_int_graph(result.graph, sub);
      result.files.push_back("int/graph.json");
      formats.push_back("int");
    } else if (f == ExportFormat::Rtl) {
      fold();
      const std::string sub = join_path(dir.path(), "rtl");
      const std::string fingerprint = fnv1a_hex(read_text_file(join_path(dir.path(), "int/graph.json")));
      write_files(sub, generate_rtl(result.graph, *result.folding, *result.fifos, fingerprint));
      result.files.push_back("rtl/spacequant_top.v");
      result.files.push_back("rtl/design.json");
      formats.push_back("rtl");
    } else {
      const std::string sub = join_path(dir.path(), "hls");
      std::filesystem::create_directories(sub);
      fold();
      nlohmann::json config = folding_config_json(*result.folding);
      add_fifo_depths(config, *result.fifos, *result.folding);
      write_json_atomic(join_path(sub, "folding.json"), config);
      result.files.push_back("hls/folding.json");
      result.files.push_back("hls/folding.md");
      write_files(sub, generate_hls(result.graph, *result.folding, *result.fifos));
      result.files.push_back("hls/top.cpp");
      formats.push_back("hls");
    }
  }
  nlohmann::json record = {{"checkpoint", o.checkpoint},
                     {"bits", model_bits(*loaded.model).to_json()},
                     {"image_size", {loaded.meta.model.image_h, loaded.meta.model.image_w}},
                     {"formats", formats},
                     {"backbone_only", o.backbone_only},
                     {"qonnx_batch", o.qonnx_batch},
                     {"files", result.files},
                     {"output", {{"value", result.graph.output},
                                 {"datatype", result.graph.value(result.graph.output).type.name()},
                                 {"scale", result.graph.value(result.graph.output).scale}}}};
  // The design's numbers for readers that need no Markdown (the study's report).
  if (result.folding) record["folding"] = folding_summary_json(*result.folding);
  if (result.fifos)
    record["fifos"] = {{"count", result.fifos->fifos.size()},
                       {"bits", result.fifos->total_bits},
                       {"frame_interval", result.fifos->frame_interval}};
  write_json_atomic(join_path(dir.path(), "export.json"), record);
  result.files.push_back("export.json");
  dir.commit();
  return result;
}

std::string datatype_report(const ExportGraph& g) {
  std::ostringstream out;
  char line[256];
  std::snprintf(line, sizeof line, "%-22s %-8s %-8s %-8s %-8s %s\n", "layer", "input", "weights", "acc", "output", "thresholds");
  out << line;
  for (const Node& n : g.nodes) {
    if (n.op != OpType::Conv) continue;
    const Node& mt = *g.consumers(n.output).at(0);
    std::snprintf(line, sizeof line, "%-22s %-8s %-8s %-8s %-8s %lld x %lld\n", n.name.c_str(),
                  g.value(n.inputs[0]).type.name().c_str(), n.conv.weight_type().name().c_str(),
                  g.value(n.output).type.name().c_str(), g.value(mt.output).type.name().c_str(),
                  static_cast<long long>(mt.mt.thresholds.channels()),
                  static_cast<long long>(mt.mt.thresholds.channels() ? mt.mt.thresholds.thresholds[0].size() : 0));
    out << line;
  }
  return out.str();
}

}  // namespace sq
