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

// A C identifier for unit i: "u07_features_3_conv_0_0".
std::string ident(size_t i, const std::string& name) {
  char prefix[32];
  std::snprintf(prefix, sizeof prefix, "u%02zu_", i);
  std::string id = prefix;
  for (char c : name) id += std::isalnum(static_cast<unsigned char>(c)) ? c : '_';
  return id;
}

std::string quoted(const std::string& s) { return "\"" + s + "\""; }

// An AXI4-Stream word holds whole bytes (a DMA's TDATA): the width rounded up to 8.
int64_t axi_width(int64_t bits) { return (bits + 7) / 8 * 8; }

const Node& node_named(const ExportGraph& g, const std::string& name) {
  for (const Node& n : g.nodes)
    if (n.name == name) return n;
  SQ_FAIL("HLS: no node '" << name << "' in the export graph");
}

// The stream word's element type of a value.
struct Elements {
  int bits = 8;
  bool is_signed = false;
};
Elements elements_of(const Value& v) { return {v.type.bits, v.type.is_signed}; }

// One stream as its reader sees it.
struct Stream {
  std::string var;
  int64_t elems = 1;  // elements per word
  Elements type;
  int64_t elements_per_frame = 0;
  int64_t width() const { return elems * type.bits; }
  int64_t words() const { return elements_per_frame / elems; }
};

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

// The hex digits (most significant first, width / 4 rounded up) of a word of `count`
// weights of `bits` each (BIPOLAR: one bit, 1 for +1), element 0 in the low bits.
std::string weight_word(const std::vector<int64_t>& w, int bits, bool bipolar) {
  const int b = bipolar ? 1 : bits;
  const int64_t width = static_cast<int64_t>(w.size()) * b;
  std::vector<uint8_t> nibbles((width + 3) / 4, 0);  // least significant first
  for (size_t i = 0; i < w.size(); ++i) {
    const uint64_t raw = bipolar ? (w[i] > 0 ? 1 : 0) : static_cast<uint64_t>(w[i]) & ((uint64_t(1) << b) - 1);
    for (int k = 0; k < b; ++k)
      if ((raw >> k) & 1) {
        const int64_t bit = static_cast<int64_t>(i) * b + k;
        nibbles[bit / 4] |= static_cast<uint8_t>(1 << (bit % 4));
      }
  }
  std::string digits;
  for (auto it = nibbles.rbegin(); it != nibbles.rend(); ++it) digits += "0123456789abcdef"[*it];
  return digits;
}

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

