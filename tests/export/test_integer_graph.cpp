// The streamlined integer graph and its engine: datatypes by hand, thresholds sorted,
// and the engine's backbone codes equal to the quantized model's integer-exact
// evaluation on every element (int8, paper, a binarized layer, negative gamma, a
// zero-variance channel, a constant channel).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <set>
#include <nlohmann/json.hpp>

#include "export/ir/from_model.h"
#include "export/engine/int_graph_runner.h"
#include "export/ir/passes.h"
#include "quant/exact_evaluator.h"
#include "support/quant_models.h"
#include "support/test_support.h"

namespace {

using namespace sq::test;

sq::Node quant_node(const std::string& name, const std::string& in, int bits, bool is_signed, double scale) {
  sq::Node n;
  n.op = sq::OpType::Quant;
  n.name = name;
  n.inputs = {in};
  n.quant = {scale, bits, is_signed};
  return n;
}

// 1x1 conv with weight codes (float weights = codes * 0.5) and an identity batch norm.
void conv_bn(sq::ExportGraph& g, const std::string& name, const std::string& in,
             const std::vector<std::vector<int64_t>>& codes, int bits) {
  sq::Node conv;
  conv.op = sq::OpType::Conv;
  conv.name = name;
  conv.inputs = {in};
  auto& s = conv.conv;
  s.out_channels = static_cast<int64_t>(codes.size());
  s.in_per_group = static_cast<int64_t>(codes[0].size());
  s.weight_bits = bits;
  for (const auto& row : codes)
    for (int64_t c : row) {
      s.codes.push_back(c);
      s.weights.push_back(0.5f * static_cast<float>(c));
    }
  s.weight_scale.assign(codes.size(), 0.5);
  const auto& in_shape = g.value(in).shape;
  g.add(conv, {s.out_channels, in_shape[1], in_shape[2]});
  sq::Node bn;
  bn.op = sq::OpType::BatchNorm;
  bn.name = name + ".bn";
  bn.inputs = {name};
  bn.bn.gamma.assign(codes.size(), 1.0);
  bn.bn.beta.assign(codes.size(), 0.0);
  bn.bn.mean.assign(codes.size(), 0.0);
  bn.bn.var.assign(codes.size(), 1.0);
  bn.bn.eps = 0;
  g.add(bn, {s.out_channels, in_shape[1], in_shape[2]});
}

void add_quant(sq::ExportGraph& g, sq::Node n) {
  const double s = n.quant.scale;
  const auto shape = g.value(n.inputs[0]).shape;
  g.add(n, shape);
  g.value(n.name).scale = s;
}

// input -> UINT8 -> conv [[3,-2],[1,1]] -> UINT4 -> conv [[1,0],[0,-1]] -> UINT4 -> add.
sq::ExportGraph hand_graph() {
  sq::ExportGraph g;
  g.values["input"] = sq::Value{"input", {2, 1, 1}};
  add_quant(g, quant_node("q0", "input", 8, false, 1.0 / 255));
  conv_bn(g, "c1", "q0", {{3, -2}, {1, 1}}, 3);
  add_quant(g, quant_node("q1", "c1.bn", 4, false, 0.25));
  conv_bn(g, "c2", "q1", {{1, 0}, {0, -1}}, 2);
  add_quant(g, quant_node("q2", "c2.bn", 4, false, 0.25));
  sq::Node add;
  add.op = sq::OpType::Add;
  add.name = "sum";
  add.inputs = {"q1", "q2"};
  g.add(add, {2, 1, 1});
  g.value("sum").scale = 0.25;
  g.output = "sum";
  return g;
}

TEST(IntegerGraph, DatatypesOfASmallGraphAsComputedByHand) {
  const sq::ExportGraph g = sq::streamline(hand_graph());
  EXPECT_EQ(g.value("q0").type.name(), "UINT8");
  // c1: channel 0 in [-2 * 255, 3 * 255] = [-510, 765], channel 1 in [0, 510]: INT11.
  EXPECT_EQ(g.value("c1").type.name(), "INT11");
  EXPECT_EQ(g.value("q1").type.name(), "UINT4");
  // c2: [0, 15] and [-15, 0]: INT5.
  EXPECT_EQ(g.value("c2").type.name(), "INT5");
  EXPECT_EQ(g.value("sum").type.name(), "UINT5");  // [0, 30]
  EXPECT_EQ(g.values.count("c1.bn"), 0u);  // folded away
  // Two signed shared codes: INT4 + INT4 in [-16, 14]: INT5.
  EXPECT_EQ(sq::add_type(sq::IntType::of_codes(4, true), sq::IntType::of_codes(4, true)).name(), "INT5");

  // The thresholds of q1 (= clamp(round(acc * 0.5 / 255 / 0.25))) by hand: level k fires
  // at the least acc with acc * 2 / 255 >= k - 0.5, ties to even.
  const sq::Node& q1 = g.node("q1");
  ASSERT_EQ(q1.op, sq::OpType::MultiThreshold);
  ASSERT_EQ(q1.mt.thresholds.thresholds.at(0).size(), 15u);
  EXPECT_EQ(q1.mt.thresholds.thresholds[0][0], 64);  // 64 * 2/255 = 0.502 -> 1; 63 -> 0.494 -> 0
  EXPECT_TRUE(q1.mt.thresholds.increasing[0]);
  for (const auto& n : g.nodes) EXPECT_NE(n.op, sq::OpType::BatchNorm);

  sq::IntGraphEngine engine(g);
  EXPECT_FALSE(engine.wide_accumulator("c1"));
  const float image[2] = {200.0f / 255, 10.0f / 255};
  // c1: 3*200 - 2*10 = 580 -> round(4.549) = 5 (UINT4); 210 -> round(1.647) = 2.
  // c2: acc 5 -> round(5 * 0.5 * 0.25 / 0.25) = round(2.5) = 2 (even); acc -2 -> 0.
  // sum: 5 + 2, 2 + 0.
  const auto out = engine.run(image);
  EXPECT_EQ(out, (std::vector<int32_t>{7, 2}));
}

TEST(IntegerGraph, PassesRefuseWhatTheyCannotLower) {
  sq::ExportGraph g = hand_graph();
  EXPECT_NE(error_of([&] { sq::infer_datatypes(g); }).find("batch norm 'c1.bn'"), std::string::npos);
  EXPECT_NE(error_of([&] { sq::IntGraphEngine e(g); }).find("not streamlined"), std::string::npos);
  // A conv on the float input has no integer codes to work on.
  sq::ExportGraph f;
  f.values["input"] = sq::Value{"input", {2, 1, 1}};
  conv_bn(f, "c1", "input", {{1, 1}}, 2);
  add_quant(f, quant_node("q1", "c1.bn", 4, false, 0.25));
  f.output = "q1";
  EXPECT_NE(error_of([&] { sq::fold_batchnorm(f); }).find("reads the float value 'input'"), std::string::npos);
}

// Engine codes == the model's integer-exact evaluation on every element, the same poses,
// sorted thresholds, and every value (accumulators too) inside its datatype.
void expect_engine_equals_model(sq::MobileURSONet& m, const sq::ModelConfig& c, const std::string& what) {
  SCOPED_TRACE(what);
  const sq::IntGraphRunner integer(*m);  // the fast path
  const sq::IntGraphRunner reference(*m, sq::IntegerPath::Reference);
  ASSERT_EQ(integer.path(), sq::IntegerPath::Fast);
  const auto x = pixels(3, c, 5);
  sq::CodeTrace exact_trace, fast_trace;
  const sq::QuantTensor ref = sq::ExactEvaluator(*m).codes(x, &exact_trace);
  EXPECT_GT(std::get<0>(torch::_unique(ref.codes)).numel(), 3);  // many distinct codes: not a constant model
  const sq::FastIntGraphEngine float64(integer.engine().graph(), /*force_float64=*/true);
  const std::vector<std::pair<std::string, sq::QuantTensor>> runs = {
      {"fast", integer.codes(x, &fast_trace)},
      {"reference", reference.codes(x)},
      {"fast, float64 convs", {float64.run(x).to(torch::kFloat64), ref.scale}},
      {"exact, float64 convs", sq::ExactEvaluator(*m, /*force_float64=*/true).codes(x)}};
  // Every quantized value, not only the output: the same names, the same codes.
  std::vector<sq::CodeDifference> per_value;
  sq::accumulate_differences(exact_trace, fast_trace, per_value);
  EXPECT_GE(per_value.size(), 60u);
  EXPECT_EQ(per_value.size(), exact_trace.size());
  EXPECT_EQ(sq::total_differing(per_value), 0) << sq::first_difference(per_value)->name;
  for (const auto& n : integer.engine().graph().nodes) {  // the verified requantizer, not the search
    if (n.op == sq::OpType::MultiThreshold) {
      EXPECT_NE(float64.threshold_form(n.name), "search") << n.name;
    }
  }
  for (const auto& [path, got] : runs) {
    SCOPED_TRACE(path);
    EXPECT_EQ(got.scale, ref.scale);
    ASSERT_EQ(got.codes.sizes(), ref.codes.sizes());
    EXPECT_EQ(got.codes.ne(ref.codes).sum().item<int64_t>(), 0) << "of " << ref.codes.numel() << " codes differ";
  }
  EXPECT_GT(ref.codes.abs().sum().item<double>(), 0);  // not all zero

  torch::NoGradGuard no_grad;
  auto [lg, pg] = m->heads(integer.features(x));
  auto [lr, pr] = m->heads(sq::features_from_codes(ref, x.device()));
  EXPECT_TRUE(torch::equal(lg, lr));
  EXPECT_TRUE(torch::equal(pg, pr));

  const sq::ExportGraph& g = integer.engine().graph();
  int thresholds = 0;
  for (const auto& n : g.nodes) {
    if (n.op != sq::OpType::MultiThreshold) continue;
    ++thresholds;
    for (const auto& row : n.mt.thresholds.thresholds)
      EXPECT_TRUE(std::is_sorted(row.begin(), row.end())) << n.name;
  }
  EXPECT_GE(thresholds, 52);
  sq::ObservedRanges seen;
  for (int i = 0; i < 3; ++i) integer.engine().run(x[i].contiguous().data_ptr<float>(), &seen);
  EXPECT_GT(seen.size(), 100u);
  for (const auto& [name, r] : seen) {
    const sq::Value& v = g.value(name);
    EXPECT_TRUE(v.type.holds(r.lo) && v.type.holds(r.hi))
        << name << " took [" << r.lo << ", " << r.hi << "], outside " << v.type.name();
  }
  for (const auto& n : g.nodes)
    if (n.op == sq::OpType::Conv) EXPECT_FALSE(integer.engine().wide_accumulator(n.name)) << n.name;
}

TEST(IntegerGraph, EngineEqualsTheModelBitForBitInt8) {
  const auto c = small_config();
  auto m = trained_like("int8", c);
  expect_engine_equals_model(m, c, "int8");
}

TEST(IntegerGraph, EngineEqualsTheModelBitForBitPaper) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  expect_engine_equals_model(m, c, "paper");
}

