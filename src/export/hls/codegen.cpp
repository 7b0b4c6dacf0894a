#include "export/hls/codegen.h"

#include <cctype>
#include <cstdio>
#include <numeric>
#include <nlohmann/json.hpp>
#include <sstream>

#include "util/error.h"

namespace sq {

namespace {

// ap_(u)int widths: ap_int.h's default maximum, and the most AP_INT_MAX_W may raise it
// to (Vitis HLS user guide UG1399, "Declaring/Defining ap_[u] Variables").
constexpr int64_t kDefaultMaxApIntWidth = 1024, kMaxApIntWidth = 4096;

std::string quoted(const std::string& s) { return "\"" + s + "\""; }

// An AXI4-Stream word holds whole bytes (a DMA's TDATA): the width rounded up to 8.
int64_t axi_width(int64_t bits) { return (bits + 7) / 8 * 8; }

// Writes a flat, brace-elided initializer, twelve numbers a line.
class ArrayWriter {
 public:
  explicit ArrayWriter(std::ostringstream& out) : out_(out) {}
  void add(const std::string& literal) {
    out_ << (n_ % 12 == 0 ? (n_ ? ",\n  " : "  ") : ", ") << literal;
    ++n_;
  }

 private:
  std::ostringstream& out_;
  int64_t n_ = 0;
};

// The word's literal in the ap_uint<width> ROM: an integer up to 64 bits, else a hex string.
std::string word_literal(const std::string& digits, int64_t width) {
  const size_t first = digits.find_first_not_of('0');
  const std::string d = first == std::string::npos ? "0" : digits.substr(first);
  if (width <= 64) return "0x" + d + "ull";
  return "ap_uint<" + std::to_string(width) + ">(\"0x" + d + "\", 16)";
}

// The word as 64-bit limbs, low limb first (the C simulation's copy).
std::vector<std::string> word_limbs(const std::string& digits) {
  std::vector<std::string> limbs;
  for (size_t end = digits.size(); end > 0; end = end > 16 ? end - 16 : 0) {
    const size_t begin = end > 16 ? end - 16 : 0;
    const std::string d = digits.substr(begin, end - begin);
    const size_t first = d.find_first_not_of('0');
    limbs.push_back("0x" + (first == std::string::npos ? std::string("0") : d.substr(first)) + "ull");
  }
  return limbs;
}

// params/<unit>.h: the unit as a function of its own, holding its read-only memories as
// static const arrays (Vitis HLS partitions and binds an array in the function that
// defines it). Each is partitioned to the width its pipelined loop reads it at: weights
// one ROM per PE (dimension 1), thresholds one register set per PE and level
// (dimensions 1 and 3), directions per PE; BIND_STORAGE puts the weight ROMs where the
// folding's ram_style says (block RAM or LUTRAM), the thresholds in LUTRAM as FINN's
// cost formula prices them. Synthesis (__SYNTHESIS__) sees those exact-width ROMs; the
// C simulation loads the same values once from constant-initialized integer arrays,
// each checked to fit the ROM's type: with Xilinx's ap_int.h (no constexpr
// constructors) g++ would otherwise compile one initializer call per word, minutes for
// a small design.
// One ROM of packed words [PE][N] named `name`: as synthesis sees it (an exact-width
// static const array, one ROM per PE in `impl`), or as the C simulation loads it (64-bit
// limbs, low first, into the same type).
void packed_rom(std::ostringstream& out, const std::string& name, int64_t width, const std::string& dims,
                const std::vector<std::string>& words, const char* impl, bool synthesis) {
  const std::string type = "ap_uint<" + std::to_string(width) + ">";
  ArrayWriter a(out);
  if (synthesis) {
    out << "  static const " << type << " " << name << dims << " = {\n";
    for (const std::string& word : words) a.add(word_literal(word, width));
    out << "};\n#pragma HLS ARRAY_PARTITION variable=" << name << " complete dim=1\n"
        << "#pragma HLS BIND_STORAGE variable=" << name << " type=rom_2p impl=" << impl << "\n";
    return;
  }
  const int64_t limbs = (width + 63) / 64;
  out << "  static const uint64_t " << name << "_limbs" << dims << "[" << limbs << "] = {\n";
  for (const std::string& word : words) {
    std::vector<std::string> l = word_limbs(word);
    l.resize(limbs, "0x0ull");
    for (const std::string& limb : l) a.add(limb);
  }
  out << "};\n  static " << type << " " << name << dims << ";\n  static const bool " << name
      << "_loaded = sqhls::load_rom(" << name << ", " << name << "_limbs);\n  (void)" << name << "_loaded;\n";
}

// Thresholds one per level [PE][NF][LEVELS] of `type` in LUTRAM, as synthesis or csim sees them.
void level_rom(std::ostringstream& out, const std::string& type, const std::string& dims, const MultiThreshold& mt,
               int64_t pe, bool synthesis) {
  out << (synthesis ? "  static const " + type + " thresholds" : std::string("  static const int64_t threshold_values"))
      << dims << " = {\n";
  {
    ArrayWriter a(out);
    const int64_t folds = mt.channels() / pe;
    for (int64_t p = 0; p < pe; ++p)
      for (int64_t nf = 0; nf < folds; ++nf)
        for (int64_t t : mt.thresholds[nf * pe + p]) a.add(std::to_string(t) + "LL");
  }
  if (synthesis)
    out << "};\n#pragma HLS ARRAY_PARTITION variable=thresholds complete dim=1\n"
           "#pragma HLS ARRAY_PARTITION variable=thresholds complete dim=3\n"
           "#pragma HLS BIND_STORAGE variable=thresholds type=rom_2p impl=lutram\n";
  else
    out << "};\n  static " << type << " thresholds" << dims << ";\n"
        << "  static const bool thresholds_loaded = sqhls::load_rom(thresholds, threshold_values);\n"
        << "  (void)thresholds_loaded;\n";
}

std::string unit_header(const std::string& id, const std::string& comment, const std::string& signature,
                        int64_t pe, const UnitMemories& m, const std::string& call) {
  std::ostringstream out;
  out << "// " << comment << "\n#pragma once\n\n#include \"sq_hls/mvau.h\"\n#include \"sq_hls/rom.h\"\n"
      << "#include \"sq_hls/thresholding.h\"\n#include \"sq_hls/vvau.h\"\n\nnamespace " << id
      << " {\n\ninline void run(" << signature << ") {\n";
  const MultiThreshold& mt = *m.thresholds;
  const int64_t channels = mt.channels(), folds = channels / pe;
  const int64_t levels = channels ? static_cast<int64_t>(mt.thresholds[0].size()) : 0;
  const int tbits = m.threshold_bits;
  const std::string per_fold = "[" + std::to_string(pe) + "][" + std::to_string(folds) + "]";
  for (const bool synthesis : {true, false}) {
    out << (synthesis ? "#ifdef __SYNTHESIS__\n" : "#else  // C simulation: the same values, loaded once\n");
    if (!m.weight_words.empty())
      packed_rom(out, "weights", m.weight_width, "[" + std::to_string(pe) + "][" + std::to_string(m.tiles) + "]",
                 m.weight_words, m.weights_block_ram ? "bram" : "lutram", synthesis);
    if (m.thresholds_block_ram)
      packed_rom(out, "thresholds", levels * tbits, per_fold, m.threshold_words, "bram", synthesis);
    else
      level_rom(out, "ap_int<" + std::to_string(tbits) + ">", per_fold + "[" + std::to_string(levels) + "]", mt, pe,
                synthesis);
  }
  out << "#endif\n  static const bool increasing" << per_fold << " = {\n";
  {
    ArrayWriter a(out);
    for (int64_t p = 0; p < pe; ++p)
      for (int64_t nf = 0; nf < folds; ++nf) a.add(mt.increasing[nf * pe + p] ? "true" : "false");
  }
  out << "};\n#pragma HLS ARRAY_PARTITION variable=increasing complete dim=1\n" << call << "}\n\n}  // namespace "
      << id << "\n";
  return out.str();
}

// Renders the design's blocks in dataflow order into top.cpp's body and the params.
class PipelineWriter {
 public:
  explicit PipelineWriter(const DataflowDesign& d) : d_(d) {}

