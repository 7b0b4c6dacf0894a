// C simulation of the generated HLS C++ (export/hls/codegen.h, csim.h): the project,
// built with g++ and the ap_int / hls::stream shim, run on images, gives the integer
// engine's output codes on every element, for the paper config and for binarized
// layers, folded with PE / SIMD > 1 and width converters between units; each unit's
// csim clocks match the folding's estimate; a corrupted threshold memory is caught;
// and the CLI runs it on a dataset.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cctype>
#include <cstdlib>
#include <numeric>
#include <regex>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

#include "export/ir/from_model.h"
#include "export/hls/codegen.h"
#include "export/hls/csim.h"
#include "export/dataflow/fifo_sim.h"
#include "export/dataflow/folding.h"
#include "export/formats/int_format.h"
#include "export/ir/passes.h"
#include "support/quant_models.h"
#include "support/test_support.h"
#include "train/checkpoint.h"
#include "util/fs.h"

namespace fs = std::filesystem;

namespace {

using namespace sq::test;

struct Project {
  std::string dir;
  sq::ExportGraph graph;
  sq::FoldingPlan plan;
  sq::FifoSimulation fifos;
};

void write_hls(const Project& p, const sq::ExportGraph& g) {
  for (const auto& [path, text] : sq::generate_hls(g, p.plan, p.fifos)) {
    const std::string file = p.dir + "/hls/" + path;
    fs::create_directories(fs::path(file).parent_path());
    sq::write_file_atomic(file, text);
  }
}

// An export directory with int/ and hls/, folded for `fps` at 187.5 MHz.
Project make_project(sq::MobileURSONet& m, const std::string& name, double fps) {
  Project p;
  p.dir = (fs::temp_directory_path() / name).string();
  fs::remove_all(p.dir);
  p.graph = sq::streamline(sq::build_export_graph(*m));
  p.plan = sq::solve_folding(sq::dataflow_units(p.graph), fps, 187.5, sq::board_by_name("zcu104"));
  p.fifos = sq::simulate_fifos(p.plan);
  fs::create_directories(p.dir + "/int");
  sq::write_int_graph(p.graph, p.dir + "/int");
  write_hls(p, p.graph);
  return p;
}

std::vector<std::vector<float>> images_of(const sq::ModelConfig& c, int n, uint64_t seed) {
  const torch::Tensor x = pixels(n, c, seed).contiguous();
  std::vector<std::vector<float>> out(n);
  for (int i = 0; i < n; ++i) out[i].assign(x[i].data_ptr<float>(), x[i].data_ptr<float>() + x[i].numel());
  return out;
}

// Bit-exact on every code; clocks as the folding estimated them.
sq::CsimReport expect_csim_matches_engine(const Project& p, const std::vector<std::vector<float>>& images) {
  const sq::CsimReport r = sq::run_csim({p.dir}, images);
  const auto& out = p.graph.value(p.graph.output).shape;
  EXPECT_TRUE(r.bit_exact()) << sq::csim_report_text(r);
  EXPECT_EQ(r.codes, static_cast<int64_t>(images.size()) * out[0] * out[1] * out[2]);
  // The matrix, vector, threshold, add and duplicate loops run exactly the estimated
  // clocks. With a sliding window in front, the unit takes at least its own loop's
  // clocks and at most FINN's generator formula (which reads k full rows before the
  // first window; ours skips the padding rows and overlaps that fill).
  size_t checked = 0;
  for (const sq::FoldedUnit& fu : p.plan.units) {
    const auto it = std::find_if(r.units.begin(), r.units.end(), [&](const auto& u) { return u.name == fu.unit.name; });
    if (it == r.units.end()) {
      ADD_FAILURE() << "csim reports no cycles of " << fu.unit.name;
      continue;
    }
    const sq::Unit& u = fu.unit;
    const int64_t pe = fu.folding.pe, simd = fu.folding.simd, pixels = u.ofm_h * u.ofm_w;
    if (u.sliding_window()) {
      const int64_t own = u.kind == sq::UnitKind::MVAU ? u.mh() / pe * (u.mw() / simd) * pixels
                                                       : u.channels * u.kernel * u.kernel / (pe * simd) * pixels;
      EXPECT_GE(it->simulated, own) << u.name;
      EXPECT_LE(it->simulated, fu.cycles) << u.name;
    } else {
      EXPECT_EQ(it->simulated, fu.cycles) << u.name;
    }
    ++checked;
  }
  EXPECT_EQ(checked, p.plan.units.size());
  EXPECT_LE(r.simulated_cycles, p.plan.cycles_per_frame) << sq::csim_report_text(r);
  EXPECT_GE(r.simulated_cycles, 0.9 * p.plan.cycles_per_frame) << sq::csim_report_text(r);
  return r;
}

bool folds_wide(const sq::FoldingPlan& p) {
  for (const auto& fu : p.units)
    if (fu.folding.pe > 1 && fu.folding.simd > 1) return true;
  return false;
}

TEST(HlsCsim, PaperPipelineIsBitExactAndACorruptedThresholdIsCaught) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  const Project p = make_project(m, "sq_csim_paper", 3000);
  ASSERT_TRUE(folds_wide(p.plan)) << sq::folding_report(p.plan);
  const auto design = nlohmann::json::parse(std::ifstream(p.dir + "/hls/design.json"));
  EXPECT_GT(design["converters"].size(), 0u);  // some producer's PE differs from its reader's SIMD
  const auto images = images_of(c, 2, 21);
  const sq::CsimReport r = expect_csim_matches_engine(p, images);
  EXPECT_TRUE(r.rebuilt);

