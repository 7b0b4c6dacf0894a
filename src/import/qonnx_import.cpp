#include "import/qonnx_import.h"

#include <torch/torch.h>

#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "export/ir/from_model.h"
#include "import/onnx_graph.h"
#include "models/layer_table.h"
#include "quant/module_index.h"
#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"
#include "util/error.h"

namespace sq {

namespace {

// The batch norm epsilon of spacequant's model (torch's default, as Brevitas').
constexpr double kModelEps = 1e-5;

// MobileNetV2 width multipliers tried, the usual ones first.
std::vector<double> candidate_widths() {
  std::vector<double> w{1.0, 0.75, 0.5, 0.35, 0.25, 1.25, 1.3, 1.4, 1.5, 2.0};
  for (int i = 1; i <= 40; ++i) w.push_back(i / 20.0);  // 0.05 steps, each the nearest double
  return w;
}

// What the importer read at one place the model quantizes an activation.
struct ActQuant {
  const OnnxNode* node = nullptr;
  double scale = 0;
  int bits = 0;
  bool is_signed = false;
};

// One conv: its float weights, the weight quantizer's per-channel scales and bits, and
// its bias when batch norm was folded into it.
struct ConvWeights {
  const OnnxNode* conv = nullptr;
  const OnnxNode* quant = nullptr;
  std::vector<int64_t> dims;
  std::vector<float> weights, scales, bias;
  int bits = 0;
};

struct BatchNorm {
  const OnnxNode* node = nullptr;  // nullptr: none in the graph
  std::vector<float> gamma, beta, mean, var;
};

struct Heads {
  const OnnxNode* pos = nullptr;
  const OnnxNode* ori = nullptr;
  std::vector<float> pos_w, pos_b, ori_w, ori_b;  // weights [out, in]
  int64_t pos_out = 0, ori_out = 0, in = 0;
};

std::vector<float> floats(const OnnxTensor& t) { return {t.values.begin(), t.values.end()}; }

// QONNX's custom ops live in qonnx's (or FINN's, Brevitas') domain, the others in ONNX's.
bool in_expected_domain(const OnnxNode& n) {
  if (n.op_type == "Quant" || n.op_type == "BipolarQuant")
    return n.domain == "qonnx.custom_op.general" || n.domain == "finn.custom_op.general" || n.domain == "onnx.brevitas";
  return n.domain.empty() || n.domain == "ai.onnx";
}

bool is_op(const OnnxNode* n, const char* op) { return n != nullptr && n->op_type == op && in_expected_domain(*n); }

// Every value finite (and, `positive`, above 0), else an error naming `who` and `what`.
void check_finite(const std::vector<float>& v, const std::string& who, const std::string& what, bool positive = false) {
  for (size_t i = 0; i < v.size(); ++i)
    SQ_CHECK(std::isfinite(v[i]) && (!positive || v[i] > 0),
             who << ": " << what << " [" << i << "] is " << v[i] << "; allowed: finite" << (positive ? ", above 0" : ""));
}

// Reads a QONNX graph against the expected export graph of a spacequant model
// (export/ir/from_model.h): node by node, the ONNX nodes that compute the same thing.
class Matcher {
 public:
  Matcher(const OnnxGraph& g) : g_(g) {}

  // The image input and its size.
  std::string image_input(int64_t& h, int64_t& w) const {
    SQ_CHECK(g_.inputs().size() == 1, where() << "the graph has " << g_.inputs().size()
                                              << " non-constant inputs; a Mobile-URSONet graph has one (the image)");
    const std::string in = g_.inputs()[0];
    const auto& dims = g_.input_dims(in);
    SQ_CHECK(dims.size() == 4 && dims[1] == 3 && dims[2] > 0 && dims[3] > 0,
             where() << "input '" << in << "' must be [batch, 3, H, W] with a fixed H and W (got " << dims_text(dims)
                     << ")");
    h = dims[2];
    w = dims[3];
    return in;
  }

  // The weight shapes of the graph's convolutions, in graph order.
  std::vector<std::vector<int64_t>> conv_weight_dims() const {
    std::vector<std::vector<int64_t>> out;
    for (const OnnxNode& n : g_.nodes())
      if (n.op_type == "Conv" && n.inputs.size() >= 2) out.push_back(weight_source(n).dims);
    return out;
  }