// The memories of one unit: SIMD-weight words per PE, thresholds per PE, channel fold
// and level, directions per PE and fold.
struct UnitMemories {
  const std::vector<std::string>* weight_words = nullptr;  // [PE][TILES], row-major
  int64_t weight_width = 0, tiles = 0;
  bool block_ram = false;
  bool thresholds_block_ram = false;  // packed [PE][NF] words in block RAM
  const MultiThreshold* thresholds = nullptr;
};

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
  const int tbits = threshold_bits(mt);
  const std::string per_fold = "[" + std::to_string(pe) + "][" + std::to_string(folds) + "]";
  // In block RAM: one word of LEVELS packed thresholds per PE and fold.
  std::vector<std::string> packed;
  if (m.thresholds_block_ram)
    for (int64_t p = 0; p < pe; ++p)
      for (int64_t nf = 0; nf < folds; ++nf) packed.push_back(weight_word(mt.thresholds[nf * pe + p], tbits, false));
  for (const bool synthesis : {true, false}) {
    out << (synthesis ? "#ifdef __SYNTHESIS__\n" : "#else  // C simulation: the same values, loaded once\n");
    if (m.weight_words)
      packed_rom(out, "weights", m.weight_width, "[" + std::to_string(pe) + "][" + std::to_string(m.tiles) + "]",
                 *m.weight_words, m.block_ram ? "bram" : "lutram", synthesis);
    if (m.thresholds_block_ram)
      packed_rom(out, "thresholds", levels * tbits, per_fold, packed, "bram", synthesis);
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

// Walks the folded units in dataflow order and writes top.cpp's body and the params.
class PipelineWriter {
 public:
  PipelineWriter(const ExportGraph& g, const FoldingPlan& plan, const FifoSimulation& fifos) : g_(g), plan_(plan) {
    for (const FifoDepth& f : fifos.fifos) depth_[{f.from, f.to}] = f.depth_words;
    for (const FoldedUnit& fu : plan.units)
      for (const auto& in : fu.unit.inputs) readers_[in].push_back(fu.unit.name);
    const Value& in = g.value(g.input);
    const Node& quant = *g.consumers(g.input).at(0);
    const Value& codes = g.value(quant.output);
    input_ = {"s_in", in.shape[0], elements_of(codes), in.shape[0] * in.shape[1] * in.shape[2]};
    declare_stream(input_.var, input_.width());
    note_width(axi_width(input_.width()), "the top's input stream");
    body_ << "  sqhls::AxisToStream<" << input_.width() << ", " << axi_width(input_.width()) << ", " << input_.words()
          << "ull>(in, s_in, \"input.axis\");\n";
    outputs_["input"] = {input_};
  }

  void write(std::map<std::string, std::string>& files, nlohmann::json& design) {
    SQ_CHECK(!plan_.units.empty(), "HLS: the folding plan has no units");
    nlohmann::json units = nlohmann::json::array();
    for (size_t i = 0; i < plan_.units.size(); ++i) {
      const FoldedUnit& fu = plan_.units[i];
      const std::string id = ident(i, fu.unit.name);
      std::vector<std::string> counters{fu.unit.name};
      unit(fu, id, counters);
      units.push_back({{"name", fu.unit.name},
                       {"kind", unit_kind_name(fu.unit.kind)},
                       {"pe", fu.folding.pe},
                       {"simd", fu.folding.simd},
                       {"estimated_cycles", fu.cycles},
                       {"counters", counters}});
    }
    for (const auto& [path, text] : files_) files[path] = text;
    body_ << "  sqhls::StreamToAxis<" << output_.width() << ", " << axi_width(output_.width()) << ", " << output_.words()
          << "ull>(s_out, out, \"output.axis\");\n";
    design["units"] = units;
    design["converters"] = converters_;
    design["widest_ap_int"] = {{"bits", widest_}, {"what", widest_what_}};
    design["input"] = {{"shape", g_.value(g_.input).shape}, {"bits", input_.type.bits}, {"signed", input_.type.is_signed},
                       {"elements_per_word", input_.elems}, {"axis_bits", axi_width(input_.width())}};
    design["output"] = {{"value", g_.output}, {"shape", g_.value(g_.output).shape}, {"bits", output_.type.bits},
                        {"signed", output_.type.is_signed}, {"elements_per_word", output_.elems},
                        {"axis_bits", axi_width(output_.width())}};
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

    const auto& in_shape = g_.value(g_.input).shape;
    const auto& out_shape = g_.value(g_.output).shape;
    std::ostringstream h;
    h << "// The generated pipeline's interface: NHWC pixel streams, elements packed least\n"
         "// significant first (sq_hls/packing.h).\n#pragma once\n\n";
    if (widest_ > kDefaultMaxApIntWidth)
      h << "// The widest ap_(u)int here has " << widest_ << " bits (" << widest_what_ << "), over ap_int.h's default\n"
        << "// maximum of " << kDefaultMaxApIntWidth << ": must be defined before ap_int.h is included.\n"
        << "#define AP_INT_MAX_W " << widest_ << "\n\n";
    h << "#include <ap_axi_sdata.h>\n#include <ap_int.h>\n#include <hls_stream.h>\n\n"
      << "constexpr unsigned SQ_IN_C = " << in_shape[0] << ", SQ_IN_H = " << in_shape[1] << ", SQ_IN_W = " << in_shape[2]
      << ";\nconstexpr unsigned SQ_IN_BITS = " << input_.type.bits << ", SQ_IN_ELEMS = " << input_.elems
      << ", SQ_IN_WIDTH = " << input_.width() << ";\nconstexpr bool SQ_IN_SIGNED = " << (input_.type.is_signed ? "true" : "false")
      << ";\nconstexpr unsigned SQ_OUT_C = " << out_shape[0] << ", SQ_OUT_H = " << out_shape[1] << ", SQ_OUT_W = " << out_shape[2]
      << ";\nconstexpr unsigned SQ_OUT_BITS = " << output_.type.bits << ", SQ_OUT_ELEMS = " << output_.elems
      << ", SQ_OUT_WIDTH = " << output_.width() << ";\nconstexpr bool SQ_OUT_SIGNED = "
      << (output_.type.is_signed ? "true" : "false") << ";\n"
      << "// The AXI4-Stream words: the stream word in the low bits, widened to whole bytes.\n"
      << "constexpr unsigned SQ_IN_AXIS_WIDTH = " << axi_width(input_.width()) << ", SQ_OUT_AXIS_WIDTH = "
      << axi_width(output_.width()) << ";\ntypedef ap_axiu<SQ_IN_AXIS_WIDTH, 0, 0, 0> sq_axis_in;\n"
      << "typedef ap_axiu<SQ_OUT_AXIS_WIDTH, 0, 0, 0> sq_axis_out;\n\n"
      << "void spacequant_top(hls::stream<sq_axis_in>& in, hls::stream<sq_axis_out>& out);\n";
    files["top.h"] = h.str();
  }

 private:
  // A new stream carrying `value` (pixels x channels), `elems` elements a word.
  Stream declare(const std::string& var, const std::string& value, int64_t elems, int64_t depth) {
    const Value& v = g_.value(value);
    Stream s{var, elems, elements_of(v), v.shape[0] * v.shape[1] * v.shape[2]};
    declare_stream(var, s.width());
    decl_ << "#pragma HLS STREAM variable=" << var << " depth=" << std::max<int64_t>(depth, 2) << "\n"
          << "#pragma HLS BIND_STORAGE variable=" << var << " type=fifo impl=" << (depth > kFifoSrlDepth ? "bram" : "srl")
          << "\n";
    return s;
  }

  // The next unread output stream of `producer`, as `reader` needs it (`elems` a word).
  Stream take(const std::string& producer, const std::string& reader, int64_t elems) {
    auto& outs = outputs_.at(producer);
    const int k = taken_[producer]++;
    SQ_CHECK(k < static_cast<int>(outs.size()), "HLS: unit '" << producer << "' is read more often than it has streams");
    Stream s = outs[k];
    if (s.elems == elems) return s;
    // A width converter between the producer's PE and the reader's SIMD.
    const std::string var = s.var + "_to" + std::to_string(elems);
    const std::string name = producer + "->" + reader + ".dwc";
    Stream t = s;
    t.var = var;
    t.elems = elems;
    declare_stream(var, t.width());
    note_width(std::lcm(s.width(), t.width()), "converter " + name + "'s chunk");
    body_ << "  sqhls::StreamingDataWidthConverter<" << s.width() << ", " << t.width() << ", "
          << s.elements_per_frame * s.type.bits << "ull>(" << s.var << ", " << var << ", " << quoted(name) << ");\n";
    converters_.push_back(name);
    return t;
  }

  // A unit with memories: its function in params/<id>.h, called from the top.
  void add_unit(const std::string& id, const std::string& comment, const Stream& in, const Stream& out, int64_t pe,
                const UnitMemories& mem, const std::string& call) {
    const std::string signature = "hls::stream<ap_uint<" + std::to_string(in.width()) + ">>& in, hls::stream<ap_uint<" +
                                  std::to_string(out.width()) + ">>& out";
    if (mem.weight_words) note_width(mem.weight_width, "unit " + id + "'s weight word");
    if (mem.thresholds_block_ram) {
      const auto& t = mem.thresholds->thresholds;
      note_width(static_cast<int64_t>(t.at(0).size()) * threshold_bits(*mem.thresholds), "unit " + id + "'s threshold word");
    }
    files_["params/" + id + ".h"] = unit_header(id, comment, signature, pe, mem, call);
    includes_ << "#include \"params/" << id << ".h\"\n";
    body_ << "  " << id << "::run(" << in.var << ", " << out.var << ");\n";
  }

  void declare_stream(const std::string& var, int64_t width) {
    decl_ << "  hls::stream<ap_uint<" << width << ">> " << var << "(\"" << var << "\");\n";
    note_width(width, "stream " + var);
  }

  // The widest ap_(u)int the design declares: over ap_int.h's default maximum of 1024
  // bits, top.h defines AP_INT_MAX_W; Vitis HLS takes at most 4096.
  void note_width(int64_t width, const std::string& what) {
    SQ_CHECK(width <= kMaxApIntWidth, "HLS: " << what << " needs an ap_uint of " << width << " bits, more than Vitis HLS's "
                                              "maximum of " << kMaxApIntWidth << " (AP_INT_MAX_W); a lower --target-fps "
                                              "folds it narrower");
    if (width > widest_) widest_ = width, widest_what_ = what;
  }

  int64_t depth(const std::string& from, const std::string& to) const {
    const auto it = depth_.find({from, to});
    return it == depth_.end() ? 2 : it->second;
  }

  // The unit's output stream(s): the top's `out` for the graph's output.
  void produce(const Unit& u, const std::string& id, int64_t elems, int copies) {
    std::vector<Stream> outs;
    const auto& readers = readers_[u.name];
    for (int c = 0; c < copies; ++c) {
      if (u.output == g_.output && copies == 1 && readers.empty()) {
        const Value& v = g_.value(u.output);
        output_ = {"s_out", elems, elements_of(v), v.shape[0] * v.shape[1] * v.shape[2]};
        declare_stream(output_.var, output_.width());
        note_width(axi_width(output_.width()), "the top's output stream");
        outs.push_back(output_);
        continue;
      }
      SQ_CHECK(c < static_cast<int>(readers.size()), "HLS: unit '" << u.name << "' has no reader for stream " << c);
      outs.push_back(declare("s_" + id + (copies > 1 ? "_" + std::to_string(c) : ""), u.output, elems,
                             depth(u.name, readers[c])));
    }
    outputs_[u.name] = outs;
  }

  std::string element_args(const Elements& e) const {
    return std::to_string(e.bits) + ", " + (e.is_signed ? "true" : "false");
  }

  void unit(const FoldedUnit& fu, const std::string& id, std::vector<std::string>& counters) {
    const Unit& u = fu.unit;
    const int64_t pe = fu.folding.pe, simd = fu.folding.simd;
    const Elements out_type = elements_of(g_.value(u.output));
    const int64_t pixels = u.ofm_h * u.ofm_w;
    switch (u.kind) {
      case UnitKind::MVAU:
      case UnitKind::VVAU: {
        const bool vvau = u.kind == UnitKind::VVAU;
        const Node& conv = node_named(g_, u.name);
        const Node& mt = *g_.consumers(conv.output).at(0);
        const ConvSpec& c = conv.conv;
        const bool bipolar = c.weight_type().bipolar;
        const int wbits = bipolar ? 1 : c.weight_bits;
        const int64_t window_elems = input_elements(u, fu.folding);  // the words the sliding window emits
        Stream in = take(u.inputs[0], u.name, window_elems);
        if (u.sliding_window()) {
          const std::string var = "s_" + id + "_window";
          declare_stream(var, in.width());
          body_ << "  sqhls::ConvolutionInputGenerator<" << u.kernel << ", " << u.stride << ", " << u.pad << ", " << u.ifm_h
                << ", " << u.ifm_w << ", " << u.ofm_h << ", " << u.ofm_w << ", " << u.channels << ", " << window_elems << ", "
                << in.type.bits << ", " << (vvau ? "true" : "false") << ">(" << in.var << ", " << var << ", "
                << quoted(u.name + ".swg") << ");\n";
          counters.push_back(u.name + ".swg");
          in.var = var;
        }
        // Weight words: MVAU row oc, column (ky k + kx) C + ic; VVAU channel, kernel position.
        const int64_t k2 = u.kernel * u.kernel;
        const int64_t rows = vvau ? u.channels : u.mh(), cols = vvau ? k2 : u.mw();
        const int64_t lanes = simd, nf = rows / pe, sf = cols / lanes;
        std::vector<std::string> words;
        words.reserve(pe * nf * sf);
        for (int64_t p = 0; p < pe; ++p)
          for (int64_t f = 0; f < nf; ++f)
            for (int64_t s = 0; s < sf; ++s) {
              std::vector<int64_t> w(lanes);
              const int64_t row = f * pe + p;
              for (int64_t l = 0; l < lanes; ++l) {
                const int64_t col = s * lanes + l;
                const int64_t index = vvau ? row * k2 + col : row * c.weights_per_channel() + (col % u.channels) * k2 + col / u.channels;
                w[l] = c.codes.at(index);
              }
              words.push_back(weight_word(w, wbits, bipolar));
            }
        const int levels = static_cast<int>(mt.mt.thresholds.thresholds.at(0).size());
        const IntType acc = g_.value(conv.output).type;
        const int acc_bits = hls_accumulator_bits(acc);
        std::ostringstream comment;
        comment << u.name << ": " << unit_kind_name(u.kind) << " PE " << pe << " SIMD " << simd << ", weights "
                << c.weight_type().name() << " (" << (fu.folding.block_ram ? "block RAM" : "LUTRAM") << "), multiplies in "
                << (fu.folding.dsp ? "DSPs" : "LUTs") << ", accumulator " << acc.name() << ", output "
                << g_.value(u.output).type.name() << " (" << levels << " thresholds per channel)";
        produce(u, id, pe, 1);
        const Stream& out = outputs_[u.name][0];
        std::ostringstream call;
        if (vvau)
          call << "  sqhls::VectorVectorActivate<" << u.channels << ", " << k2 << ", " << pe << ", " << simd;
        else
          call << "  sqhls::MatrixVectorActivate<" << u.mw() << ", " << u.mh() << ", " << simd << ", " << pe;
        call << ", " << pixels << "ull, " << element_args(in.type) << ", " << wbits << ", " << (bipolar ? "true" : "false")
             << ", " << (fu.folding.dsp ? "true" : "false") << ", " << acc_bits << ", " << out_type.bits << ", " << levels
             << ", " << mt.mt.thresholds.out_offset << ">(in, out, weights, thresholds, increasing, " << quoted(u.name)
             << ");\n";
        UnitMemories mem;
        mem.weight_words = &words;
        mem.weight_width = lanes * wbits;
        mem.tiles = nf * sf;
        mem.block_ram = fu.folding.block_ram;
        mem.thresholds_block_ram = fu.folding.thresholds_block_ram;
        mem.thresholds = &mt.mt.thresholds;
        add_unit(id, comment.str(), in, out, pe, mem, call.str());
        return;
      }
      case UnitKind::Thresholding: {
        const Node& mt = node_named(g_, u.name);
        const Stream in = take(u.inputs[0], u.name, pe);
        const int levels = static_cast<int>(mt.mt.thresholds.thresholds.at(0).size());
        produce(u, id, pe, 1);
        std::ostringstream call;
        call << "  sqhls::Thresholding<" << u.channels << ", " << pe << ", " << u.ifm_h * u.ifm_w << "ull, "
             << element_args(in.type) << ", " << out_type.bits << ", " << levels << ", " << mt.mt.thresholds.out_offset
             << ">(in, out, thresholds, increasing, " << quoted(u.name) << ");\n";
        UnitMemories mem;
        mem.thresholds = &mt.mt.thresholds;
        mem.thresholds_block_ram = fu.folding.thresholds_block_ram;
        add_unit(id, u.name + ": Thresholding PE " + std::to_string(pe), in, outputs_[u.name][0], pe, mem, call.str());
        return;
      }
      case UnitKind::AddStreams: {
        const Stream a = take(u.inputs[0], u.name, pe);
        const Stream b = take(u.inputs[1], u.name, pe);
        produce(u, id, pe, 1);
        body_ << "  sqhls::AddStreams<" << pe << ", " << element_args(a.type) << ", " << element_args(b.type) << ", "
              << out_type.bits << ", " << a.words() << "ull>(" << a.var << ", " << b.var << ", "
              << outputs_[u.name][0].var << ", " << quoted(u.name) << ");\n";
        return;
      }
      case UnitKind::DuplicateStreams: {
        const Stream in = take(u.inputs[0], u.name, pe);
        produce(u, id, pe, 2);
        body_ << "  sqhls::DuplicateStreams<" << in.width() << ", " << in.words() << "ull>(" << in.var << ", "
              << outputs_[u.name][0].var << ", " << outputs_[u.name][1].var << ", " << quoted(u.name) << ");\n";
        return;
      }
    }
  }

  const ExportGraph& g_;
  const FoldingPlan& plan_;
  std::map<std::pair<std::string, std::string>, int64_t> depth_;
  std::map<std::string, std::vector<std::string>> readers_;  // unit -> its readers, in order
  std::map<std::string, std::vector<Stream>> outputs_;
  std::map<std::string, int> taken_;
  Stream input_, output_;
  std::vector<std::string> converters_;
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
  PipelineWriter(g, plan, fifos).write(files, design);
  files["design.json"] = design.dump(2) + "\n";
  files["run_hls.tcl"] = vitis_tcl(plan);
  return files;
}

}  // namespace sq