  // Channel 0 of the last unit with every threshold firing: csim must now differ there.
  sq::ExportGraph broken = p.graph;
  for (auto& n : broken.nodes)
    if (n.op == sq::OpType::MultiThreshold && n.output == broken.output)
      for (auto& t : n.mt.thresholds.thresholds[0]) t = n.mt.thresholds.increasing[0] ? -(int64_t(1) << 40) : int64_t(1) << 40;
  write_hls(p, broken);
  const sq::CsimReport bad = sq::run_csim({p.dir}, images);
  EXPECT_TRUE(bad.rebuilt);
  EXPECT_FALSE(bad.bit_exact());
  EXPECT_GT(bad.mismatches, 0);
  ASSERT_FALSE(bad.first_mismatches.empty());
  EXPECT_NE(bad.first_mismatches[0].find("channel 0 "), std::string::npos) << bad.first_mismatches[0];
}

// Thresholds in block RAM (one word of all levels per PE and fold, the folding's
// ram_style_thresholds block) give the same codes, for every unit that has them.
TEST(HlsCsim, ThresholdsInBlockRamAreBitExact) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  Project p = make_project(m, "sq_csim_thr_bram", 3000);
  int forced = 0;
  for (auto& fu : p.plan.units)
    if (fu.unit.has_thresholds()) fu.folding.thresholds_block_ram = true, ++forced;
  write_hls(p, p.graph);
  EXPECT_GT(forced, 50);
  expect_csim_matches_engine(p, images_of(c, 2, 22));
}