  void match(const ExportGraph& expected, const std::string& input) {
    at_[expected.input] = g_.resolve(input);
    for (const Node& n : expected.nodes) {
      switch (n.op) {
        case OpType::Quant: match_quant(n); break;
        case OpType::Conv: match_conv(n); break;
        case OpType::BatchNorm: match_batch_norm(n); break;
        case OpType::Add: match_add(n); break;
        case OpType::MultiThreshold: SQ_FAIL("import: the expected graph is streamlined");
      }
    }
    backbone_output_ = at_.at(expected.output);
    match_heads();
    for (const OnnxNode& n : g_.nodes())
      SQ_CHECK(used_.count(n.index), where() << n.describe() << " is not part of the Mobile-URSONet graph spacequant "
                                                 "imports (docs/import.md lists what is accepted)");
  }

  const std::map<std::string, ActQuant>& quants() const { return quants_; }
  const std::map<std::string, ConvWeights>& convs() const { return convs_; }
  const std::map<std::string, BatchNorm>& batch_norms() const { return bns_; }
  const Heads& heads() const { return heads_; }
  bool has_heads() const { return heads_.pos != nullptr; }

 private:
  std::string where() const { return "'" + g_.where() + "': "; }
  static std::string dims_text(const std::vector<int64_t>& d) {
    std::ostringstream s;
    s << "[";
    for (size_t i = 0; i < d.size(); ++i) s << (i ? ", " : "") << d[i];
    return s.str() + "]";
  }

  void use(const OnnxNode* n) { used_.insert(n->index); }

  // The one consumer of `tensor` among `ops`, or an error naming what is there instead.
  const OnnxNode* consumer(const std::string& tensor, const std::set<std::string>& ops, const std::string& wanted) const {
    const OnnxNode* found = nullptr;
    std::string others;
    for (const OnnxNode* c : g_.consumers(tensor)) {
      if (ops.count(c->op_type) && g_.resolve(c->inputs[0]) == g_.resolve(tensor)) {
        SQ_CHECK(in_expected_domain(*c), where() << c->describe() << " is in domain '" << c->domain
                                                 << "'; allowed: ONNX's, or qonnx.custom_op.general for Quant");
        SQ_CHECK(found == nullptr, where() << "tensor '" << tensor << "' feeds two candidates for " << wanted << ": "
                                           << found->describe() << " and " << c->describe());
        found = c;
      } else {
        others += (others.empty() ? "" : ", ") + c->describe();
      }
    }
    SQ_CHECK(found != nullptr, where() << "expected " << wanted << " reading tensor '" << tensor << "'; found "
                                       << (others.empty() ? std::string("nothing") : others));
    return found;
  }

  double scalar(const OnnxNode& n, size_t input, const std::string& what) const {
    SQ_CHECK(n.inputs.size() > input, where() << n.describe() << " has no " << what << " input");
    const OnnxTensor& t = g_.constant(n.inputs[input], n.describe());
    SQ_CHECK(t.numel() == 1, where() << n.describe() << ": " << what << " must be one value (got " << t.numel() << ")");
    return t.values[0];
  }

  void check_quant_common(const OnnxNode& q) const {
    SQ_CHECK(q.inputs.size() == 4, where() << q.describe() << " has " << q.inputs.size()
                                           << " inputs; a Quant has x, scale, zeropt, bitwidth");
    const std::string rounding = q.attr_string("rounding_mode", "ROUND");
    SQ_CHECK(rounding == "ROUND", where() << q.describe() << ": rounding_mode '" << rounding
                                          << "'; allowed: ROUND (round half to even)");
    const OnnxTensor& zp = g_.constant(q.inputs[2], q.describe());
    for (double z : zp.values)
      SQ_CHECK(z == 0, where() << q.describe() << ": zero point " << z
                               << "; allowed: 0 (spacequant's quantizers are symmetric)");
  }

  static int integer_bits(double b, const std::string& who, int lo, int hi, const std::string& where) {
    SQ_CHECK(b == std::floor(b) && b >= lo && b <= hi,
             where << who << ": bit width " << b << "; allowed: an integer in " << lo << ".." << hi);
    return static_cast<int>(b);
  }

