#include "codesign/measure.h"

#include <cstdio>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "export/dataflow/cost_model.h"
#include "export/exporter.h"
#include "export/hls/csim.h"
#include "export/rtl/rtlsim.h"
#include "export/rtl/synth.h"
#include "train/checkpoint.h"
#include "util/error.h"
#include "util/fs.h"

namespace sq {

namespace {

// What the export was made from: a retrained checkpoint at the same path is another design.
nlohmann::json exported_design(const DesignMeasurementOptions& o) {
  return {{"checkpoint", o.checkpoint},   {"weights", read_checkpoint_meta(o.checkpoint).weights_checksum},
          {"fps", o.fps},                 {"clock_mhz", o.clock_mhz},
          {"board", o.board},             {"max_utilization", o.max_utilization},
          {"input_size", {o.input_h, o.input_w}}};
}

// Exports the design unless DIR/export already holds it (keeping Verilator's build and
// Yosys's cache of an earlier run).
std::string export_once(const DesignMeasurementOptions& o) {
  const std::string out = join_path(o.dir, "export"), record = join_path(o.dir, "design.json");
  if (file_exists(record) && file_exists(join_path(out, "export.json")) && read_json_file(record) == exported_design(o))
    return out;
  std::filesystem::create_directories(o.dir);
  std::filesystem::remove(record);
  ExportOptions e;
  e.checkpoint = o.checkpoint;
  e.out = out;
  e.formats = {ExportFormat::Int, ExportFormat::Rtl};
  e.force = true;
  e.target_fps = o.fps;
  e.clock_mhz = o.clock_mhz;
  e.board = o.board;
  e.max_utilization = o.max_utilization;
  e.input_h = o.input_h;
  e.input_w = o.input_w;
  export_checkpoint(e);
  write_json_atomic(record, exported_design(o));
  return out;
}

nlohmann::json simulated(const DesignMeasurementOptions& o, const std::string& export_dir) {
  RtlsimOptions r;
  r.export_dir = export_dir;
  r.jobs = o.jobs;
  const RtlsimReport rep = run_rtlsim(r, csim_images(o.data, export_dir, "val", o.frames));
  write_json_atomic(join_path(o.dir, "rtlsim.json"), rtlsim_report_json(rep));
  std::printf("codesign: rtlsim of the chosen design:\n%s", rtlsim_report_text(rep).c_str());
  return {{"bit_exact", rep.bit_exact()},
          {"frames", rep.frames},
          {"codes", rep.codes},
          {"mismatches", rep.mismatches},
          {"deadlock", rep.deadlock},
          {"interval_cycles", rep.interval_cycles},
          {"latency_cycles", rep.latency_cycles},
          {"fps", rep.fps},
          {"estimated_cycles", rep.estimated_cycles},
          {"estimated_fps", rep.estimated_cycles > 0 ? rep.clock_mhz * 1e6 / static_cast<double>(rep.estimated_cycles) : 0.0},
          {"report", "rtlsim.json"}};
}

nlohmann::json synthesized(const DesignMeasurementOptions& o, const std::string& export_dir) {
  SynthOptions s;
  s.export_dir = export_dir;
  s.jobs = o.jobs;
  s.timeout_s = o.synth_timeout_s;
  s.units = o.synth_units;
  const SynthReport rep = synth_rtl(s);
  const std::string rtl = join_path(export_dir, "rtl");
  write_file_atomic(join_path(rtl, "synthesis.md"), synth_report_markdown(rep));
  write_json_atomic(join_path(rtl, "synthesis.json"), synth_report_json(rep));
  const Resources cap = board_by_name(o.board).capacity;
  const auto share = [](double used, double of) { return of > 0 ? used / of : 0.0; };
  const auto luts = static_cast<double>(rep.total.luts()), bram = static_cast<double>(rep.total.bram18),
             dsp = static_cast<double>(rep.total.dsp);
  return {{"yosys", rep.yosys},
          {"lut", luts},
          {"bram18", bram},
          {"dsp", dsp},
          {"uram", rep.total.uram},
          {"ff", rep.total.ff},
          {"utilization", {{"lut", share(luts, cap.lut)}, {"bram18", share(bram, cap.bram18)}, {"dsp", share(dsp, cap.dsp)}}},
          {"model", {{"lut", rep.est_lut}, {"bram18", rep.est_bram18}, {"dsp", rep.est_dsp}}},
          {"blocks", rep.blocks.size()},
          {"timed_out", rep.timed_out},
          {"levels", rep.levels},
          {"level_limit", rep.level_limit},
          {"deepest", rep.deepest},
          {"over_limit", rep.over_limit.size()},
          {"runs", rep.runs},
          {"cached", rep.cached},
          {"seconds", rep.seconds},
          {"units", o.synth_units},  // empty: the whole design
          {"report", "export/rtl/synthesis.md"}};
}

}  // namespace

nlohmann::json measure_design(const DesignMeasurementOptions& o) {
  nlohmann::json m = {{"checkpoint", o.checkpoint}, {"input_size", {o.input_h, o.input_w}}};
  std::string export_dir;
  try {
    export_dir = export_once(o);
    m["export"] = "export";
  } catch (const std::exception& e) {
    m["export_error"] = e.what();
    std::printf("codesign: the chosen design was not exported: %s\n", e.what());
    return m;
  }
  // Each step on its own: one that fails is recorded, the other still runs.
  if (o.frames > 0) {
    try {
      m["rtlsim"] = simulated(o, export_dir);
    } catch (const std::exception& e) {
      m["rtlsim"] = {{"error", e.what()}};
      std::printf("codesign: rtlsim of the chosen design failed: %s\n", e.what());
    }
  }
  if (o.synthesize) {
    try {
      m["synthesis"] = synthesized(o, export_dir);
    } catch (const std::exception& e) {
      m["synthesis"] = {{"error", e.what()}};
      std::printf("codesign: synth-rtl of the chosen design failed: %s\n", e.what());
    }
  }
  return m;
}

}  // namespace sq