TEST(IntegerGraph, EngineEqualsTheModelBitForBitWithBinarizedLayers) {
  const auto c = small_config();
  auto m = binarized_model(c, 8);
  const sq::ExportGraph g = sq::streamline(sq::build_export_graph(*m));
  EXPECT_EQ(g.node("features.2.conv.1.0").conv.weight_type().name(), "BIPOLAR");  // layer 4: depthwise
  EXPECT_EQ(g.node("features.2.conv.0.0").conv.weight_type().name(), "INT8");
  expect_engine_equals_model(m, c, "binarized");
}

TEST(IntegerGraph, NegativeGammaZeroVarianceAndConstantChannels) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  {
    torch::NoGradGuard g;
    int layer = 0;
    for (auto& mod : m->modules(false)) {
      auto* bn = mod->as<sq::SyncableBatchNorm2dImpl>();
      if (!bn) continue;
      bn->running_var[0] = 0;            // zero variance: only eps left
      if (layer % 3 == 0) bn->weight[1] = 0;  // constant channel
      bn->weight[2] = -bn->weight[2].abs() - 0.1;  // negative gamma
      ++layer;
    }
  }
  const sq::ExportGraph g = sq::streamline(sq::build_export_graph(*m));
  int decreasing = 0;
  for (const auto& n : g.nodes)
    if (n.op == sq::OpType::MultiThreshold)
      for (bool inc : n.mt.thresholds.increasing) decreasing += !inc;
  EXPECT_GE(decreasing, 52);
  expect_engine_equals_model(m, c, "special batch norm");
}

}  // namespace