  // An activation quantizer: [Relu | Clip(0, max)] -> Quant on `from`.
  void match_quant(const Node& n) {
    const std::string from = at_.at(n.inputs[0]);
    const std::string wanted = "the quantizer '" + n.name + "' (Relu, Clip or Quant)";
    const OnnxNode* first = consumer(from, {"Quant", "Relu", "Clip"}, wanted);
    const OnnxNode* pre = nullptr;
    const OnnxNode* q = first;
    if (first->op_type != "Quant") {
      pre = first;
      q = consumer(first->outputs[0], {"Quant"}, "the quantizer '" + n.name + "' (Quant) after " + first->describe());
    }
    check_quant_common(*q);
    ActQuant a;
    a.node = q;
    const OnnxTensor& scale = g_.constant(q->inputs[1], q->describe());
    SQ_CHECK(scale.numel() == 1, where() << q->describe() << ": a scale of " << scale.numel()
                                         << " values; spacequant's activation quantizers are per tensor (one scale)");
    a.scale = scale.values[0];
    SQ_CHECK(a.scale > 0 && std::isfinite(a.scale), where() << q->describe() << ": scale " << a.scale
                                                            << " must be finite and above 0");
    a.bits = integer_bits(scalar(*q, 3, "bitwidth"), q->describe(), 2, 8, where());
    a.is_signed = q->attr_int("signed", 1) != 0;
    SQ_CHECK(q->attr_int("narrow", 0) == 0, where() << q->describe()
                                                    << ": narrow range; activations are full range (narrow=0)");
    SQ_CHECK(a.is_signed == n.quant.is_signed,
             where() << q->describe() << " is " << (a.is_signed ? "signed" : "unsigned") << "; at '" << n.name
                     << "' spacequant's model quantizes " << (n.quant.is_signed ? "signed (the residual path)"
                                                                              : "unsigned (after a ReLU)"));
    if (pre) {
      SQ_CHECK(!a.is_signed, where() << pre->describe() << " before the signed " << q->describe()
                                     << ": a ReLU can only precede an unsigned quantizer");
      if (pre->op_type == "Clip") check_clip(*pre, a);
      use(pre);
    }
    use(q);
    const std::string proj = ".proj";
    if (n.name.size() > proj.size() && n.name.compare(n.name.size() - proj.size(), proj.size(), proj) == 0) {
      // The shared quantizer's second use: the same scale and bits as its first.
      const ActQuant& shared = quants_.at(n.name.substr(0, n.name.size() - proj.size()));
      SQ_CHECK(shared.scale == a.scale && shared.bits == a.bits,
               where() << "the residual Add's inputs " << shared.node->describe() << " and " << q->describe()
                       << " are quantized differently (scale " << shared.scale << " / " << a.scale << ", bits "
                       << shared.bits << " / " << a.bits << "); spacequant adds codes on one shared scale");
    } else {
      quants_[n.name] = a;
    }
    at_[n.name] = g_.resolve(q->outputs[0]);
  }

  // Clip(0, max) before an unsigned quantizer is what it already does when max is at or
  // above the quantizer's top (scale * (2^bits - 1)): ReLU6 before a 4-bit quantizer.
  void check_clip(const OnnxNode& clip, const ActQuant& a) const {
    double lo = clip.attr_float("min", -INFINITY), hi = clip.attr_float("max", INFINITY);
    if (clip.inputs.size() > 1 && !clip.inputs[1].empty()) lo = scalar(clip, 1, "min");
    if (clip.inputs.size() > 2 && !clip.inputs[2].empty()) hi = scalar(clip, 2, "max");
    const double top = a.scale * ((1 << a.bits) - 1);
    SQ_CHECK(lo == 0 && hi >= top, where() << clip.describe() << " clips to [" << lo << ", " << hi << "] before "
                                           << a.node->describe() << ", whose range is [0, " << top
                                           << "]; allowed: min 0 and max at or above the quantizer's top");
  }

  // The float weights and their quantizer of a Conv.
  ConvWeights weight_source(const OnnxNode& conv) const {
    ConvWeights c;
    c.conv = &conv;
    SQ_CHECK(conv.inputs.size() >= 2, where() << conv.describe() << " has no weight input");
    const OnnxNode* q = g_.producer(conv.inputs[1]);
    SQ_CHECK(is_op(q, "Quant") || is_op(q, "BipolarQuant"),
             where() << conv.describe() << ": its weights '" << conv.inputs[1]
                     << "' do not come from a Quant or BipolarQuant node (spacequant imports quantized convolutions)");
    c.quant = q;
    SQ_CHECK(!q->inputs.empty(), where() << q->describe() << " has no input");
    const OnnxTensor& w = g_.constant(q->inputs[0], q->describe());
    c.dims = w.dims;
    c.weights = floats(w);
    return c;
  }