  void write(std::map<std::string, std::string>& files, nlohmann::json& design) {
    for (const DesignBlock& b : d_.blocks) block(b);
    nlohmann::json units = nlohmann::json::array();
    for (size_t i = 0; i < d_.plan->units.size(); ++i) {
      const FoldedUnit& fu = d_.plan->units[i];
      units.push_back({{"name", fu.unit.name},
                       {"kind", unit_kind_name(fu.unit.kind)},
                       {"pe", fu.folding.pe},
                       {"simd", fu.folding.simd},
                       {"estimated_cycles", fu.cycles},
                       {"counters", d_.counters[i]}});
    }
    for (const auto& [path, text] : files_) files[path] = text;
    const DesignStream& input = d_.streams[d_.input_stream];
    const DesignStream& output = d_.streams[d_.output_stream];
    design["units"] = units;
    design["converters"] = d_.converters;
    design["widest_ap_int"] = {{"bits", widest_}, {"what", widest_what_}};
    design["input"] = {{"shape", d_.input_shape}, {"bits", input.bits}, {"signed", input.is_signed},
                       {"elements_per_word", input.elems}, {"axis_bits", axi_width(input.width())}};
    design["output"] = {{"value", d_.output_value}, {"shape", d_.output_shape}, {"bits", output.bits},
                        {"signed", output.is_signed}, {"elements_per_word", output.elems},
                        {"axis_bits", axi_width(output.width())}};
    design["interface"] = "ap_ctrl_none; AXI4-Stream in and out (TLAST on each frame's last output word)";

    std::ostringstream top;
    top << "// The dataflow pipeline: one call per unit, streams between them (generated by\n"
           "// spacequant export --format hls; folding and FIFO depths in folding.json).\n"
           "#include \"top.h\"\n\n#include \"sq_hls/axis.h\"\n#include \"sq_hls/sliding_window.h\"\n"
           "#include \"sq_hls/stream_ops.h\"\n\n"
        << includes_.str() << "\nvoid spacequant_top(hls::stream<sq_axis_in>& in, hls::stream<sq_axis_out>& out) {\n"
        << "// Free-running, as FINN's dataflow IPs: no start/done handshake, the streams pace it.\n"
        << "#pragma HLS INTERFACE ap_ctrl_none port=return\n#pragma HLS INTERFACE axis port=in\n"
        << "#pragma HLS INTERFACE axis port=out\n#pragma HLS DATAFLOW\n"
        << decl_.str() << "\n" << body_.str() << "}\n";
    files["top.cpp"] = top.str();

    const auto& in_shape = d_.input_shape;
    const auto& out_shape = d_.output_shape;
    std::ostringstream h;
    h << "// The generated pipeline's interface: NHWC pixel streams, elements packed least\n"
         "// significant first (sq_hls/packing.h).\n#pragma once\n\n";
    if (widest_ > kDefaultMaxApIntWidth)
      h << "// The widest ap_(u)int here has " << widest_ << " bits (" << widest_what_ << "), over ap_int.h's default\n"
        << "// maximum of " << kDefaultMaxApIntWidth << ": must be defined before ap_int.h is included.\n"
        << "#define AP_INT_MAX_W " << widest_ << "\n\n";
    h << "#include <ap_axi_sdata.h>\n#include <ap_int.h>\n#include <hls_stream.h>\n\n"
      << "constexpr unsigned SQ_IN_C = " << in_shape[0] << ", SQ_IN_H = " << in_shape[1] << ", SQ_IN_W = " << in_shape[2]
      << ";\nconstexpr unsigned SQ_IN_BITS = " << input.bits << ", SQ_IN_ELEMS = " << input.elems
      << ", SQ_IN_WIDTH = " << input.width() << ";\nconstexpr bool SQ_IN_SIGNED = " << (input.is_signed ? "true" : "false")
      << ";\nconstexpr unsigned SQ_OUT_C = " << out_shape[0] << ", SQ_OUT_H = " << out_shape[1] << ", SQ_OUT_W = " << out_shape[2]
      << ";\nconstexpr unsigned SQ_OUT_BITS = " << output.bits << ", SQ_OUT_ELEMS = " << output.elems
      << ", SQ_OUT_WIDTH = " << output.width() << ";\nconstexpr bool SQ_OUT_SIGNED = "
      << (output.is_signed ? "true" : "false") << ";\n"
      << "// The AXI4-Stream words: the stream word in the low bits, widened to whole bytes.\n"
      << "constexpr unsigned SQ_IN_AXIS_WIDTH = " << axi_width(input.width()) << ", SQ_OUT_AXIS_WIDTH = "
      << axi_width(output.width()) << ";\ntypedef ap_axiu<SQ_IN_AXIS_WIDTH, 0, 0, 0> sq_axis_in;\n"
      << "typedef ap_axiu<SQ_OUT_AXIS_WIDTH, 0, 0, 0> sq_axis_out;\n\n"
      << "void spacequant_top(hls::stream<sq_axis_in>& in, hls::stream<sq_axis_out>& out);\n";
    files["top.h"] = h.str();
  }

