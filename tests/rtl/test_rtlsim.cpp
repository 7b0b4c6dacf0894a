// The RTL backend (export/rtl/codegen.h, rtlsim.h, synth.h): the generated Verilog
// passes Verilator's lint, Yosys's plain read_verilog and synth_xilinx for UltraScale+,
// and Icarus Verilog; synth-rtl maps distributed ROMs to LUT6s, block ROMs to RAMB18s
// and multiplies to DSP48E2s exactly where the folding says, and counts logic levels;
// the verilated design of a
// real model (the paper map at 64x80, folded with PE / SIMD > 1, width converters, every
// unit kind) equals the integer engine on every output code of several frames streamed
// back to back, also under random input bubbles and output stalls; its measured frame
// interval is the folding's estimate; a residual bypass FIFO cut too short loses
// throughput or deadlocks, named; FIFO sizing by RTL simulation; a stale or missing
// rtl/ is a named error.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <unistd.h>

#include <cstdlib>
#include <map>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <set>

#include "export/dataflow/fifo_sim.h"
#include "export/dataflow/folding.h"
#include "export/ir/from_model.h"
#include "export/engine/int_graph_engine.h"
#include "export/formats/int_format.h"
#include "export/ir/passes.h"
#include "export/rtl/codegen.h"
#include "export/rtl/rtlsim.h"
#include "export/rtl/synth.h"
#include "support/quant_models.h"
#include "support/test_support.h"
#include "util/checksum.h"
#include "util/fs.h"
#include "util/shell.h"

namespace fs = std::filesystem;

