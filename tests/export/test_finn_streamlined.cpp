// export --format finn's model_streamlined.onnx and build.py, without FINN: the model
// holds only the ops FINN's convert-to-hardware transformations take (Im2Col, MatMul,
// MultiThreshold, Add), every tensor integer-typed and NHWC; run by a small interpreter of
// those ops with FINN's semantics (Im2Col's (kh, kw, c) order and zero padding,
// MultiThreshold counting x >= t) it gives the integer engine's codes exactly; the FINN nodes
// FINN's conversion rules make of it, named as GiveUniqueNodeNames names them, are
// folding_config.json's keys; build.py names its steps and the files beside it.
#include <gtest/gtest.h>
#include <onnx/onnx_pb.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <cstring>
#include <set>

#include "export/dataflow/fifo_sim.h"
#include "export/dataflow/folding.h"
#include "export/dataflow/units.h"
#include "export/finn/build_script.h"
#include "export/finn/streamlined_model.h"
#include "export/ir/from_model.h"
#include "export/finn/folding_config.h"
#include "export/engine/int_graph_engine.h"
#include "export/ir/passes.h"
#include "support/quant_models.h"
#include "support/test_support.h"
#include "train/checkpoint.h"
#include "util/fs.h"

namespace {

using namespace sq::test;

struct Tensor {
  std::vector<int64_t> shape;
  std::vector<double> v;
};

// The model's annotations: tensor -> key -> value.
std::map<std::string, std::map<std::string, std::string>> annotations(const onnx::GraphProto& g) {
  std::map<std::string, std::map<std::string, std::string>> a;
  for (const auto& t : g.quantization_annotation())
    for (const auto& kv : t.quant_parameter_tensor_names()) a[t.tensor_name()][kv.key()] = kv.value();
  return a;
}

Tensor initializer(const onnx::TensorProto& t) {
  Tensor out;
  out.shape.assign(t.dims().begin(), t.dims().end());
  if (!t.raw_data().empty()) {
    std::vector<float> f(t.raw_data().size() / 4);
    std::memcpy(f.data(), t.raw_data().data(), t.raw_data().size());
    out.v.assign(f.begin(), f.end());
  } else {
    out.v.assign(t.float_data().begin(), t.float_data().end());
  }
  return out;
}

const onnx::AttributeProto& attribute(const onnx::NodeProto& n, const std::string& name) {
  for (const auto& a : n.attribute())
    if (a.name() == name) return a;
  throw std::runtime_error(n.name() + " has no attribute " + name);
}

// The four ops with FINN's semantics (qonnx's Im2Col and multithreshold(), ONNX MatMul and
// Add), NHWC, batch 1.
std::vector<int64_t> run_finn_model(const onnx::ModelProto& m, const std::vector<int32_t>& input_chw, int64_t c, int64_t h,
                                    int64_t w) {
  const auto& g = m.graph();
  std::map<std::string, Tensor> env;
  for (const auto& t : g.initializer()) env[t.name()] = initializer(t);
  Tensor x{{1, h, w, c}, std::vector<double>(h * w * c)};
  for (int64_t ch = 0; ch < c; ++ch)
    for (int64_t y = 0; y < h; ++y)
      for (int64_t xx = 0; xx < w; ++xx) x.v[(y * w + xx) * c + ch] = input_chw[(ch * h + y) * w + xx];
  env[g.input(0).name()] = x;
  for (const auto& n : g.node()) {
    const Tensor& in = env.at(n.input(0));
    Tensor out;
    if (n.op_type() == "Im2Col") {
      const int64_t k = attribute(n, "kernel_size").ints(0), s = attribute(n, "stride").ints(0),
                    p = attribute(n, "pad_amount").ints(0);
      const int64_t H = in.shape[1], W = in.shape[2], C = in.shape[3];
      const int64_t oh = (H + 2 * p - k) / s + 1, ow = (W + 2 * p - k) / s + 1;
      out.shape = {1, oh, ow, k * k * C};
      out.v.assign(oh * ow * k * k * C, 0.0);
      for (int64_t oy = 0; oy < oh; ++oy)
        for (int64_t ox = 0; ox < ow; ++ox)
          for (int64_t kh = 0; kh < k; ++kh)
            for (int64_t kw = 0; kw < k; ++kw)
              for (int64_t ch = 0; ch < C; ++ch) {
                const int64_t iy = oy * s + kh - p, ix = ox * s + kw - p;
                if (iy < 0 || ix < 0 || iy >= H || ix >= W) continue;  // pad_value 0
                out.v[((oy * ow + ox) * k * k + kh * k + kw) * C + ch] = in.v[(iy * W + ix) * C + ch];
              }
    } else if (n.op_type() == "MatMul") {
      const Tensor& wt = env.at(n.input(1));
      const int64_t rows = wt.shape[0], cols = wt.shape[1], pixels = in.v.size() / rows;
      out.shape = {1, in.shape[1], in.shape[2], cols};
      out.v.assign(pixels * cols, 0.0);
      for (int64_t px = 0; px < pixels; ++px)
        for (int64_t r = 0; r < rows; ++r) {
          const double a = in.v[px * rows + r];
          if (a == 0) continue;
          for (int64_t o = 0; o < cols; ++o) out.v[px * cols + o] += a * wt.v[r * cols + o];
        }
    } else if (n.op_type() == "MultiThreshold") {
      const Tensor& t = env.at(n.input(1));
      const double bias = attribute(n, "out_bias").f();
      const int64_t C = t.shape[0], L = t.shape[1];
      out = in;
      for (size_t i = 0; i < in.v.size(); ++i) {
        const int64_t ch = static_cast<int64_t>(i) % C;
        int64_t fired = 0;
        for (int64_t l = 0; l < L; ++l) fired += in.v[i] >= t.v[ch * L + l];
        out.v[i] = bias + static_cast<double>(fired);
      }
    } else if (n.op_type() == "Add") {
      out = in;
      const Tensor& b = env.at(n.input(1));
      for (size_t i = 0; i < out.v.size(); ++i) out.v[i] += b.v[i];
    } else {
      throw std::runtime_error("op " + n.op_type() + " is not one of FINN's streamlined ops");
    }
    env[n.output(0)] = std::move(out);
  }
  const Tensor& y = env.at(g.output(0).name());
  // back to [C, H, W] like the engine
  const int64_t H = y.shape[1], W = y.shape[2], C = y.shape[3];
  std::vector<int64_t> chw(y.v.size());
  for (int64_t ch = 0; ch < C; ++ch)
    for (int64_t yy = 0; yy < H; ++yy)
      for (int64_t xx = 0; xx < W; ++xx) chw[(ch * H + yy) * W + xx] = static_cast<int64_t>(y.v[(yy * W + xx) * C + ch]);
  return chw;
}

onnx::ModelProto streamlined_model(const sq::ExportGraph& g) {
  onnx::ModelProto m;
  EXPECT_TRUE(m.ParseFromString(sq::finn_streamlined_model_bytes(g)));
  return m;
}

int negated_channels(const sq::ExportGraph& g) {
  int n = 0;
  for (const sq::Node& node : g.nodes)
    if (node.op == sq::OpType::MultiThreshold)
      for (bool inc : node.mt.thresholds.increasing) n += !inc;
  return n;
}

void expect_streamlined_structure(const sq::ExportGraph& g, const onnx::ModelProto& m) {
  const auto& graph = m.graph();
  const auto ann = annotations(graph);
  std::map<std::string, int> ops;
  for (const auto& n : graph.node()) ++ops[n.op_type()];
  const std::set<std::string> allowed{"Im2Col", "MatMul", "MultiThreshold", "Add"};
  for (const auto& [op, count] : ops) EXPECT_TRUE(allowed.count(op)) << op << " x" << count;
  int convs = 0, windows = 0, adds = 0, mts = 0, depthwise = 0;
  for (const sq::Node& n : g.nodes) {
    convs += n.op == sq::OpType::Conv;
    windows += n.op == sq::OpType::Conv && (n.conv.kernel > 1 || n.conv.stride > 1 || n.conv.pad > 0);
    depthwise += n.op == sq::OpType::Conv && n.conv.groups > 1;
    adds += n.op == sq::OpType::Add;
    mts += n.op == sq::OpType::MultiThreshold;
  }
  EXPECT_EQ(ops["MatMul"], convs);
  EXPECT_EQ(ops["Im2Col"], windows);
  EXPECT_EQ(ops["Add"], adds);
  EXPECT_EQ(ops["MultiThreshold"], mts);
  EXPECT_GT(depthwise, 0);
  EXPECT_GT(adds, 0);
  // Every value and every initializer an integer datatype; every activation NHWC [1, H, W, C].
  auto expect_integer = [&](const std::string& t) {
    ASSERT_TRUE(ann.count(t) && ann.at(t).count("finn_datatype")) << t;
    EXPECT_NO_THROW(sq::IntType::parse(ann.at(t).at("finn_datatype"))) << t << ": " << ann.at(t).at("finn_datatype");
  };
  auto expect_activation = [&](const onnx::ValueInfoProto& v) {
    expect_integer(v.name());
    EXPECT_EQ(ann.at(v.name()).at("tensor_layout"), "['N', 'H', 'W', 'C']") << v.name();
    const auto& shape = v.type().tensor_type().shape();
    ASSERT_EQ(shape.dim_size(), 4) << v.name();
    EXPECT_EQ(shape.dim(0).dim_value(), 1) << v.name();
  };
  ASSERT_EQ(graph.input_size(), 1);
  expect_activation(graph.input(0));
  EXPECT_EQ(ann.at(graph.input(0).name()).at("finn_datatype"), "UINT8");
  EXPECT_EQ(graph.input(0).type().tensor_type().shape().dim(3).dim_value(), 3);  // NHWC: channels last
  for (const auto& v : graph.value_info()) expect_activation(v);
  ASSERT_EQ(graph.output_size(), 1);
  expect_activation(graph.output(0));
  EXPECT_EQ(ann.at(graph.output(0).name()).at("finn_datatype"), g.value(g.output).type.name());
  for (const auto& t : graph.initializer()) expect_integer(t.name());
  // Weights and thresholds integers; thresholds ascending per channel; FINN's MultiThreshold
  // attributes (out_scale 1, an integer out_bias, negative for signed outputs).
  std::map<std::string, Tensor> inits;
  for (const auto& t : graph.initializer()) inits[t.name()] = initializer(t);
  for (const auto& [name, t] : inits)
    for (double v : t.v) ASSERT_EQ(v, std::round(v)) << name;
  for (const auto& n : graph.node()) {
    if (n.op_type() == "MultiThreshold") {
      EXPECT_EQ(n.domain(), "qonnx.custom_op.general");
      EXPECT_EQ(attribute(n, "out_scale").f(), 1.0f);
      EXPECT_EQ(attribute(n, "data_layout").s(), "NHWC");
      const sq::IntType out = sq::IntType::parse(attribute(n, "out_dtype").s());
      EXPECT_EQ(attribute(n, "out_bias").f(), static_cast<float>(out.min())) << n.name();
      const Tensor& t = inits.at(n.input(1));
      for (int64_t c = 0; c < t.shape[0]; ++c)
        EXPECT_TRUE(std::is_sorted(t.v.begin() + c * t.shape[1], t.v.begin() + (c + 1) * t.shape[1])) << n.name() << " " << c;
    }
    if (n.op_type() == "MatMul") {
      const sq::Node& conv = g.node(n.name());
      const auto& wa = ann.at(n.input(1));
      EXPECT_EQ(wa.at("finn_datatype"), conv.conv.weight_type().name());
      const Tensor& w = inits.at(n.input(1));
      EXPECT_EQ(w.shape[0], conv.conv.kernel * conv.conv.kernel * g.value(conv.inputs[0]).shape[0]);
      EXPECT_EQ(w.shape[1], conv.conv.out_channels);
      if (conv.conv.groups > 1) {
        // InferVectorVectorActivation's cue and the block-diagonal matrix it folds back.
        const std::string k = std::to_string(conv.conv.kernel);
        EXPECT_EQ(wa.at("tensor_sparsity"), "{'dw': {'kernel_shape': [" + k + ", " + k + "]}}");
        for (int64_t r = 0; r < w.shape[0]; ++r)
          for (int64_t o = 0; o < w.shape[1]; ++o)
            if (r % w.shape[1] != o) {
              ASSERT_EQ(w.v[r * w.shape[1] + o], 0.0) << n.name();
            }
      } else {
        EXPECT_EQ(wa.count("tensor_sparsity"), 0u) << n.name();
      }
    }
  }
  // No float node anywhere: the scales are metadata.
  std::map<std::string, std::string> meta;
  for (const auto& p : m.metadata_props()) meta[p.key()] = p.value();
  const sq::Node& q = *g.consumers(g.input).at(0);
  EXPECT_DOUBLE_EQ(std::stod(meta.at("input_scale")), q.quant.scale);
  EXPECT_DOUBLE_EQ(std::stod(meta.at("output_scale")), g.value(g.output).scale);
}

// Integer-engine codes against the interpreted FINN model on several images; the model
// is not constant and some channels are negated, so the comparison can fail.
void expect_engine_codes(const sq::ExportGraph& g, const onnx::ModelProto& m, const sq::ModelConfig& c) {
  ASSERT_GT(negated_channels(g), 0) << "no decreasing channel: the negation goes untested";
  const sq::IntGraphEngine engine(g);
  const torch::Tensor images = blob_images(3, c, 5).contiguous();
  std::set<int64_t> distinct;
  std::vector<std::vector<int32_t>> outs;
  for (int i = 0; i < 3; ++i) {
    const float* px = images[i].data_ptr<float>();
    const std::vector<int32_t> expected = engine.run(px);
    const std::vector<int32_t> input = engine.quantize_input(px);
    const std::vector<int64_t> got = run_finn_model(m, input, 3, c.image_h, c.image_w);
    ASSERT_EQ(got.size(), expected.size());
    size_t diff = 0;
    for (size_t k = 0; k < got.size(); ++k) diff += got[k] != expected[k];
    EXPECT_EQ(diff, 0u) << "image " << i << ": " << diff << " of " << got.size() << " codes differ";
    distinct.insert(expected.begin(), expected.end());
    outs.push_back(expected);
  }
  EXPECT_GE(distinct.size(), 4u);
  EXPECT_NE(outs[0], outs[1]);
}

TEST(FinnStreamlined, PaperMapIsIntegerNhwcAndGivesTheEngineCodes) {
  const auto c = small_config();
  auto model = trained_like("paper", c);
  const sq::ExportGraph g = sq::streamline(sq::build_export_graph(*model));
  const onnx::ModelProto m = streamlined_model(g);
  expect_streamlined_structure(g, m);
  expect_engine_codes(g, m, c);
}

TEST(FinnStreamlined, MixedMapWithBinarizedLayersGivesTheEngineCodes) {
  const auto c = small_config();
  auto model = trained_like(binarized_map(c, 4), c);
  const sq::ExportGraph g = sq::streamline(sq::build_export_graph(*model));
  const onnx::ModelProto m = streamlined_model(g);
  expect_streamlined_structure(g, m);
  bool bipolar = false;
  for (const auto& t : m.graph().quantization_annotation())
    for (const auto& kv : t.quant_parameter_tensor_names()) bipolar |= kv.value() == "BIPOLAR";
  EXPECT_TRUE(bipolar);
  expect_engine_codes(g, m, c);
}

// FINN's conversion, by its rules, on the streamlined model: a padded Im2Col becomes
// FMPadding + ConvolutionInputGenerator, an unpadded one a ConvolutionInputGenerator;
// MatMul + its MultiThreshold an MVAU (VVAU with the sparsity annotation); a standalone
// MultiThreshold a Thresholding; Add an AddStreams; a tensor read twice a DuplicateStreams
// after its producer. Named per op type in graph order, with FINN's default styles, they
// are folding_config.json's keys, in the same order.
TEST(FinnStreamlined, FinnsConversionRulesGiveTheFoldingConfigsNodeNames) {
  const auto c = small_config();
  auto model = trained_like("paper", c);
  const sq::ExportGraph g = sq::streamline(sq::build_export_graph(*model));
  const onnx::ModelProto m = streamlined_model(g);
  const auto& graph = m.graph();
  std::map<std::string, int> readers;
  std::map<std::string, const onnx::NodeProto*> threshold_of;  // value -> the MultiThreshold reading it
  for (const auto& n : graph.node()) {
    for (const auto& i : n.input()) ++readers[i];
    if (n.op_type() == "MultiThreshold") threshold_of[n.input(0)] = &n;
  }
  const auto ann = annotations(graph);
  std::vector<std::string> kinds;
  std::set<const onnx::NodeProto*> absorbed;
  for (const auto& n : graph.node()) {
    if (absorbed.count(&n)) continue;
    std::string value = n.output(0);  // the hardware node's output
    if (n.op_type() == "Im2Col") {
      if (attribute(n, "pad_amount").ints(0) > 0) kinds.push_back("FMPadding_rtl");
      kinds.push_back("ConvolutionInputGenerator_rtl");
    } else if (n.op_type() == "MatMul") {
      const bool dw = ann.count(n.input(1)) && ann.at(n.input(1)).count("tensor_sparsity");
      kinds.push_back(dw ? "VVAU_hls" : "MVAU_hls");
      const onnx::NodeProto* mt = threshold_of.at(n.output(0));  // absorbed into the unit
      absorbed.insert(mt);
      value = mt->output(0);
    } else if (n.op_type() == "MultiThreshold") {
      kinds.push_back("Thresholding_rtl");
    } else if (n.op_type() == "Add") {
      kinds.push_back("AddStreams_hls");
    }
    if (readers[value] >= 2) kinds.push_back("DuplicateStreams_hls");
  }
  std::map<std::string, int> counter;
  std::vector<std::string> names;
  for (const auto& k : kinds) names.push_back(k + "_" + std::to_string(counter[k]++));
  const sq::FoldingPlan plan = sq::solve_folding(sq::dataflow_units(g), 2000, 187.5, sq::board_by_name("zcu104"));
  const sq::FifoSimulation fifos = sq::simulate_fifos(plan);
  std::vector<std::string> config_names;
  for (const auto& fn : sq::finn_nodes(plan, fifos)) config_names.push_back(fn.name);
  EXPECT_EQ(names, config_names);
  EXPECT_GT(names.size(), 50u);
}

// What FINN cannot express is refused, naming the node: a graph before streamlining, a
// decreasing threshold channel with no conv whose weights could be negated (after a
// residual add), a grouped conv that is neither dense nor depthwise.
TEST(FinnStreamlined, WhatFinnCannotTakeIsANamedError) {
  const auto c = small_config();
  auto model = trained_like("paper", c);
  const sq::ExportGraph front = sq::build_export_graph(*model);
  EXPECT_NE(error_of([&] { sq::finn_streamlined_model_bytes(front); }).find("integer graph"), std::string::npos);
  const sq::ExportGraph g = sq::streamline(front);
  sq::ExportGraph after_add = g;
  std::string add_mt;
  for (sq::Node& n : after_add.nodes) {
    const sq::Node* p = after_add.producer(n.inputs.empty() ? "" : n.inputs[0]);
    if (n.op == sq::OpType::MultiThreshold && p && p->op == sq::OpType::Add && add_mt.empty()) {
      n.mt.thresholds.increasing.at(0) = false;
      add_mt = n.name;
    }
  }
  ASSERT_FALSE(add_mt.empty());
  const std::string e1 = error_of([&] { sq::finn_streamlined_model_bytes(after_add); });
  EXPECT_NE(e1.find("'" + add_mt + "' channel 0 decreases"), std::string::npos) << e1;
  sq::ExportGraph grouped = g;
  std::string dw;
  for (sq::Node& n : grouped.nodes)
    if (n.op == sq::OpType::Conv && n.conv.groups > 1 && dw.empty()) {
      n.conv.groups = 2;
      dw = n.name;
    }
  ASSERT_FALSE(dw.empty());
  const std::string e2 = error_of([&] { sq::finn_streamlined_model_bytes(grouped); });
  EXPECT_NE(e2.find("conv '" + dw + "' has 2 groups"), std::string::npos) << e2;
}

// build.py: FINN's build_dataflow with our steps, in order, reading the files beside it;
// valid Python; the stages nest; bad stage and board names are errors naming them.
TEST(FinnBuildScript, NamesItsStepsAndTheFilesBesideIt) {
  sq::FinnBuildSettings s;
  s.finn_board = "ZCU104";
  s.part = "xczu7ev-ffvc1156-2-e";
  s.clock_mhz = 187.5;
  s.target_fps = 250;
  s.hardware_nodes = 119;
  const std::string py = sq::finn_build_script(s);
  const auto estimates = sq::finn_build_steps("estimates");
  const auto bitfile = sq::finn_build_steps("bitfile");
  ASSERT_EQ(estimates.front(), "step_spacequant_tidy_up");
  EXPECT_EQ(estimates[1], "step_spacequant_convert_to_hw");
  EXPECT_EQ(estimates.back(), "step_generate_estimate_reports");
  // Every spacequant step the stages name is defined in the script; every other is FINN's.
  for (const auto& step : bitfile)
    if (step.rfind("step_spacequant_", 0) == 0) {
      EXPECT_NE(py.find("def " + step + "("), std::string::npos) << step;
    }
  EXPECT_EQ(std::vector<std::string>(bitfile.begin(), bitfile.begin() + estimates.size()), estimates);
  for (const char* stage : {"estimates", "codegen", "ip", "bitfile"}) {
    std::string list = "[";
    for (const auto& step : sq::finn_build_steps(stage)) list += (list.size() > 1 ? ", \"" : "\"") + step + "\"";
    EXPECT_NE(py.find(std::string("\"") + stage + "\": " + list + "]"), std::string::npos) << stage;
  }
  for (const char* fn : {"def step_spacequant_tidy_up(", "def step_spacequant_convert_to_hw(",
                         "def step_spacequant_minimize_bit_width(", "finn_steps.step_minimize_bit_width(", "InferVectorVectorActivation",
                         "InferAddStreamsLayer", "InferDuplicateStreamsLayer", "InferThresholdingLayer",
                         "\"model_streamlined.onnx\"", "\"folding_config.json\"", "BOARD = \"ZCU104\"",
                         "CLOCK_NS = 5.333333333", "HARDWARE_NODES = 119", "vitis_hls", "vivado"})
    EXPECT_NE(py.find(fn), std::string::npos) << fn;
  EXPECT_EQ(py.find('@'), std::string::npos) << "a placeholder is left";
  EXPECT_EQ(sq::board_by_name("ultra96").finn_name, "Ultra96");
  EXPECT_EQ(sq::board_by_name("zcu104").finn_name, "ZCU104");
  EXPECT_NE(error_of([] { sq::finn_build_steps("all"); }).find("'all'"), std::string::npos);
  const std::filesystem::path dir = std::filesystem::temp_directory_path() / "sq_finn_build_script";
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  sq::write_file_atomic((dir / "build.py").string(), py);
  const RunResult r = run_shell(std::string(SPACEQUANT_PYTHON) + " -c \"import ast,sys; ast.parse(open(sys.argv[1]).read())\" " +
                                (dir / "build.py").string());
  EXPECT_EQ(r.rc, 0) << r.output;
}

}  // namespace