namespace {

// A conv whose accumulator exceeds 2^24 (600 inputs x 127 x 255) runs in float64, and a
// 255-level MultiThreshold whose requantizer does not match its thresholds (a = b = 0)
// is detected and counted by searching the thresholds: still the reference's codes.
TEST(FastIntGraphEngine, WideAccumulatorsAndAWrongEstimateStayExact) {
  sq::ExportGraph g;
  const int64_t inputs = 600;
  g.values["input"] = sq::Value{"input", {inputs, 3, 2}};
  add_quant(g, quant_node("q0", "input", 8, false, 1.0 / 255));
  std::vector<int64_t> up(inputs, 127), mixed(inputs);
  for (int64_t i = 0; i < inputs; ++i) mixed[i] = (i % 7) - 3;
  conv_bn(g, "c1", "q0", {up, mixed}, 8);
  add_quant(g, quant_node("q1", "c1.bn", 8, false, 150.0));
  g.output = "q1";
  sq::ExportGraph s = sq::streamline(g);
  EXPECT_GT(s.value("c1").type.bits, 25) << s.value("c1").type.name();

  const sq::FastIntGraphEngine fast(s);
  EXPECT_TRUE(fast.float64_conv("c1"));
  for (auto& n : s.nodes)
    if (n.op == sq::OpType::MultiThreshold) {
      std::fill(n.mt.requant.a.begin(), n.mt.requant.a.end(), 0.0);
      std::fill(n.mt.requant.b.begin(), n.mt.requant.b.end(), 0.0);
    }
  const sq::FastIntGraphEngine no_hint(s);
  // Its levels fall on exact ties ((k + 0.5) * 76,500): the multiply-add form rounds some
  // of them the other way, the requantizer's own form does not.
  EXPECT_EQ(fast.threshold_form("q1"), "divide");
  EXPECT_EQ(no_hint.threshold_form("q1"), "search");  // a = b = 0 does not match the thresholds
  const sq::IntGraphEngine reference(s);

  torch::manual_seed(4);
  auto x = torch::randint(0, 256, {4, inputs, 3, 2}).to(torch::kFloat) / 255;
  x[0].fill_(1.0);  // the accumulator's maximum, 600 * 127 * 255 = 19,431,000
  const auto a = fast.run(x), b = no_hint.run(x);
  std::set<int32_t> distinct;
  for (int64_t i = 0; i < x.size(0); ++i) {
    const auto want = reference.run(x[i].contiguous().data_ptr<float>());
    const auto got_a = a[i].flatten().to(torch::kInt32).contiguous(), got_b = b[i].flatten().to(torch::kInt32).contiguous();
    ASSERT_EQ(static_cast<size_t>(got_a.numel()), want.size());
    for (size_t j = 0; j < want.size(); ++j) {
      EXPECT_EQ(got_a.data_ptr<int32_t>()[j], want[j]) << "image " << i << " value " << j;
      EXPECT_EQ(got_b.data_ptr<int32_t>()[j], want[j]) << "image " << i << " value " << j;
      distinct.insert(want[j]);
    }
  }
  EXPECT_GE(distinct.size(), 3u);  // the comparison is not between constants
  // By hand: round(19,431,000 * 0.5 / 255 / 150) = round(254.0) = 254.
  EXPECT_EQ(a[0][0][0][0].item<float>(), 254.0f);
}

}  // namespace