namespace {

using namespace sq::test;

struct Design {
  std::string dir;
  sq::ExportGraph graph;
  sq::FoldingPlan plan;
  sq::FifoSimulation fifos;
};

void write_rtl(const Design& d) {
  const std::string fingerprint = sq::fnv1a_hex(sq::read_text_file(d.dir + "/int/graph.json"));
  for (const auto& [path, text] : sq::generate_rtl(d.graph, d.plan, d.fifos, fingerprint)) {
    const std::string file = d.dir + "/rtl/" + path;
    fs::create_directories(fs::path(file).parent_path());
    sq::write_file_atomic(file, text);
  }
}

// int/ and rtl/ of the paper map at 64x80, folded for `fps` at 187.5 MHz; with
// Tweak::slow_unit, the first 1x1 convolution (no sliding window) refolded to about 3x
// the frame budget, so that the design has one unit far slower than the rest; with
// Tweak::dsp_unit, one unit's multiplies on DSPs. Made once per directory name: the
// verilated build under rtl/build is reused by the tests after it.
enum class Tweak { none, slow_unit, dsp_unit };
const Design& design(const std::string& name, double fps, Tweak tweak = Tweak::none) {
  // This process's design directories go when it ends (the shared builds stay).
  static struct Made : std::map<std::string, Design> {
    ~Made() {
      std::error_code ec;
      for (const auto& [name, d] : *this) fs::remove_all(d.dir, ec);
    }
  } made;
  auto it = made.find(name);
  if (it != made.end()) return it->second;
  const auto c = small_config();
  auto m = trained_like("paper", c);
  Design d;
  // One directory per process (ctest runs each test in a process of its own, two at a
  // time); the verilated builds are shared (options()).
  d.dir = (fs::temp_directory_path() / (name + "_" + std::to_string(::getpid()))).string();
  fs::remove_all(d.dir);
  d.graph = sq::streamline(sq::build_export_graph(*m));
  d.plan = sq::solve_folding(sq::dataflow_units(d.graph), fps, 187.5, sq::board_by_name("zcu104"));
  if (tweak == Tweak::dsp_unit) {
    // The first unit whose products DSPs may take, moved to resType dsp if the folding
    // chose lut: the folding's choice follows the cost model, the test's should not.
    bool some_dsp = false;
    for (const sq::FoldedUnit& fu : d.plan.units) some_dsp = some_dsp || fu.folding.dsp;
    for (sq::FoldedUnit& fu : d.plan.units) {
      if (some_dsp || !sq::dsp_multiplies(fu.unit)) continue;
      fu.folding.dsp = true;
      fu.resources = sq::unit_resources(fu.unit, fu.folding);
      some_dsp = true;
    }
    EXPECT_TRUE(some_dsp) << "no unit of the small design has products of " << sq::kDspMinProductBits << " bits";
  }
  if (tweak == Tweak::slow_unit) {
    for (sq::FoldedUnit& fu : d.plan.units) {
      if (fu.unit.kind != sq::UnitKind::MVAU || fu.unit.sliding_window()) continue;
      // The legal folding (same memory styles) closest to 3x the frame budget: slow
      // enough to stand alone, not so slow that the simulation takes long.
      int64_t best = -1;
      for (const sq::Folding& f : sq::legal_foldings(fu.unit)) {
        if (f.dsp != fu.folding.dsp || f.block_ram != fu.folding.block_ram ||
            f.thresholds_block_ram != fu.folding.thresholds_block_ram)
          continue;
        const int64_t cycles = sq::unit_cycles(fu.unit, f);
        if (cycles > 2 * d.plan.cycles_per_frame &&
            (best < 0 || std::llabs(cycles - 3 * d.plan.cycles_per_frame) < std::llabs(best - 3 * d.plan.cycles_per_frame))) {
          best = cycles;
          fu.folding.pe = f.pe;
          fu.folding.simd = f.simd;
        }
      }
      fu.cycles = sq::unit_cycles(fu.unit, fu.folding);
      EXPECT_GT(fu.cycles, 2 * d.plan.cycles_per_frame) << fu.unit.name;
      EXPECT_LT(fu.cycles, 5 * d.plan.cycles_per_frame) << fu.unit.name;
      d.plan.cycles_per_frame = fu.cycles;
      d.plan.bottleneck = fu.unit.name;
      break;
    }
  }
  d.fifos = sq::simulate_fifos(d.plan);
  fs::create_directories(d.dir + "/int");
  sq::write_int_graph(d.graph, d.dir + "/int");
  write_rtl(d);
  return made.emplace(name, std::move(d)).first->second;
}

std::vector<std::vector<float>> images_of(int n, uint64_t seed) {
  const auto c = small_config();
  const torch::Tensor x = blob_images(n, c, seed).contiguous();
  std::vector<std::vector<float>> out(n);
  for (int i = 0; i < n; ++i) out[i].assign(x[i].data_ptr<float>(), x[i].data_ptr<float>() + x[i].numel());
  return out;
}

bool have(const char* tool) { return sq::program_on_path(tool); }

// rtlsim of a test design, its Verilator build in a directory all test processes share:
// the first to need a design builds it, the others wait for it and reuse it.
sq::RtlsimOptions options(const Design& d) {
  sq::RtlsimOptions o;
  o.export_dir = d.dir;
  o.build_dir = (fs::temp_directory_path() / "sq_rtl_verilated").string();
  return o;
}

const std::string& tool_log() {
  static const std::string path = "/tmp/sq_rtl_tool_" + std::to_string(::getpid()) + ".log";
  return path;
}
int run(const std::string& cmd) { return std::system((cmd + " > " + tool_log() + " 2>&1").c_str()); }

// The library and the top, unchanged: Verilator's lint with every warning on, with and
// without the simulation monitor.
TEST(RtlLibrary, VerilatorLintIsClean) {
  if (!have("verilator")) GTEST_SKIP() << "verilator is not installed (scripts/setup-deps.sh installs it)";
  const Design& d = design("sq_rtl_small", 3000);
  const auto j = sq::read_json_file(d.dir + "/rtl/design.json");
  std::string files;
  for (const auto& s : j["sources"]) files += " " + sq::shell_quote(d.dir + "/rtl/" + s.get<std::string>());
  for (const char* define : {"", " +define+SQ_MONITOR"}) {
    const int rc = run("cd " + d.dir + "/rtl && verilator --lint-only -Wall --top-module spacequant_top" +
                       std::string(define) + files);
    EXPECT_EQ(rc, 0) << define << ": " << sq::read_text_file(tool_log());
  }
}

// Yosys maps every library module, at the parameters of one of the small design's
// blocks (its out-of-context wrapper in rtl/ooc.v), to UltraScale+ cells; synth-rtl's
// report of one unit counts them beside the cost model.
TEST(RtlLibrary, YosysSynthesizesEveryModuleForUltrascalePlus) {
  if (!have("yosys")) GTEST_SKIP() << "yosys is not installed (scripts/setup-deps.sh installs it)";
  const Design& d = design("sq_rtl_small", 3000);
  const auto j = sq::read_json_file(d.dir + "/rtl/design.json");
  // module -> the wrapper of its block with the smallest memories (the quickest to map)
  std::map<std::string, std::string> wrapper;
  std::map<std::string, uintmax_t> smallest;
  for (const auto& b : j["blocks"]) {
    if (!b.contains("ooc_module")) continue;
    uintmax_t bytes = 0;
    for (const auto& m : b["memory_files"]) bytes += fs::file_size(d.dir + "/rtl/" + m.get<std::string>());
    const std::string module = b["module"];
    if (!smallest.count(module) || bytes < smallest[module]) smallest[module] = bytes, wrapper[module] = b["ooc_module"];
  }
  wrapper["sq_fifo"] = j["fifos"][0]["ooc_module"];
  EXPECT_GE(wrapper.size(), 7u);  // sliding window, mvau, thresholding, add, duplicate, converter, fifo
  std::string lib;
  for (const auto& s : j["sources"])
    if (s != "spacequant_top.v") lib += " " + s.get<std::string>();
  for (const auto& [module, top] : wrapper) {
    const std::string stat = d.dir + "/rtl/yosys_" + module + ".txt";
    const std::string script = "read_verilog -defer" + lib + " ooc.v; hierarchy -top " + top +
                               "; synth_xilinx -family xcup -noiopad; tee -q -o " + stat + " stat";
    ASSERT_EQ(run("cd " + d.dir + "/rtl && yosys -q -p " + sq::shell_quote(script)), 0)
        << module << ": " << sq::read_text_file(tool_log());
    const sq::XilinxCells c = sq::parse_yosys_stat(sq::read_text_file(stat));
    EXPECT_GT(c.luts(), 0) << module << "\n" << sq::read_text_file(stat);
    EXPECT_GT(c.ff, 0) << module;
  }
  // One unit (a Thresholding, the smallest kind) through synth-rtl: its cells beside the
  // cost model's estimate.
  std::string mvau;
  for (const auto& u : j["units"])
    if (u["kind"] == "Thresholding" && mvau.empty()) mvau = u["name"];
  sq::SynthOptions o;
  o.export_dir = d.dir;
  o.units = {mvau};
  const sq::SynthReport r = sq::synth_rtl(o);
  ASSERT_EQ(r.groups.size(), 1u);
  EXPECT_GT(r.total.luts(), 0);
  EXPECT_GT(r.est_lut, 0);
  EXPECT_NE(sq::synth_report_markdown(r).find(mvau), std::string::npos);
  const sq::SynthReport again = sq::synth_rtl(o);  // cached
  EXPECT_EQ(again.runs, 0);
  EXPECT_EQ(again.total.luts(), r.total.luts());
}

// The files as a user reads them: Yosys's plain read_verilog (no -defer: every
// parameter default elaborates, sq_rom's FILE included) and Icarus Verilog 2005.
TEST(RtlLibrary, PlainReadVerilogTakesTheLibraryAndTheTop) {
  if (!have("yosys")) GTEST_SKIP() << "yosys is not installed (scripts/setup-deps.sh installs it)";
  const Design& d = design("sq_rtl_small", 3000);
  const std::string script = "read_verilog lib/*.v spacequant_top.v; hierarchy -check -top spacequant_top";
  EXPECT_EQ(run("cd " + d.dir + "/rtl && yosys -q -p " + sq::shell_quote(script)), 0) << sq::read_text_file(tool_log());
  // A module alone, at its defaults: the ROM without a file.
  EXPECT_EQ(run("cd " + d.dir + "/rtl && yosys -q -p " + sq::shell_quote("read_verilog lib/sq_rom.v lib/sq_mvau.v "
                                                                          "lib/sq_activate.v lib/sq_out_stage.v lib/sq_fifo.v; "
                                                                          "hierarchy -check -top sq_mvau")),
            0)
      << sq::read_text_file(tool_log());
}

TEST(RtlLibrary, IcarusVerilogCompilesTheDesign) {
  if (!have("iverilog")) GTEST_SKIP() << "iverilog is not installed (scripts/setup-deps.sh installs it)";
  const Design& d = design("sq_rtl_small", 3000);
  const std::string out = d.dir + "/rtl/icarus.vvp";
  EXPECT_EQ(run("cd " + d.dir + "/rtl && iverilog -g2005 -Wall -s spacequant_top -o " + out + " lib/*.v spacequant_top.v"), 0)
      << sq::read_text_file(tool_log());
  EXPECT_TRUE(fs::exists(out));
}

// synth-rtl on chosen blocks of the small design: distributed weight ROMs become LUT6s
// (no LUTRAM, no logic minutes), block-RAM weights RAMB18s, multiplies DSP48E2s exactly
// where the folding says resType dsp (one per product) and none where it says lut, no
// DSP in a sliding window; every block's logic levels are counted.
TEST(RtlLibrary, SynthRtlMapsMemoriesAndMultipliesAsTheFoldingSays) {
  if (!have("yosys")) GTEST_SKIP() << "yosys is not installed (scripts/setup-deps.sh installs it)";
  const Design& d = design("sq_rtl_dsp", 3000, Tweak::dsp_unit);
  const auto j = sq::read_json_file(d.dir + "/rtl/design.json");
  std::string lut_rom, block_rom, on_dsp, on_lut, window, dw_window, deep_fifo;
  for (const auto& f : j["fifos"])
    if (f["depth"].get<int64_t>() > sq::kFifoSrlDepth && deep_fifo.empty()) deep_fifo = f["stream"];
  int64_t lut_rom_words = 0, lut_rom_width = 0, dsp_products = 0;
  for (const auto& b : j["blocks"]) {
    if (b["module"] == "sq_sliding_window" && window.empty()) window = b["name"];
    if (b["module"] == "sq_sliding_window" && b["parameters"]["DEPTHWISE"] == "1" && dw_window.empty()) dw_window = b["name"];
    if (b["module"] != "sq_mvau") continue;
    const auto& p = b["parameters"];
    auto param = [&](const char* k) { return std::stoll(p[k].get<std::string>()); };
    const int64_t words = param("NF") * param("SF");
    const int64_t width = param("PE") * param("SIMD") * param("W_BITS");
    if (param("WEIGHTS_BLOCK_RAM") == 0 && param("THRESHOLDS_BLOCK_RAM") == 0 && words > 64 && words < 2000 &&
        words > lut_rom_words)
      lut_rom = b["name"], lut_rom_words = words, lut_rom_width = width;
    if (param("WEIGHTS_BLOCK_RAM") == 1 && block_rom.empty()) block_rom = b["name"];
    if (b["dsp"].get<bool>() && on_dsp.empty()) on_dsp = b["name"], dsp_products = param("PE") * param("SIMD");
    if (!b["dsp"].get<bool>() && on_lut.empty() && param("WEIGHTS_BLOCK_RAM") == 1) on_lut = b["name"];
  }
  ASSERT_FALSE(lut_rom.empty());
  ASSERT_FALSE(block_rom.empty());
  ASSERT_FALSE(on_dsp.empty());
  ASSERT_FALSE(on_lut.empty());
  ASSERT_FALSE(window.empty());
  ASSERT_FALSE(dw_window.empty());
  ASSERT_FALSE(deep_fifo.empty());
  sq::SynthOptions o;
  o.export_dir = d.dir;
  const std::set<std::string> chosen = {lut_rom, block_rom, on_dsp, on_lut, window, dw_window, deep_fifo};  // one may serve two
  o.blocks.assign(chosen.begin(), chosen.end());
  o.timeout_s = 300;
  const sq::SynthReport r = sq::synth_rtl(o);
  EXPECT_EQ(r.timed_out, 0);
  EXPECT_NE(r.yosys.find("Yosys"), std::string::npos) << r.yosys;
  std::map<std::string, sq::SynthBlock> by_name;
  for (const auto& b : r.blocks) by_name[b.name] = b;
  ASSERT_EQ(by_name.size(), o.blocks.size());
  // 64 words a LUT6 per bit, and nothing as LUTRAM (the MVAU's input vector and its
  // output buffer are the only other memories: both LUTRAM, a few words deep).
  const sq::SynthBlock& rom = by_name.at(lut_rom);
  EXPECT_GE(rom.cells.lut_logic, lut_rom_width * ((lut_rom_words + 63) / 64)) << lut_rom;
  EXPECT_EQ(rom.cells.bram18, 0) << lut_rom;
  EXPECT_GE(by_name.at(block_rom).cells.bram18, 1) << block_rom;
  EXPECT_EQ(by_name.at(on_dsp).cells.dsp, dsp_products) << on_dsp;
  EXPECT_EQ(by_name.at(on_lut).cells.dsp, 0) << on_lut;
  EXPECT_EQ(by_name.at(window).cells.dsp, 0) << window;
  // A FIFO deeper than the LUT-RAM limit in block RAM, as the FIFO sizing priced it.
  EXPECT_GE(by_name.at(deep_fifo).cells.bram18, 1) << deep_fifo;
  EXPECT_EQ(by_name.at(deep_fifo).cells.lutram, 0) << deep_fifo;
  // The groups hold just the chosen blocks, and the model's share of each.
  double est = 0;
  for (const auto& b : r.blocks) est += b.est_lut;
  EXPECT_DOUBLE_EQ(r.est_lut, est);
  EXPECT_GT(est, 0);
  // Every block within the level limit of its clock (the windows in both orders, the
  // ROMs, the multiplies either way), and its path named.
  for (const auto& b : r.blocks) {
    EXPECT_GT(b.levels, 0) << b.name;
    EXPECT_LE(b.levels, sq::logic_level_limit(187.5)) << b.name << ": " << b.path;
    EXPECT_FALSE(b.path.empty()) << b.name;
  }
  EXPECT_TRUE(r.over_limit.empty());
  // The report names the per-kind comparison and the timing figure.
  const std::string md = sq::synth_report_markdown(r);
  EXPECT_NE(md.find("per kind of block"), std::string::npos) << md;
  EXPECT_NE(md.find("logic levels"), std::string::npos) << md;
  const auto js = sq::synth_report_json(r);
  EXPECT_EQ(js["yosys_version"], r.yosys);
  EXPECT_EQ(js["timing"]["logic_level_limit"], sq::logic_level_limit(187.5));
  EXPECT_EQ(js["blocks"].size(), o.blocks.size());
}

// FIFOs of one width and depth are one Yosys run, also when two workers could take them
// at once (they raced for the run's files before).
TEST(RtlLibrary, IdenticalFifosShareOneYosysRun) {
  if (!have("yosys")) GTEST_SKIP() << "yosys is not installed (scripts/setup-deps.sh installs it)";
  const Design& d = design("sq_rtl_small", 3000);
  const auto j = sq::read_json_file(d.dir + "/rtl/design.json");
  std::map<std::pair<int64_t, int64_t>, std::vector<std::string>> by_shape;
  for (const auto& f : j["fifos"])
    by_shape[{f["width_bits"].get<int64_t>(), f["depth"].get<int64_t>()}].push_back(f["stream"]);
  std::vector<std::string> twins;
  for (const auto& [shape, streams] : by_shape)
    if (streams.size() >= 3 && shape.second <= 64) twins = {streams[0], streams[1], streams[2]};
  ASSERT_EQ(twins.size(), 3u);
  sq::SynthOptions o;
  o.export_dir = d.dir;
  o.blocks = twins;
  o.jobs = 2;
  const sq::SynthReport r = sq::synth_rtl(o);
  EXPECT_EQ(r.runs, 1);
  EXPECT_EQ(r.cached, 2);
  ASSERT_EQ(r.blocks.size(), 3u);
  for (const auto& b : r.blocks) {
    EXPECT_EQ(b.cells.luts(), r.blocks[0].cells.luts()) << b.name;
    EXPECT_GT(b.cells.luts(), 0) << b.name;
  }
}

// The cost model's share of each block in design.json adds up to each unit's figure
// (its window and its compute), to the converters' and to the FIFOs' totals, which
// synth-rtl's groups and kinds rely on.
TEST(RtlLibrary, PerBlockEstimatesAddUpToTheFoldingsFigures) {
  const Design& d = design("sq_rtl_small", 3000);
  const auto j = sq::read_json_file(d.dir + "/rtl/design.json");
  std::map<std::string, double> unit_lut, unit_bram;
  double converters = 0;
  int windows = 0;
  for (const auto& b : j["blocks"]) {
    if (!b.contains("estimated_resources")) continue;
    const auto& e = b["estimated_resources"];
    if (b.contains("unit")) {
      unit_lut[b["unit"]] += e["lut"].get<double>();
      unit_bram[b["unit"]] += e["bram18"].get<double>();
      if (b["module"] == "sq_sliding_window") {
        ++windows;
        EXPECT_GT(e["lut"].get<double>(), 0) << b["name"];
      }
    } else {
      EXPECT_EQ(b["kind"], "StreamingDataWidthConverter") << b["name"];
      converters += e["lut"].get<double>();
    }
  }
  EXPECT_GT(windows, 0);
  ASSERT_EQ(unit_lut.size(), j["units"].size());
  for (const auto& u : j["units"]) {
    EXPECT_NEAR(unit_lut[u["name"]], u["estimated_resources"]["lut"].get<double>(), 1e-6) << u["name"];
    EXPECT_NEAR(unit_bram[u["name"]], u["estimated_resources"]["bram18"].get<double>(), 1e-9) << u["name"];
  }
  EXPECT_NEAR(converters, j["estimated_resources"]["width_converters"]["lut"].get<double>(), 1e-6);
  double fifos = 0;
  for (const auto& f : j["fifos"]) fifos += f["estimated_resources"]["lut"].get<double>();
  EXPECT_NEAR(fifos, j["estimated_resources"]["fifos"]["lut"].get<double>(), 1e-6);
}

// The level limit: (period - 0.6 ns) / 0.55 ns, rounded down.
TEST(RtlLibrary, TheLevelLimitFollowsTheClock) {
  EXPECT_EQ(sq::logic_level_limit(187.5), 8);   // (5.333 - 0.6) / 0.55 = 8.6
  EXPECT_EQ(sq::logic_level_limit(250.0), 6);   // (4 - 0.6) / 0.55 = 6.2
  EXPECT_EQ(sq::logic_level_limit(100.0), 17);  // 9.4 / 0.55 = 17.1
}

// A Yosys run over --timeout is stopped and its block reported as not mapped, outside
// the totals; the same limit does not run it again (a longer one would).
TEST(RtlLibrary, SynthRtlTimeoutIsReportedAndNotRetriedUnderTheSameLimit) {
  if (!have("yosys")) GTEST_SKIP() << "yosys is not installed (scripts/setup-deps.sh installs it)";
  const Design& d = design("sq_rtl_small", 3000);
  std::string mvau;  // the MVAU with the most weight words: seconds in Yosys
  int64_t most = -1;
  const auto j = sq::read_json_file(d.dir + "/rtl/design.json");
  for (const auto& u : j["units"]) {
    if (u["kind"] != "MVAU") continue;
    const int64_t luts = u["estimated_resources"]["lut"];
    if (luts > most) most = luts, mvau = u["name"];
  }
  ASSERT_FALSE(mvau.empty());
  sq::SynthOptions o;
  o.export_dir = d.dir;
  o.units = {mvau};
  o.timeout_s = 1;
  const sq::SynthReport r = sq::synth_rtl(o);
  ASSERT_EQ(r.groups.size(), 1u);
  EXPECT_EQ(r.timed_out, static_cast<int64_t>(r.groups[0].blocks.size()));
  EXPECT_EQ(r.total.luts(), 0);
  EXPECT_GT(r.est_lut, 0);
  const std::string md = sq::synth_report_markdown(r);
  EXPECT_NE(md.find("not mapped within 1 s"), std::string::npos) << md;
  EXPECT_NE(md.find("total of the mapped blocks"), std::string::npos) << md;
  const sq::SynthReport again = sq::synth_rtl(o);
  EXPECT_EQ(again.runs, 0);
  EXPECT_EQ(again.timed_out, r.timed_out);
}

// Yosys's stat, read: LUTs, LUTRAM as the LUTs it occupies, SRLs, flip-flops, block RAM.
TEST(RtlLibrary, YosysStatIsCountedInResources) {
  const sq::XilinxCells c = sq::parse_yosys_stat(
      "=== design ===\n\n   Number of wires: 9\n   Number of cells:                 12\n"
      "     CARRY8                          2\n     FDRE                           35\n     LUT2                            6\n"
      "     LUT6                           51\n     RAM32M16                        2\n     RAM64X1D                        3\n"
      "     RAMB18E2                        1\n     RAMB36E2                        2\n     SRLC32E                         4\n"
      "     DSP48E2                         5\n\n");
  EXPECT_EQ(c.lut_logic, 57);
  EXPECT_EQ(c.lutram, 2 * 8 + 3 * 2);
  EXPECT_EQ(c.srl, 4);
  EXPECT_EQ(c.luts(), 57 + 22 + 4);
  EXPECT_EQ(c.ff, 35);
  EXPECT_EQ(c.carry, 2);
  EXPECT_EQ(c.bram18, 1 + 2 * 2);
  EXPECT_EQ(c.dsp, 5);
}

// The whole design, bit for bit, frames back to back; then under random bubbles and stalls.
TEST(Rtlsim, SmallDesignEqualsTheIntegerEngineAndTheFoldingsInterval) {
  if (!have("verilator")) GTEST_SKIP() << "verilator is not installed";
  const Design& d = design("sq_rtl_small", 3000);
  const auto j = sq::read_json_file(d.dir + "/rtl/design.json");
  std::set<std::string> kinds;
  int converters = 0;
  for (const auto& b : j["blocks"]) {
    kinds.insert(b["kind"].get<std::string>());
    converters += b["kind"] == "StreamingDataWidthConverter";
  }
  for (const char* k : {"ConvolutionInputGenerator", "MatrixVectorActivate", "VectorVectorActivate", "Thresholding",
                        "AddStreams", "DuplicateStreams", "StreamingDataWidthConverter"})
    EXPECT_TRUE(kinds.count(k)) << "the small design has no " << k;
  EXPECT_GT(converters, 0);

  const auto images = images_of(3, 31);
  sq::RtlsimOptions o = options(d);
  const sq::RtlsimReport r = sq::run_rtlsim(o, images);
  ASSERT_FALSE(r.deadlock) << r.deadlock_detail;
  EXPECT_TRUE(r.bit_exact()) << sq::rtlsim_report_text(r);
  const auto& out = d.graph.value(d.graph.output).shape;
  EXPECT_EQ(r.codes, 3 * out[0] * out[1] * out[2]);
  // Not a constant model: the engine's codes spread over many values.
  const sq::IntGraphEngine engine(sq::read_int_graph(d.dir + "/int"));
  std::set<int32_t> distinct;
  for (const auto& im : images)
    for (int32_t v : engine.run(im.data())) distinct.insert(v);
  EXPECT_GE(distinct.size(), 8u);
  // Folded for 3000 FPS, a dozen units sit at the frame budget, so any wait anywhere
  // shows: the measured interval is the estimate (it was 4% above before the sliding
  // windows ran frames back to back and the converters in front of MVAUs held a vector:
  // docs/rtl.md).
  EXPECT_NEAR(static_cast<double>(r.interval_cycles), static_cast<double>(d.plan.cycles_per_frame),
              0.02 * d.plan.cycles_per_frame)
      << sq::rtlsim_report_text(r);
  EXPECT_GT(r.latency_cycles, r.interval_cycles);
  for (const auto& f : r.fifos) EXPECT_LE(f.max_occupancy, f.depth) << f.stream;

  o.backpressure = 0.3;
  o.bubbles = 0.3;
  o.seed = 5;
  const sq::RtlsimReport s = sq::run_rtlsim(o, images);
  EXPECT_FALSE(s.rebuilt);  // one build serves every run
  EXPECT_TRUE(s.bit_exact()) << sq::rtlsim_report_text(s);
  int64_t stalled = 0;
  for (const auto& b : s.blocks) stalled += b.stall_out;
  EXPECT_GT(stalled, 0);  // the output stalls reached the units
}

// Where one unit is far slower than the rest, the measured frame interval is its cycles.
TEST(Rtlsim, TheIntervalIsTheKnownBottlenecksCycles) {
  if (!have("verilator")) GTEST_SKIP() << "verilator is not installed";
  const Design& d = design("sq_rtl_slow", 3000, Tweak::slow_unit);
  sq::RtlsimOptions o = options(d);
  const sq::RtlsimReport r = sq::run_rtlsim(o, images_of(2, 35));  // two frames give the interval
  ASSERT_TRUE(r.bit_exact()) << sq::rtlsim_report_text(r);
  EXPECT_NEAR(static_cast<double>(r.interval_cycles), static_cast<double>(d.plan.cycles_per_frame),
              0.02 * d.plan.cycles_per_frame)
      << d.plan.bottleneck << "\n" << sq::rtlsim_report_text(r);
}

// The paper's failure mode: a residual block's bypass FIFO (DuplicateStreams -> AddStreams)
// cut to 2 words makes the block's duplicate wait on the add, which waits on the
// convolutions: the frame rate falls or the design deadlocks, and rtlsim names it.
TEST(Rtlsim, AShallowResidualBypassFifoIsDetected) {
  if (!have("verilator")) GTEST_SKIP() << "verilator is not installed";
  const Design& d = design("sq_rtl_small", 3000);
  const auto j = sq::read_json_file(d.dir + "/rtl/design.json");
  std::string bypass;
  int64_t exported = 0;
  for (const auto& f : j["fifos"]) {  // the deepest FIFO from a DuplicateStreams straight to an AddStreams
    const std::string from = f["from"], to = f["to"];
    bool dup = false, add = false;
    for (const auto& b : j["blocks"]) {
      if (b["name"] == from && b["kind"] == "DuplicateStreams") dup = true;
      if (b["name"] == to && b["kind"] == "AddStreams") add = true;
    }
    if (dup && add && f["depth"].get<int64_t>() > exported) bypass = f["stream"], exported = f["depth"];
  }
  ASSERT_FALSE(bypass.empty()) << "no DuplicateStreams -> AddStreams FIFO";
  ASSERT_GT(exported, 4) << bypass;
  const auto images = images_of(3, 32);
  sq::RtlsimOptions o = options(d);
  // The export named relative to the working directory, as a user types it.
  const fs::path cwd = fs::current_path();
  fs::current_path(fs::path(d.dir).parent_path());
  o.export_dir = fs::path(d.dir).filename().string();
  const sq::RtlsimReport good = sq::run_rtlsim(o, images);
  fs::current_path(cwd);
  o.export_dir = d.dir;
  ASSERT_TRUE(good.bit_exact()) << sq::rtlsim_report_text(good);
  o.fifo_depths = bypass + "=2";
  o.stall_limit = 20000;
  const sq::RtlsimReport cut = sq::run_rtlsim(o, images);
  if (cut.deadlock) {
    // Named: the state at the deadlock, the cut FIFO full among the full ones.
    EXPECT_NE(cut.deadlock_detail.find("deadlock"), std::string::npos);
    EXPECT_NE(cut.deadlock_detail.find("full FIFOs"), std::string::npos) << cut.deadlock_detail;
    bool cut_full = false;
    for (const auto& f : cut.fifos)
      if (f.stream == bypass) cut_full = f.final_occupancy == 2;
    EXPECT_TRUE(cut_full) << bypass << ": " << cut.deadlock_detail;
  } else {
    EXPECT_TRUE(cut.bit_exact()) << sq::rtlsim_report_text(cut);
    EXPECT_GT(cut.interval_cycles, 1.05 * good.interval_cycles) << "cutting " << bypass << " from " << exported;
  }
}

// FIFO sizing by RTL simulation: every FIFO a frame deep, the highest occupancies are
// the depths; with them the design still reaches the folding's interval.
TEST(Rtlsim, FifoDepthsFromRtlSimulationKeepTheFrameRate) {
  if (!have("verilator")) GTEST_SKIP() << "verilator is not installed";
  const Design& d = design("sq_rtl_small", 3000);
  const auto images = images_of(3, 33);
  sq::RtlsimOptions o = options(d);
  o.size_fifos = true;
  const sq::RtlsimReport sizing = sq::run_rtlsim(o, images);
  ASSERT_TRUE(sizing.bit_exact()) << sq::rtlsim_report_text(sizing);
  const nlohmann::json depths = sq::rtl_fifo_depths(sizing);
  ASSERT_EQ(depths.size(), sizing.fifos.size());
  int64_t deeper = 0;
  for (const auto& f : sizing.fifos) deeper += f.max_occupancy > 2;
  EXPECT_GT(deeper, 0);
  const std::string file = d.dir + "/rtl/fifo_depths_rtlsim.json";
  sq::write_json_atomic(file, depths);
  o.size_fifos = false;
  o.fifo_depths = file;
  const sq::RtlsimReport sized = sq::run_rtlsim(o, images);
  ASSERT_TRUE(sized.bit_exact()) << sq::rtlsim_report_text(sized);
  EXPECT_LE(sized.interval_cycles, 1.02 * sizing.interval_cycles);
}

TEST(Rtlsim, StaleMissingAndBadInputAreNamedErrors) {
  const Design& d = design("sq_rtl_errors", 3000);
  const auto images = images_of(1, 34);
  sq::RtlsimOptions o = options(d);
  o.fifo_depths = "no_such_stream=4";
  EXPECT_NE(error_of([&] { sq::run_rtlsim(o, images); }).find("no_such_stream"), std::string::npos);
  o.fifo_depths = "s_x=four";
  EXPECT_NE(error_of([&] { sq::run_rtlsim(o, images); }).find("STREAM=DEPTH"), std::string::npos);
  o.fifo_depths = "exported";
  o.backpressure = 1.0;
  EXPECT_NE(error_of([&] { sq::run_rtlsim(o, images); }).find("--backpressure"), std::string::npos);
  o.backpressure = 0;
  if (have("yosys")) {
    sq::SynthOptions so;
    so.export_dir = d.dir;
    so.units = {"no_such_unit"};
    EXPECT_NE(error_of([&] { sq::synth_rtl(so); }).find("no_such_unit"), std::string::npos);
    so.units.clear();
    so.blocks = {"no_such_block"};
    const std::string e = error_of([&] { sq::synth_rtl(so); });
    EXPECT_NE(e.find("--blocks names 'no_such_block'"), std::string::npos) << e;
  }
  // The integer graph changed after rtl/ was generated.
  const std::string graph = d.dir + "/int/graph.json";
  const std::string text = sq::read_text_file(graph);
  sq::write_file_atomic(graph, text + " ");
  EXPECT_NE(error_of([&] { sq::run_rtlsim(o, images); }).find("stale"), std::string::npos);
  sq::write_file_atomic(graph, text);
  fs::remove(d.dir + "/rtl/design.json");
  EXPECT_NE(error_of([&] { sq::run_rtlsim(o, images); }).find("export with --format rtl"), std::string::npos);
}

}  // namespace