// What Vitis HLS needs from the generated project, checked on its text: C++14 (the
// front end Vitis documents) built without NDEBUG (as Vitis csim, so range checks stay
// live); no library function with static storage (units of one template instance run
// concurrently in the dataflow region; only the csim-only cycle log in cycles.h is
// static); every unit's memories defined read-only in its own function, each
// partitioned to the width its pipelined loop reads it at and bound to the folding's
// memory; exact-width parameter types; a sliding window whose pipelined loop advances
// its counters without division or modulo; a free-running AXI4-Stream top; and the
// Vitis Tcl with the board's part and the clock.
TEST(HlsCsim, GeneratedProjectIsSynthesizableByConstruction) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  const Project p = make_project(m, "sq_csim_text", 3000);
  const std::string cmake = sq::read_text_file(p.dir + "/hls/CMakeLists.txt");
  EXPECT_NE(cmake.find("CMAKE_CXX_STANDARD 14"), std::string::npos);
  EXPECT_NE(cmake.find("-UNDEBUG"), std::string::npos);
  int headers = 0;
  for (const auto& e : fs::directory_iterator(p.dir + "/hls/sq_hls")) {
    ++headers;
    std::istringstream text(sq::read_text_file(e.path().string()));
    int line_no = 0;
    for (std::string line; std::getline(text, line);) {
      ++line_no;
      if (e.path().filename() == "cycles.h") continue;
      for (size_t at = line.find("static"); at != std::string::npos; at = line.find("static", at + 1))
        EXPECT_TRUE(line.compare(at, 13, "static_assert") == 0 || line.compare(at, 11, "static_cast") == 0)
            << e.path().filename() << ":" << line_no << ": " << line;
      EXPECT_EQ(line.find("std::lcm"), std::string::npos) << e.path().filename() << ":" << line_no;
      EXPECT_EQ(line.find("uint64_t*"), std::string::npos) << "a 64-bit limb pointer in " << e.path().filename();
    }
  }
  EXPECT_GE(headers, 7);

  // Each unit with memories: its arrays, their partitions and storage.
  int units = 0, mvau = 0, packed = 0;
  for (const sq::FoldedUnit& fu : p.plan.units) {
    if (!fu.unit.has_thresholds()) continue;
    SCOPED_TRACE(fu.unit.name);
    std::string path;
    for (const auto& e : fs::directory_iterator(p.dir + "/hls/params")) {
      const std::string text = sq::read_text_file(e.path().string());
      if (text.find("\"" + fu.unit.name + "\"") != std::string::npos) path = e.path().string();
    }
    ASSERT_FALSE(path.empty()) << "no params header calls " << fu.unit.name;
    const std::string file = sq::read_text_file(path);
    // What synthesis compiles (the C simulation loads the same values from integers).
    const size_t synthesis = file.find("#ifdef __SYNTHESIS__\n"), csim = file.find("#else");
    ASSERT_NE(synthesis, std::string::npos);
    ASSERT_NE(csim, std::string::npos);
    const std::string text = file.substr(0, csim) + file.substr(file.find("#endif\n", csim));
    ++units;
    const int64_t pe = fu.folding.pe, folds = (fu.unit.kind == sq::UnitKind::MVAU ? fu.unit.mh() : fu.unit.channels) / pe;
    EXPECT_NE(text.find("inline void run("), std::string::npos);
    EXPECT_NE(text.find("#pragma HLS ARRAY_PARTITION variable=thresholds complete dim=1\n"), std::string::npos);
    if (fu.folding.thresholds_block_ram) {  // one word of all levels per PE and fold, in block RAM
      ++packed;
      EXPECT_NE(text.find("> thresholds[" + std::to_string(pe) + "][" + std::to_string(folds) + "] = {"), std::string::npos);
      EXPECT_NE(text.find("#pragma HLS BIND_STORAGE variable=thresholds type=rom_2p impl=bram\n"), std::string::npos);
      EXPECT_EQ(text.find("variable=thresholds complete dim=3"), std::string::npos);
    } else {
      EXPECT_NE(text.find("static const ap_int<"), std::string::npos);
      EXPECT_NE(text.find("> thresholds[" + std::to_string(pe) + "][" + std::to_string(folds) + "]["), std::string::npos);
      EXPECT_NE(text.find("#pragma HLS ARRAY_PARTITION variable=thresholds complete dim=3\n"), std::string::npos);
    }
    EXPECT_NE(text.find("#pragma HLS ARRAY_PARTITION variable=increasing complete dim=1\n"), std::string::npos);
    EXPECT_EQ(text.find("int64_t"), std::string::npos) << "parameters must have their exact width";
    if (fu.unit.kind == sq::UnitKind::Thresholding) continue;
    // Weight words of exactly SIMD weights (one bit each when bipolar), one ROM per PE.
    const int wbits = fu.unit.weight_bits;
    const int64_t width = fu.folding.simd * wbits;
    const int64_t tiles = sq::weight_mem_depth(fu.unit, fu.folding);
    EXPECT_NE(text.find("static const ap_uint<" + std::to_string(width) + "> weights[" + std::to_string(pe) + "][" +
                        std::to_string(tiles) + "]"),
              std::string::npos)
        << text.substr(0, 600);
    EXPECT_NE(text.find("#pragma HLS ARRAY_PARTITION variable=weights complete dim=1\n"), std::string::npos);
    EXPECT_NE(text.find(std::string("#pragma HLS BIND_STORAGE variable=weights type=rom_2p impl=") +
                        (fu.folding.block_ram ? "bram" : "lutram")),
              std::string::npos);
    mvau += fu.unit.kind == sq::UnitKind::MVAU;
  }
  EXPECT_GT(units, 10);
  EXPECT_GT(mvau, 5);
  std::printf("%d of %d units keep their thresholds in block RAM\n", packed, units);

  const std::string window = sq::read_text_file(p.dir + "/hls/sq_hls/sliding_window.h");
  const size_t loop = window.find("while (");
  ASSERT_NE(loop, std::string::npos);
  const std::string body = window.substr(loop, window.find("record_cycles", loop) - loop);
  EXPECT_EQ(body.find(" / "), std::string::npos) << body;
  EXPECT_EQ(body.find(" % "), std::string::npos) << body;
  // The product's multiplier is bound by the folding's resType in either branch.
  const std::string packing = sq::read_text_file(p.dir + "/hls/sq_hls/packing.h");
  EXPECT_NE(packing.find("BIND_OP variable=p op=mul impl=dsp"), std::string::npos);
  EXPECT_NE(packing.find("BIND_OP variable=p op=mul impl=fabric"), std::string::npos);

  const std::string top = sq::read_text_file(p.dir + "/hls/top.cpp");
  EXPECT_NE(top.find("#pragma HLS INTERFACE ap_ctrl_none port=return"), std::string::npos);
  EXPECT_NE(top.find("#pragma HLS INTERFACE axis port=in"), std::string::npos);
  EXPECT_NE(top.find("#pragma HLS DATAFLOW"), std::string::npos);
  EXPECT_NE(sq::read_text_file(p.dir + "/hls/top.h").find("ap_axiu<SQ_OUT_AXIS_WIDTH, 0, 0, 0>"), std::string::npos);
  // The synthesis branch compiles too (with the shim, as C++14).
  const std::string syntax = "g++ -std=c++14 -fsyntax-only -Wno-unknown-pragmas -D__SYNTHESIS__ -I" + p.dir + "/hls -I" +
                             p.dir + "/hls/shim " + p.dir + "/hls/top.cpp > " + p.dir + "/synthesis_syntax.log 2>&1";
  EXPECT_EQ(std::system(syntax.c_str()), 0) << sq::read_text_file(p.dir + "/synthesis_syntax.log");
  const std::string tcl = sq::read_text_file(p.dir + "/hls/run_hls.tcl");
  EXPECT_NE(tcl.find("set_part xczu7ev-ffvc1156-2-e\n"), std::string::npos) << tcl;
  EXPECT_NE(tcl.find("create_clock -period 5.3333 "), std::string::npos) << tcl;
  EXPECT_NE(tcl.find("set_top spacequant_top\n"), std::string::npos);
  EXPECT_NE(tcl.find("-std=c++14"), std::string::npos);
  EXPECT_EQ(tcl.find("shim"), std::string::npos) << "Vitis brings its own headers";
}