  void match_conv(const Node& n) {
    const std::string from = at_.at(n.inputs[0]);
    const OnnxNode* conv = consumer(from, {"Conv"}, "the convolution '" + n.name + "'");
    ConvWeights c = weight_source(*conv);
    const OnnxNode& q = *c.quant;
    const ConvSpec& want = n.conv;
    const std::vector<int64_t> dims{want.out_channels, want.in_per_group, want.kernel, want.kernel};
    SQ_CHECK(c.dims == dims, where() << conv->describe() << ": weights " << dims_text(c.dims) << "; the layer '"
                                     << n.name << "' has " << dims_text(dims));
    SQ_CHECK(conv->attr_int("group", 1) == want.groups,
             where() << conv->describe() << ": group " << conv->attr_int("group", 1) << "; '" << n.name << "' has "
                     << want.groups);
    const std::vector<int64_t> strides = conv->attr_ints("strides", {1, 1});
    const std::vector<int64_t> pads = conv->attr_ints("pads", {0, 0, 0, 0});
    const std::vector<int64_t> dilations = conv->attr_ints("dilations", {1, 1});
    const std::vector<int64_t> want_strides(2, want.stride), want_pads(4, want.pad), no_dilation(2, 1);
    const bool same_window = strides == want_strides && pads == want_pads && dilations == no_dilation &&
                             conv->attr_string("auto_pad", "NOTSET") == "NOTSET";
    SQ_CHECK(same_window,
             where() << conv->describe() << ": strides " << dims_text(strides) << ", pads " << dims_text(pads)
                     << ", dilations " << dims_text(dilations) << "; '" << n.name << "' has stride " << want.stride
                     << ", padding " << want.pad << ", no dilation");
    const int64_t oc = want.out_channels;
    if (q.op_type == "BipolarQuant") {
      SQ_CHECK(q.inputs.size() == 2, where() << q.describe() << " has " << q.inputs.size()
                                             << " inputs; a BipolarQuant has x and scale");
      c.bits = 1;
    } else {
      check_quant_common(q);
      c.bits = integer_bits(scalar(q, 3, "bitwidth"), q.describe(), 2, 8, where());
      SQ_CHECK(q.attr_int("signed", 1) == 1 && q.attr_int("narrow", 0) == 1,
               where() << q.describe() << ": signed=" << q.attr_int("signed", 1) << ", narrow="
                       << q.attr_int("narrow", 0)
                       << "; spacequant's weights are signed and narrow range (signed=1, narrow=1)");
    }
    const OnnxTensor& s = g_.constant(q.inputs[1], q.describe());
    bool all_ones = true;
    for (int64_t d : s.dims) all_ones = all_ones && d == 1;
    SQ_CHECK((s.numel() == 1 && all_ones) || s.dims == std::vector<int64_t>({oc, 1, 1, 1}),
             where() << q.describe() << ": a scale of shape " << dims_text(s.dims) << "; allowed: one value or one per "
                     << "output channel ([" << oc << ", 1, 1, 1])");
    for (int64_t i = 0; i < oc; ++i) c.scales.push_back(static_cast<float>(s.values[s.numel() == 1 ? 0 : i]));
    for (float v : c.scales)
      SQ_CHECK(v > 0 && std::isfinite(v), where() << q.describe() << ": scale " << v << " must be finite and above 0");
    if (conv->inputs.size() > 2 && !conv->inputs[2].empty()) {
      const OnnxTensor& b = g_.constant(conv->inputs[2], conv->describe());
      SQ_CHECK(b.numel() == oc, where() << conv->describe() << ": a bias of " << b.numel() << " values for " << oc
                                        << " channels");
      c.bias = floats(b);
      check_finite(c.bias, where() + conv->describe(), "bias");
    }
    check_finite(c.weights, where() + q.describe(), "weight");
    use(conv);
    use(&q);
    convs_[n.name] = c;
    at_[n.name] = g_.resolve(conv->outputs[0]);
  }