 private:
  const DesignStream& stream(int i) const { return d_.streams[i]; }
  const std::string& var(int i) const { return d_.streams[i].var; }

  // An hls::stream for a block's output; a sized FIFO gets its depth and memory.
  void declare(const DesignStream& s) {
    decl_ << "  hls::stream<ap_uint<" << s.width() << ">> " << s.var << "(\"" << s.var << "\");\n";
    note_width(s.width(), "stream " + s.var);
    if (s.fifo_depth > 0)
      decl_ << "#pragma HLS STREAM variable=" << s.var << " depth=" << s.fifo_depth << "\n"
            << "#pragma HLS BIND_STORAGE variable=" << s.var << " type=fifo impl="
            << (s.fifo_depth > kFifoSrlDepth ? "bram" : "srl") << "\n";
  }

  // A unit with memories: its function in params/<id>.h, called from the top.
  void add_unit(const DesignBlock& b, const std::string& call) {
    const DesignStream& in = stream(b.inputs[0]);
    const DesignStream& out = stream(b.outputs[0]);
    const std::string signature = "hls::stream<ap_uint<" + std::to_string(in.width()) + ">>& in, hls::stream<ap_uint<" +
                                  std::to_string(out.width()) + ">>& out";
    const UnitMemories& m = b.memories;
    if (!m.weight_words.empty()) note_width(m.weight_width, "unit " + b.ident + "'s weight word");
    if (m.thresholds_block_ram) note_width(int64_t(m.levels) * m.threshold_bits, "unit " + b.ident + "'s threshold word");
    files_["params/" + b.ident + ".h"] = unit_header(b.ident, b.comment, signature, b.pe, m, call);
    includes_ << "#include \"params/" << b.ident << ".h\"\n";
    body_ << "  " << b.ident << "::run(" << in.var << ", " << out.var << ");\n";
  }