// The widest ap_(u)int of the design (stream words, converter chunks in top.cpp; weight
// and threshold words in params/), from their text.
int64_t widest_in_top(const std::string& dir) {
  const std::string top = sq::read_text_file(dir + "/hls/top.cpp");
  int64_t widest = 0;
  std::string all = top;
  for (const auto& e : fs::directory_iterator(dir + "/hls/params")) all += sq::read_text_file(e.path().string());
  for (size_t at = all.find("ap_uint<"); at != std::string::npos; at = all.find("ap_uint<", at + 1))
    if (std::isdigit(static_cast<unsigned char>(all[at + 8])))  // not ap_uint<SQ_IN_WIDTH>
      widest = std::max<int64_t>(widest, std::stoll(all.substr(at + 8)));
  const std::string dwc = "StreamingDataWidthConverter<";
  for (size_t at = top.find(dwc); at != std::string::npos; at = top.find(dwc, at + 1)) {
    const int64_t a = std::stoll(top.substr(at + dwc.size()));
    const int64_t b = std::stoll(top.substr(top.find(", ", at) + 2));
    widest = std::max<int64_t>(widest, std::lcm(a, b));
  }
  return widest;
}

// Over 1024 bits (ap_int.h's default maximum) top.h defines AP_INT_MAX_W before
// including ap_int.h, to exactly the widest width; at or under it, nothing.
TEST(HlsCsim, WideStreamsDefineApIntMaxWidth) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  for (const double fps : {3000.0, 60000.0}) {
    SCOPED_TRACE(fps);
    const Project p = make_project(m, "sq_csim_wide", fps);
    const int64_t widest = widest_in_top(p.dir);
    const std::string h = sq::read_text_file(p.dir + "/hls/top.h");
    const auto design = nlohmann::json::parse(std::ifstream(p.dir + "/hls/design.json"));
    EXPECT_EQ(design["widest_ap_int"]["bits"].get<int64_t>(), widest);
    const size_t define = h.find("#define AP_INT_MAX_W " + std::to_string(widest) + "\n");
    if (widest > 1024) {
      ASSERT_NE(define, std::string::npos) << h;
      EXPECT_LT(define, h.find("#include <ap_int.h>"));
    } else {
      EXPECT_EQ(h.find("AP_INT_MAX_W"), std::string::npos) << h;
    }
    std::printf("%.0f FPS: widest ap_uint %lld bits (%s)\n", fps, static_cast<long long>(widest),
                design["widest_ap_int"]["what"].get<std::string>().c_str());
    if (fps > 3000) {
      EXPECT_GT(widest, 1024) << "the high frame rate should fold wide enough to need the define";
      expect_csim_matches_engine(p, images_of(c, 1, 23));  // and the wide design is still bit-exact
    }
  }
}