  void match_batch_norm(const Node& n) {
    const std::string from = at_.at(n.inputs[0]);
    BatchNorm bn;
    for (const OnnxNode* c : g_.consumers(from))
      if (c->op_type == "BatchNormalization") bn.node = c;
    if (bn.node == nullptr) {  // folded into the conv (its bias) or absent
      bns_[n.name] = bn;
      at_[n.name] = from;
      return;
    }
    const OnnxNode& b = *bn.node;
    SQ_CHECK(b.inputs.size() == 5, where() << b.describe() << " has " << b.inputs.size() << " inputs; expected 5");
    std::vector<float>* fields[] = {&bn.gamma, &bn.beta, &bn.mean, &bn.var};
    for (int i = 0; i < 4; ++i) {
      const OnnxTensor& t = g_.constant(b.inputs[i + 1], b.describe());
      SQ_CHECK(t.numel() == static_cast<int64_t>(n.bn.gamma.size()),
               where() << b.describe() << ": " << t.numel() << " values for " << n.bn.gamma.size() << " channels");
      *fields[i] = floats(t);
      check_finite(*fields[i], where() + b.describe(), "input " + std::to_string(i + 1));
    }
    for (size_t i = 0; i < bn.var.size(); ++i)
      SQ_CHECK(bn.var[i] >= 0, where() << b.describe() << ": variance [" << i << "] is " << bn.var[i]
                                       << "; allowed: 0 or more");
    SQ_CHECK(b.attr_int("training_mode", 0) == 0 && b.outputs.size() == 1,
             where() << b.describe() << ": a training-mode batch norm (batch statistics); allowed: inference "
                                        "mode with one output");
    const double eps = b.attr_float("epsilon", kModelEps);
    SQ_CHECK(static_cast<float>(eps) == static_cast<float>(kModelEps),
             where() << b.describe() << ": epsilon " << eps << "; spacequant's batch norm has epsilon 1e-5");
    use(&b);
    bns_[n.name] = bn;
    at_[n.name] = g_.resolve(b.outputs[0]);
  }

  void match_add(const Node& n) {
    const std::string a = at_.at(n.inputs[0]), b = at_.at(n.inputs[1]);
    const OnnxNode* add = nullptr;
    for (const OnnxNode* c : g_.consumers(a))
      if (c->op_type == "Add" && c->inputs.size() == 2) {
        const std::string x = g_.resolve(c->inputs[0]), y = g_.resolve(c->inputs[1]);
        if ((x == a && y == b) || (x == b && y == a)) add = c;
      }
    SQ_CHECK(add != nullptr, where() << "expected the residual Add '" << n.name << "' of tensors '" << a << "' and '"
                                     << b << "'; the graph has none");
    use(add);
    at_[n.name] = g_.resolve(add->outputs[0]);
  }

  // GlobalAveragePool -> Flatten (or Reshape) -> Gemm x2; none at all: a backbone-only graph.
  void match_heads() {
    const auto readers = g_.consumers(backbone_output_);
    if (readers.empty()) return;
    const OnnxNode* pool = consumer(backbone_output_, {"GlobalAveragePool"}, "the heads' GlobalAveragePool");
    use(pool);
    const OnnxNode* flat = consumer(pool->outputs[0], {"Flatten", "Reshape"}, "the heads' Flatten");
    use(flat);
    if (flat->op_type == "Flatten") {
      SQ_CHECK(flat->attr_int("axis", 1) == 1, where() << flat->describe() << ": axis must be 1");
    } else {  // Reshape to [batch, C]: [-1 | 0 | N, C | -1]
      SQ_CHECK(flat->inputs.size() == 2 && flat->attr_int("allowzero", 0) == 0,
               where() << flat->describe() << ": a Reshape needs a shape input (and allowzero 0)");
      const OnnxTensor& shape = g_.constant(flat->inputs[1], flat->describe());
      const bool to_rows = shape.numel() == 2 && shape.values[0] >= -1 && shape.values[1] != 0 &&
                           (shape.values[0] != -1 || shape.values[1] != -1);
      SQ_CHECK(to_rows, where() << flat->describe() << ": the shape must make one row of features per image");
      reshape_ = &shape;
    }
    for (const OnnxNode* gemm : g_.consumers(flat->outputs[0])) {
      SQ_CHECK(gemm->op_type == "Gemm", where() << "after " << flat->describe() << " expected the heads' Gemm nodes; found "
                                                << gemm->describe());
      SQ_CHECK(gemm->attr_int("transA", 0) == 0 && gemm->attr_float("alpha", 1) == 1 && gemm->attr_float("beta", 1) == 1,
               where() << gemm->describe() << ": transA, alpha and beta must be 0, 1, 1");
      SQ_CHECK(gemm->inputs.size() == 3, where() << gemm->describe() << ": a head needs a bias");
      const OnnxTensor& w = g_.constant(gemm->inputs[1], gemm->describe());
      const OnnxTensor& b = g_.constant(gemm->inputs[2], gemm->describe());
      SQ_CHECK(w.dims.size() == 2, where() << gemm->describe() << ": weights must be a matrix");
      const bool trans = gemm->attr_int("transB", 0) != 0;
      const int64_t out = trans ? w.dims[0] : w.dims[1], in = trans ? w.dims[1] : w.dims[0];
      SQ_CHECK(b.numel() == out, where() << gemm->describe() << ": a bias of " << b.numel() << " for " << out << " outputs");
      std::vector<float> weight(out * in);  // [out, in]
      for (int64_t o = 0; o < out; ++o)
        for (int64_t i = 0; i < in; ++i) weight[o * in + i] = static_cast<float>(w.values[trans ? o * in + i : i * out + o]);
      if (reshape_ && reshape_->values[1] != -1)
        SQ_CHECK(reshape_->values[1] == in, where() << flat->describe() << " makes rows of " << reshape_->values[1]
                                                    << " features; the heads read " << in);
      const bool pos = out == 3;
      SQ_CHECK(!(pos ? heads_.pos : heads_.ori), where() << "two " << (pos ? "position" : "orientation")
                                                         << " heads: " << gemm->describe());
      (pos ? heads_.pos : heads_.ori) = gemm;
      (pos ? heads_.pos_w : heads_.ori_w) = weight;
      (pos ? heads_.pos_b : heads_.ori_b) = floats(b);
      (pos ? heads_.pos_out : heads_.ori_out) = out;
      heads_.in = in;
      use(gemm);
    }
    SQ_CHECK(heads_.pos && heads_.ori, where() << "the heads need a position Gemm (3 outputs) and an orientation Gemm "
                                                  "(N^3 outputs); found "
                                               << (heads_.pos ? "only the position head" : "no position head"));
  }