  // The widest ap_(u)int the design declares: over ap_int.h's default maximum of 1024
  // bits, top.h defines AP_INT_MAX_W; Vitis HLS takes at most 4096.
  void note_width(int64_t width, const std::string& what) {
    SQ_CHECK(width <= kMaxApIntWidth, "HLS: " << what << " needs an ap_uint of " << width << " bits, more than Vitis HLS's "
                                              "maximum of " << kMaxApIntWidth << " (AP_INT_MAX_W); a lower --target-fps "
                                              "folds it narrower");
    if (width > widest_) widest_ = width, widest_what_ = what;
  }

  static std::string element_args(const DesignStream& s) {
    return std::to_string(s.bits) + ", " + (s.is_signed ? "true" : "false");
  }

  void block(const DesignBlock& b) {
    for (int s : b.outputs) declare(stream(s));
    switch (b.kind) {
      case BlockKind::AxisInput: {
        const DesignStream& s = stream(b.outputs[0]);
        note_width(axi_width(s.width()), "the top's input stream");
        body_ << "  sqhls::AxisToStream<" << s.width() << ", " << axi_width(s.width()) << ", " << s.words() << "ull>(in, "
              << s.var << ", \"input.axis\");\n";
        return;
      }
      case BlockKind::AxisOutput: {
        const DesignStream& s = stream(b.inputs[0]);
        body_ << "  sqhls::StreamToAxis<" << s.width() << ", " << axi_width(s.width()) << ", " << s.words() << "ull>("
              << s.var << ", out, \"output.axis\");\n";
        return;
      }
      case BlockKind::WidthConverter: {
        const DesignStream& s = stream(b.inputs[0]);
        const DesignStream& t = stream(b.outputs[0]);
        note_width(std::lcm(s.width(), t.width()), "converter " + b.name + "'s chunk");
        body_ << "  sqhls::StreamingDataWidthConverter<" << s.width() << ", " << t.width() << ", "
              << s.elements_per_frame * s.bits << "ull>(" << s.var << ", " << t.var << ", " << quoted(b.name) << ");\n";
        return;
      }
      case BlockKind::SlidingWindow:
        body_ << "  sqhls::ConvolutionInputGenerator<" << b.kernel << ", " << b.stride << ", " << b.pad << ", " << b.ifm_h
              << ", " << b.ifm_w << ", " << b.ofm_h << ", " << b.ofm_w << ", " << b.channels << ", " << b.simd << ", "
              << stream(b.inputs[0]).bits << ", " << (b.depthwise ? "true" : "false") << ">(" << var(b.inputs[0]) << ", "
              << var(b.outputs[0]) << ", " << quoted(b.name) << ");\n";
        return;
      case BlockKind::MVAU:
      case BlockKind::VVAU: {
        if (stream(b.outputs[0]).var == "s_out") note_width(axi_width(stream(b.outputs[0]).width()), "the top's output stream");
        std::ostringstream call;
        if (b.kind == BlockKind::VVAU)
          call << "  sqhls::VectorVectorActivate<" << b.channels << ", " << b.k2() << ", " << b.pe << ", " << b.simd;
        else
          call << "  sqhls::MatrixVectorActivate<" << b.mw() << ", " << b.out_channels << ", " << b.simd << ", " << b.pe;
        call << ", " << b.pixels << "ull, " << element_args(stream(b.inputs[0])) << ", " << b.weight_bits << ", "
             << (b.bipolar ? "true" : "false") << ", " << (b.dsp ? "true" : "false") << ", " << b.acc_bits << ", "
             << b.out_bits << ", " << b.memories.levels << ", " << b.out_offset
             << ">(in, out, weights, thresholds, increasing, " << quoted(b.name) << ");\n";
        add_unit(b, call.str());
        return;
      }
      case BlockKind::Thresholding: {
        if (stream(b.outputs[0]).var == "s_out") note_width(axi_width(stream(b.outputs[0]).width()), "the top's output stream");
        std::ostringstream call;
        call << "  sqhls::Thresholding<" << b.channels << ", " << b.pe << ", " << b.pixels << "ull, "
             << element_args(stream(b.inputs[0])) << ", " << b.out_bits << ", " << b.memories.levels << ", " << b.out_offset
             << ">(in, out, thresholds, increasing, " << quoted(b.name) << ");\n";
        add_unit(b, call.str());
        return;
      }
      case BlockKind::AddStreams: {
        const DesignStream& a = stream(b.inputs[0]);
        const DesignStream& c = stream(b.inputs[1]);
        if (stream(b.outputs[0]).var == "s_out") note_width(axi_width(stream(b.outputs[0]).width()), "the top's output stream");
        body_ << "  sqhls::AddStreams<" << b.pe << ", " << element_args(a) << ", " << element_args(c) << ", " << b.out_bits
              << ", " << a.words() << "ull>(" << a.var << ", " << c.var << ", " << var(b.outputs[0]) << ", "
              << quoted(b.name) << ");\n";
        return;
      }
      case BlockKind::DuplicateStreams: {
        const DesignStream& s = stream(b.inputs[0]);
        body_ << "  sqhls::DuplicateStreams<" << s.width() << ", " << s.words() << "ull>(" << s.var << ", "
              << var(b.outputs[0]) << ", " << var(b.outputs[1]) << ", " << quoted(b.name) << ");\n";
        return;
      }
    }
  }