// The g++ shim checks what Xilinx's headers check in a Vitis csim build (no NDEBUG): a
// bit range outside the word stops the run, an ap_uint wider than AP_INT_MAX_W does not
// compile unless the define raises the limit, and hex literals hold their value.
TEST(HlsShim, ChecksLikeXilinxHeadersWithoutNdebug) {
  const std::string dir = (fs::temp_directory_path() / "sq_hls_shim").string();
  fs::remove_all(dir);
  for (const auto& [path, text] : sq::hls_library_files())
    if (path.rfind("shim/", 0) == 0 || path.rfind("sq_hls/", 0) == 0) {
      fs::create_directories(fs::path(dir + "/" + path).parent_path());
      sq::write_file_atomic(dir + "/" + path, text);
    }
  auto build_and_run = [&](const std::string& name, const std::string& code) {
    sq::write_file_atomic(dir + "/" + name + ".cpp", code);
    const std::string exe = dir + "/" + name;
    const std::string compile = "g++ -std=c++14 -UNDEBUG -Wno-unknown-pragmas -I" + dir + " -I" + dir + "/shim " + dir +
                                "/" + name + ".cpp -o " + exe +
                                " >" + dir + "/" + name + ".log 2>&1";
    if (std::system(compile.c_str()) != 0) return -1;  // did not compile
    return std::system((exe + " >>" + dir + "/" + name + ".log 2>&1").c_str()) == 0 ? 0 : 1;
  };
  EXPECT_EQ(build_and_run("literal", R"(#include <ap_int.h>
int main() {
  const ap_uint<72> w("0xab0000000000000012", 16);
  return w(7, 0) == 0x12 && w(71, 64) == 0xab && w(63, 8) == 0 ? 0 : 1;
})"), 0);
  EXPECT_EQ(build_and_run("range", R"(#include <ap_int.h>
int main(int argc, char**) {
  ap_uint<8> w = 3;
  return int(w(7 + argc, 0));  // bit 8 of an 8-bit word
})"), 1);
  // The C simulation's ROM copy refuses a threshold its exact-width type cannot hold.
  const std::string rom = R"(#include "sq_hls/rom.h"
int main() {
  static const int64_t values[1][2][1] = {{{-8}, {VALUE}}};
  static ap_int<4> rom[1][2][1];
  sqhls::load_rom(rom, values);
  return int64_t(rom[0][1][0]) == VALUE ? 0 : 1;
})";
  auto with_value = [&](const std::string& v) { return std::regex_replace(rom, std::regex("VALUE"), v); };
  EXPECT_EQ(build_and_run("rom_fits", with_value("7")), 0);
  EXPECT_EQ(build_and_run("rom_too_wide", with_value("8")), 1);
  EXPECT_EQ(build_and_run("too_wide", "#include <ap_int.h>\nint main() { ap_uint<1100> w = 1; return int(w(0, 0)) - 1; }\n"), -1);
  EXPECT_EQ(build_and_run("wide", "#define AP_INT_MAX_W 1100\n#include <ap_int.h>\n"
                                  "int main() { ap_uint<1100> w = 1; return int(w(0, 0)) - 1; }\n"), 0);
}

TEST(HlsCsim, BinarizedLayersAreBitExact) {
  const auto c = small_config();
  auto m = binarized_model(c, 4);
  const Project p = make_project(m, "sq_csim_binarized", 1500);
  bool bipolar = false;
  for (const auto& n : p.graph.nodes) bipolar |= n.op == sq::OpType::Conv && n.conv.weight_type().bipolar;
  ASSERT_TRUE(bipolar);
  expect_csim_matches_engine(p, images_of(c, 2, 5));
}

TEST(HlsCsim, CliExportsAndSimulatesDatasetImages) {
  const auto c = small_config();
  const std::string root = (fs::temp_directory_path() / "sq_csim_cli").string();
  fs::remove_all(root);
  fs::create_directories(root);
  const std::string ckpt = root + "/paper.pt";
  {
    auto m = trained_like("paper", c);
    sq::CheckpointMeta meta;
    meta.model = c;
    sq::save_checkpoint(ckpt, m, meta);
  }
  // "synth": the renderer's old name, still accepted.
  auto r = run_cli("synth --out " + root + "/data --count 6 --size 96x80 --seed 2");
  ASSERT_EQ(r.rc, 0) << r.output;
  // Without hls/ the error names what to export.
  r = run_cli("export --checkpoint " + ckpt + " --out " + root + "/int-only --format int");
  ASSERT_EQ(r.rc, 0) << r.output;
  r = run_cli("csim --export " + root + "/int-only --data " + root + "/data");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("--format hls"), std::string::npos) << r.output;

  r = run_cli("export --checkpoint " + ckpt + " --out " + root + "/export --format hls --target-fps 2000");
  ASSERT_EQ(r.rc, 0) << r.output;
  for (const char* f : {"int/graph.json", "hls/top.cpp", "hls/top.h", "hls/CMakeLists.txt", "hls/csim_main.cpp",
                        "hls/sq_hls/mvau.h", "hls/shim/ap_int.h", "hls/design.json", "hls/folding.json"})
    EXPECT_TRUE(fs::exists(root + "/export/" + f)) << f;
  r = run_cli("csim --export " + root + "/export --data " + root + "/data --split train --count 3 --json " + root + "/csim.json");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("BIT-EXACT"), std::string::npos) << r.output;
  const auto rep = nlohmann::json::parse(std::ifstream(root + "/csim.json"));
  EXPECT_TRUE(rep["bit_exact"].get<bool>());
  EXPECT_EQ(rep["images"], 3);
  EXPECT_GT(rep["simulated_cycles_per_frame"].get<int64_t>(), 0);
  // A second run finds the executable up to date.
  r = run_cli("csim --export " + root + "/export --data " + root + "/data --count 2");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("up to date"), std::string::npos) << r.output;
}

}  // namespace