  const OnnxGraph& g_;
  std::map<std::string, std::string> at_;  // expected value -> ONNX tensor
  std::set<int> used_;
  std::map<std::string, ActQuant> quants_;
  std::map<std::string, ConvWeights> convs_;
  std::map<std::string, BatchNorm> bns_;
  Heads heads_;
  const OnnxTensor* reshape_ = nullptr;  // the heads' Reshape shape, when a Reshape flattens
  std::string backbone_output_;
};

// The first width whose layer table has exactly the graph's convolutions.
double infer_width(const std::vector<std::vector<int64_t>>& convs, ModelConfig mc, const std::string& where) {
  for (double w : candidate_widths()) {
    mc.width_mult = w;
    const LayerTable t = LayerTable::build(mc);
    if (t.layers().size() != convs.size()) continue;
    bool same = true;
    for (const LayerInfo& l : t.layers())
      same = same && convs[l.index] == std::vector<int64_t>{l.cout, l.cin / l.groups, l.k, l.k};
    if (same) return w;
  }
  SQ_FAIL("'" << where << "': its " << convs.size() << " convolutions are not a Mobile-URSONet (MobileNetV2) backbone "
              << "at any width multiplier (0.05..2.0): the backbone has 52 in a fixed order");
}

// The float32 batch norm variance whose 1 / sqrt(var + eps) is nearest to 1: the identity
// batch norm of a conv whose batch norm was folded (its bias is the batch norm's beta).
float identity_variance() {
  float best = 1.0f, v = std::nextafter(static_cast<float>(1 - kModelEps), 0.0f);
  double err = 1e300;
  for (int i = 0; i < 5; ++i, v = std::nextafter(v, 2.0f)) {
    const double e = std::abs(1.0 / std::sqrt(static_cast<double>(v) + kModelEps) - 1.0);
    if (e < err) {
      err = e;
      best = v;
    }
  }
  return best;
}

// The bit-width config of what the graph quantizes: the input quantizer's bits, every
// layer's weight bits and its activation quantizer's, one bit width for the residual
// path (spacequant's shared quantizers), weight scales learned (the graph's own).
BitWidthConfig config_of(const Matcher& m, const LayerTable& table, const std::string& where) {
  nlohmann::json j = {{"format", BitWidthConfig::kFormat}, {"weight_scale", "learned"}};
  const ActQuant& input = m.quants().at(table.at(0).name + ".input_quant");
  j["input_bits"] = input.bits;
  int shared = 0;
  std::string shared_from;
  for (const auto& [name, q] : m.quants()) {
    if (!q.is_signed) continue;
    SQ_CHECK(shared == 0 || shared == q.bits, "'" << where << "': the residual path's quantizers " << shared_from << " ("
                                                  << shared << " bits) and " << q.node->describe() << " (" << q.bits
                                                  << " bits) differ; spacequant gives them one bit width");
    shared = q.bits;
    shared_from = q.node->describe();
  }
  j["shared_act_bits"] = shared;
  nlohmann::json layers = nlohmann::json::object();
  for (const LayerInfo& l : table.layers()) {
    const ConvWeights& c = m.convs().at(l.name);
    const auto act = m.quants().find(act_quant_name(l));
    layers[l.name] = {{"weight_bits", c.bits},
                      {"act_bits", l.role == LayerRole::Project || act == m.quants().end() ? shared : act->second.bits}};
  }
  j["layers"] = layers;
  return BitWidthConfig::from_json(j, table, where);
}

template <typename T>
void fill(torch::Tensor t, const std::vector<T>& values, const std::string& what) {
  SQ_CHECK(t.numel() == static_cast<int64_t>(values.size()),
           "import: '" << what << "' has " << t.numel() << " values, the graph " << values.size());
  std::vector<float> f(values.begin(), values.end());
  t.copy_(torch::from_blob(f.data(), t.sizes(), torch::kFloat32).to(t.dtype()));
}

}  // namespace

QonnxImport import_qonnx(const std::string& path, const QonnxImportOptions& options) {
  const OnnxGraph g = OnnxGraph::read(path);
  Matcher m(g);
  ModelConfig mc;
  int64_t h = 0, w = 0;
  const std::string input = m.image_input(h, w);
  mc.image_h = static_cast<int>(h);
  mc.image_w = static_cast<int>(w);
  mc.width_mult = infer_width(m.conv_weight_dims(), mc, path);

  // The expected graph's shape does not depend on the bits: match against an int8 model's.
  const LayerTable table = LayerTable::build(mc);
  {
    MobileURSONet probe = make_ursonet(mc, BitWidthConfig::preset("int8", table));
    m.match(build_export_graph(*probe), input);
  }
  QonnxImport out;
  LoadedCheckpoint heads_from;
  SQ_CHECK(options.heads.empty() || !options.allow_missing_heads, "--heads and --backbone-only exclude each other");
  if (m.has_heads()) {
    SQ_CHECK(options.heads.empty() && !options.allow_missing_heads,
             "'" << path << "' has its heads (" << m.heads().pos->describe() << ", " << m.heads().ori->describe()
                 << "): --heads and --backbone-only are for a graph without them");
    const int64_t n = std::llround(std::cbrt(static_cast<double>(m.heads().ori_out)));
    SQ_CHECK(n >= 2 && n * n * n == m.heads().ori_out,
             "'" << path << "': " << m.heads().ori->describe() << " has " << m.heads().ori_out
                 << " outputs, not N^3 orientation bins");
    mc.ori_bins = static_cast<int>(n);
  } else if (!options.heads.empty()) {
    heads_from = load_checkpoint(options.heads);
    mc.ori_bins = heads_from.meta.model.ori_bins;
    SQ_CHECK(heads_from.meta.model.width_mult == mc.width_mult,
             "--heads '" << options.heads << "' has width " << heads_from.meta.model.width_mult << "; the graph's is "
                         << mc.width_mult);
  } else {
    SQ_CHECK(options.allow_missing_heads,
             "'" << path << "' has no heads (the graph ends at the backbone): pass --heads CKPT to take a "
                 << "checkpoint's position and orientation heads, or --backbone-only to keep them at their "
                 << "initialization (then only the integer backends' codes mean anything)");
  }
  validate_model_config(mc, path);
  const BitWidthConfig bits = config_of(m, table, path);
  out.model = make_ursonet(mc, bits);
  MobileURSONetImpl& model = *out.model;
  model.eval();

  torch::NoGradGuard no_grad;
  ModuleIndex idx(model);
  const float var1 = identity_variance();
  int folded = 0, separate = 0;
  for (const LayerInfo& l : table.layers()) {
    const ConvWeights& c = m.convs().at(l.name);
    auto& conv = idx.get<QuantConv2dImpl>(l.name);
    fill(conv.weight, c.weights, l.name + ".weight");
    if (c.bits >= 2) {
      const auto params = conv.weight_quant->named_parameters(false);
      const torch::Tensor* learned = params.find("scale");
      SQ_CHECK(learned != nullptr, "import: '" << l.name << "' has no learned weight scale");
      fill(*learned, c.scales, l.name + ".weight_quant.scale");
    }
    const BatchNorm& b = m.batch_norms().at(l.bn_name);
    auto& bn = idx.get<SyncableBatchNorm2dImpl>(l.bn_name);
    const size_t oc = c.scales.size();
    if (b.node) {
      ++separate;
      std::vector<float> mean = b.mean;
      if (!c.bias.empty())  // a conv bias before the batch norm moves into its mean, where exact
        for (size_t i = 0; i < oc; ++i) {
          const double exact = static_cast<double>(mean[i]) - c.bias[i];
          SQ_CHECK(static_cast<double>(static_cast<float>(exact)) == exact,
                   "'" << path << "': " << c.conv->describe() << " has a bias before " << b.node->describe()
                       << ", and running_mean - bias of channel " << i << " is not a float32; fold the bias into "
                       << "the batch norm's mean (or drop the batch norm) before import");
          mean[i] = static_cast<float>(exact);
        }
      fill(bn.weight, b.gamma, l.bn_name + ".weight");
      fill(bn.bias, b.beta, l.bn_name + ".bias");
      fill(bn.running_mean, mean, l.bn_name + ".running_mean");
      fill(bn.running_var, b.var, l.bn_name + ".running_var");
    } else {
      folded += c.bias.empty() ? 0 : 1;
      fill(bn.weight, std::vector<float>(oc, 1.0f), l.bn_name + ".weight");
      fill(bn.bias, c.bias.empty() ? std::vector<float>(oc, 0.0f) : c.bias, l.bn_name + ".bias");
      fill(bn.running_mean, std::vector<float>(oc, 0.0f), l.bn_name + ".running_mean");
      fill(bn.running_var, std::vector<float>(oc, var1), l.bn_name + ".running_var");
    }
    if (c.bits == 1) {
      // spacequant's binarized weights take mean|w| per channel as their scale.
      const auto s = conv.weight_quant->scale(conv.weight).to(torch::kFloat32).contiguous();
      for (size_t i = 0; i < oc; ++i)
        SQ_CHECK(s.data_ptr<float>()[i] == c.scales[i],
                 "'" << path << "': " << c.quant->describe() << ": channel " << i << " has scale " << c.scales[i]
                     << "; spacequant's binarized weights take mean|w| per channel (" << s.data_ptr<float>()[i]
                     << " here)");
    }
  }
  for (const auto& [name, q] : m.quants()) idx.get<ActQuantizerImpl>(name).set_scale(q.scale);
  std::string heads = "graph";
  auto* pos = model.pos[0]->as<torch::nn::LinearImpl>();
  auto* ori = model.ori[1]->as<torch::nn::LinearImpl>();
  if (m.has_heads()) {
    SQ_CHECK(m.heads().in == pos->weight.size(1), "'" << path << "': the heads read " << m.heads().in
                                                      << " features; the backbone gives " << pos->weight.size(1));
    fill(pos->weight, m.heads().pos_w, "pos.0.weight");
    fill(pos->bias, m.heads().pos_b, "pos.0.bias");
    fill(ori->weight, m.heads().ori_w, "ori.1.weight");
    fill(ori->bias, m.heads().ori_b, "ori.1.bias");
  } else if (heads_from.model) {
    pos->weight.copy_(heads_from.model->pos[0]->as<torch::nn::LinearImpl>()->weight);
    pos->bias.copy_(heads_from.model->pos[0]->as<torch::nn::LinearImpl>()->bias);
    ori->weight.copy_(heads_from.model->ori[1]->as<torch::nn::LinearImpl>()->weight);
    ori->bias.copy_(heads_from.model->ori[1]->as<torch::nn::LinearImpl>()->bias);
    heads = "checkpoint " + options.heads;
    out.notes.push_back("heads from '" + options.heads + "'");
  } else {
    heads = "missing";
    out.notes.push_back("no heads: pos / ori keep their initialization; only the backbone's codes are the graph's");
  }
  if (folded) out.notes.push_back(std::to_string(folded) + " batch norms folded into conv biases (an identity batch norm after each)");
  if (separate == 0 && folded == 0) out.notes.push_back("no batch norm in the graph (identity batch norms)");

  out.meta.model = mc;
  out.meta.bits = bits.to_json();
  out.meta.epoch = 0;
  out.meta.train_state = {{"imported", {{"qonnx", path}, {"heads", heads}, {"batch_norms_in_graph", separate},
                                        {"batch_norms_folded", folded}}}};
  return out;
}

}  // namespace sq