  const DataflowDesign& d_;
  int64_t widest_ = 0;
  std::string widest_what_;
  std::ostringstream decl_, body_, includes_;
  std::map<std::string, std::string> files_;  // params/<unit>.h
};

// run_hls.tcl: the Vitis HLS project of the generated sources (without shim/: Vitis has
// its own ap_int.h, hls_stream.h and ap_axi_sdata.h), part and clock from the folding.
std::string vitis_tcl(const FoldingPlan& plan) {
  char period[32];
  std::snprintf(period, sizeof period, "%.4f", 1000.0 / plan.clock_mhz);
  std::ostringstream t;
  t << "# Vitis HLS project of the generated pipeline (spacequant export --format hls).\n"
       "#   vitis_hls -f run_hls.tcl [-tclargs STEP...]     STEP: csim, synth, cosim, export\n"
       "# (default: csim synth export). csim runs csim_main.cpp on build/run/input.bin, the\n"
       "# input codes `spacequant csim` last fed the g++ build, and writes vitis_csim/; it is\n"
       "# skipped when that file is missing. The C++ is C++14, as Vitis HLS documents.\n"
       "set here [file dirname [file normalize [info script]]]\n"
       "set steps [expr {[llength $argv] ? $argv : {csim synth export}}]\n"
       "set cflags \"-std=c++14 -I$here\"\n"
       "open_project -reset spacequant_hls\n"
       "set_top spacequant_top\n"
       "add_files $here/top.cpp -cflags $cflags\n"
       "add_files -tb $here/csim_main.cpp -cflags $cflags\n"
       "open_solution -reset solution1 -flow_target vivado\n"
    << "set_part " << plan.board.part << "\n"
    << "# " << plan.clock_mhz << " MHz\ncreate_clock -period " << period << " -name default\n"
    << "if {[lsearch $steps csim] >= 0} {\n"
       "  set input $here/build/run/input.bin\n"
       "  if {[file exists $input]} {\n"
       "    file mkdir $here/vitis_csim\n"
       "    csim_design -argv \"$input $here/vitis_csim/output.bin $here/vitis_csim/cycles.json\"\n"
       "  } else {\n"
       "    puts \"run_hls.tcl: no $input (run spacequant csim first); csim skipped\"\n"
       "  }\n"
       "}\n"
       "if {[lsearch $steps synth] >= 0} { csynth_design }\n"
       "if {[lsearch $steps cosim] >= 0} { cosim_design -argv \"$here/build/run/input.bin $here/vitis_csim/cosim_output.bin "
       "$here/vitis_csim/cosim_cycles.json\" }\n"
       "if {[lsearch $steps export] >= 0} { export_design -format ip_catalog }\n"
       "exit\n";
  return t.str();
}

}  // namespace

std::map<std::string, std::string> generate_hls(const ExportGraph& g, const FoldingPlan& plan,
                                                const FifoSimulation& fifos) {
  SQ_CHECK(g.streamlined, "HLS: the export graph is not streamlined");
  std::map<std::string, std::string> files;
  for (const auto& [path, text] : hls_library_files()) files[path] = text;
  nlohmann::json design = {{"format", "spacequant.hls/1"},
                           {"clock_mhz", plan.clock_mhz},
                           {"target_fps", plan.target_fps},
                           {"estimated_cycles_per_frame", plan.cycles_per_frame},
                           {"bottleneck", plan.bottleneck}};
  const DataflowDesign d = build_dataflow_design(g, plan, fifos);
  PipelineWriter(d).write(files, design);
  files["design.json"] = design.dump(2) + "\n";
  files["run_hls.tcl"] = vitis_tcl(plan);
  return files;
}

}  // namespace sq
