// The quantized model's one definition (quant/exact_evaluator.h) against the export's
// integer graph: equal on every code of every quantized value over hundreds of images,
// for int8, the paper's map, binarized layers and a mixed map as allocation writes one;
// training's fake-quant forward measured against it (allowed to differ, printed); and
// inputs on and next to code boundaries, where float32 would part from float64.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <limits>
#include <nlohmann/json.hpp>

#include "export/engine/engine_agreement.h"
#include "export/ir/from_model.h"
#include "export/engine/int_graph_runner.h"
#include "export/ir/passes.h"
#include "quant/exact_evaluator.h"
#include "support/quant_models.h"

namespace {

using namespace sq::test;

sq::MobileURSONet model_for(const std::string& what, const sq::ModelConfig& c) {
  if (what == "binarized") return trained_like(binarized_map(c, 6), c);
  if (what == "mixed map") return trained_like(mixed_map(c), c);
  return trained_like(what, c);
}

// Exact vs integer graph on `batches` x `batch` images: every value's codes equal; the
// fake-quant forward's differences counted and printed.
void expect_exact_equals_integer(const std::string& what, int batches, int batch) {
  SCOPED_TRACE(what);
  const auto c = small_config();
  auto m = model_for(what, c);
  const sq::ExactEvaluator exact(*m);
  const sq::IntGraphRunner integer(*m);
  const sq::IntGraphRunner reference(*m, sq::IntegerPath::Reference);
  std::vector<sq::CodeDifference> integer_diff, fake_diff;
  int64_t fake_images = 0, images = 0;
  std::vector<torch::Tensor> outputs, positions;
  for (int k = 0; k < batches; ++k) {
    const auto x = blob_images(batch, c, 100 + k);
    sq::CodeTrace te, ti, tf;
    const sq::QuantTensor e = exact.codes(x, &te);
    const sq::QuantTensor i = integer.codes(x, &ti);
    const sq::QuantTensor f = sq::fake_quant_codes(*m, x, &tf);
    ASSERT_EQ(e.scale, i.scale);
    ASSERT_TRUE(torch::equal(e.codes, i.codes)) << "batch " << k;
    if (k == 0) {  // the plain-loop oracle on a few images too
      ASSERT_TRUE(torch::equal(e.codes.slice(0, 0, 4), reference.codes(x.slice(0, 0, 4)).codes));
    }
    sq::accumulate_differences(te, ti, integer_diff);
    sq::accumulate_differences(tf, te, fake_diff);
    fake_images += f.codes.ne(e.codes).reshape({batch, -1}).any(1).sum().item<int64_t>();
    images += batch;
    outputs.push_back(e.codes);
    torch::NoGradGuard g;
    positions.push_back(std::get<1>(m->heads(sq::features_from_codes(e, x.device()))));
  }
  // Not a collapsed model: many distinct output codes, a distinct pose per image.
  const auto all = torch::cat(outputs);
  EXPECT_GE(std::get<0>(torch::_unique(all)).numel(), 8);
  const auto pos = torch::cat(positions);
  EXPECT_EQ(std::get<0>(torch::unique_dim(pos, 0)).size(0), images);
  // Every quantized value compared, none differs.
  EXPECT_GE(integer_diff.size(), 60u);
  const sq::CodeDifference* first = sq::first_difference(integer_diff);
  EXPECT_EQ(first, nullptr) << first->name << ": " << first->differ << " of " << first->codes << " codes differ";
  // Fake quant: measured, not asserted equal.
  int64_t codes = 0;
  for (const auto& d : fake_diff) codes += d.codes;
  const sq::CodeDifference* ff = sq::first_difference(fake_diff);
  std::printf("[%s] %lld images: the fake-quant forward differs from the exact evaluation on %lld of %lld codes "
              "(%.2e), on %lld images' outputs; first at %s\n",
              what.c_str(), static_cast<long long>(images), static_cast<long long>(sq::total_differing(fake_diff)),
              static_cast<long long>(codes), static_cast<double>(sq::total_differing(fake_diff)) / codes,
              static_cast<long long>(fake_images), ff ? ff->name.c_str() : "(none)");
  testing::Test::RecordProperty("fake_quant_differ_" + what, std::to_string(sq::total_differing(fake_diff)) + "/" +
                                                                  std::to_string(codes));
}

TEST(ExactEvaluation, EqualsTheIntegerGraphOnEveryCodeInt8) { expect_exact_equals_integer("int8", 8, 32); }
TEST(ExactEvaluation, EqualsTheIntegerGraphOnEveryCodePaper) { expect_exact_equals_integer("paper", 8, 32); }
TEST(ExactEvaluation, EqualsTheIntegerGraphOnEveryCodeBinarized) { expect_exact_equals_integer("binarized", 8, 32); }
TEST(ExactEvaluation, EqualsTheIntegerGraphOnEveryCodeMixedMap) { expect_exact_equals_integer("mixed map", 8, 32); }

// Pixels exactly on and one float32 step either side of every input code boundary
// (k + 1/2) s: the exact evaluation quantizes them in float64 as the integer graph does.
TEST(ExactEvaluation, InputsOnAndNextToCodeBoundaries) {
  const auto c = small_config();
  auto m = trained_like("paper", c);
  auto* input_quant = m->named_modules()["features.0.0.input_quant"]->as<sq::ActQuantizerImpl>();
  ASSERT_NE(input_quant, nullptr);
  const double s = input_quant->scale_value();  // 1/255 as float32
  std::vector<float> values;
  for (int k = 0; k < 255; ++k) {
    const float tie = static_cast<float>((k + 0.5) * s);
    values.push_back(tie);
    values.push_back(std::nextafter(tie, 0.0f));
    values.push_back(std::nextafter(tie, 2.0f));
  }
  const int64_t per_image = 3 * c.image_h * c.image_w;
  auto x = torch::empty({4, 3, c.image_h, c.image_w});
  float* p = x.data_ptr<float>();
  for (int64_t i = 0; i < x.numel(); ++i) p[i] = values[(i * 7 + i / per_image) % values.size()];
  sq::CodeTrace te, ti;
  const sq::QuantTensor e = sq::ExactEvaluator(*m).codes(x, &te);
  const sq::QuantTensor i = sq::IntGraphRunner(*m).codes(x, &ti);
  std::vector<sq::CodeDifference> d;
  sq::accumulate_differences(te, ti, d);
  EXPECT_EQ(sq::total_differing(d), 0);
  // The input codes themselves: round half to even of x / s in float64.
  const auto in = te.front().codes.to(torch::kFloat64);
  const auto want = torch::clamp(torch::round(x.to(torch::kFloat64) / s), 0, 255);
  EXPECT_TRUE(torch::equal(in.contiguous(), want)) << te.front().name;
  EXPECT_GT(std::get<0>(torch::_unique(e.codes)).numel(), 3);
}

// Accumulators exactly at every threshold of every channel of every layer, and one below
// and above it: the exact evaluation's requantizer gives the integer graph's level.
TEST(ExactEvaluation, RequantizerEqualsTheThresholdsOnAndNextToEveryBoundary) {
  const auto c = small_config();
  for (const std::string what : {"paper", "mixed map"}) {
    SCOPED_TRACE(what);
    auto m = model_for(what, c);
    const sq::ExportGraph g = sq::streamline(sq::build_export_graph(*m));
    int64_t checked = 0;
    for (const auto& n : g.nodes) {
      if (n.op != sq::OpType::MultiThreshold) continue;
      const sq::MultiThreshold& mt = n.mt.thresholds;
      const sq::IntType& in = g.value(n.inputs[0]).type;
      const sq::Node* conv = g.producer(n.inputs[0]);
      const int channels = mt.channels();
      // One row of accumulators per channel: t - 1, t, t + 1 for every threshold t that
      // the channel's accumulator can reach (its weight codes bound it more tightly than
      // the datatype; beyond, thresholds only say "never").
      std::vector<std::vector<int64_t>> rows(channels);
      size_t width = 0;
      for (int ch = 0; ch < channels; ++ch) {
        const sq::AccRange range = conv && conv->op == sq::OpType::Conv
                                       ? sq::accumulator_range(conv->conv.channel_codes(ch), g.value(conv->inputs[0]).type)
                                       : sq::AccRange{in.min(), in.max()};
        for (int64_t t : mt.thresholds[ch])
          for (int64_t a : {t - 1, t, t + 1})
            if (a >= range.lo && a <= range.hi) rows[ch].push_back(a);
        width = std::max(width, rows[ch].size());
      }
      if (width == 0) continue;
      auto acc = torch::zeros({1, channels, 1, static_cast<int64_t>(width)}, torch::kFloat64);
      auto a = acc.accessor<double, 4>();
      for (int ch = 0; ch < channels; ++ch)
        for (size_t k = 0; k < width; ++k)
          a[0][ch][0][k] = static_cast<double>(rows[ch].empty() ? 0 : rows[ch][std::min(k, rows[ch].size() - 1)]);
      for (auto dtype : {torch::kFloat64, torch::kFloat32}) {  // both accumulator widths
        if (dtype == torch::kFloat32 && !(in.min() >= -(1 << 24) && in.max() <= (1 << 24))) continue;
        const auto got = sq::apply_requantizer(n.mt.requant, acc.to(dtype)).contiguous();
        const auto gv = got.accessor<float, 4>();
        for (int ch = 0; ch < channels; ++ch)
          for (size_t k = 0; k < width && !rows[ch].empty(); ++k) {
            const int64_t v = static_cast<int64_t>(a[0][ch][0][k]);
            ASSERT_EQ(static_cast<int64_t>(gv[0][ch][0][k]), mt.apply(ch, v))
                << n.name << " channel " << ch << " accumulator " << v;
            ++checked;
          }
      }
    }
    EXPECT_GT(checked, 10000) << "boundaries checked";
  }
}

// Differences are counted per value by name, over batches, and the report's sentence
// names the first value that differs with its counts.
TEST(ExactEvaluation, DifferencesNameTheirValueAndCount) {
  auto codes = [](std::vector<double> v) { return torch::tensor(v, torch::kFloat64).reshape({1, 1, 1, -1}); };
  const sq::CodeTrace exact{{"features.0.2", codes({1, 2, 3})}, {"features.1.conv.0.2", codes({0, 5})}};
  const sq::CodeTrace other{{"features.0.2", codes({1, 2, 3})}, {"features.1.conv.0.2", codes({1, 5})},
                            {"only.here", codes({7})}};
  sq::EngineAgreement a;
  a.images = 2;
  for (int batch = 0; batch < 2; ++batch) sq::accumulate_differences(other, exact, a.integer.values);
  a.integer.images_differing = 1;
  ASSERT_EQ(a.integer.values.size(), 2u);  // names in both traces only
  EXPECT_EQ(a.integer.values[1].codes, 4);
  EXPECT_EQ(a.integer.values[1].differ, 2);
  EXPECT_EQ(sq::first_difference(a.integer.values)->name, "features.1.conv.0.2");
  const nlohmann::json j = sq::agreement_to_json(a);
  EXPECT_EQ(j["integer_vs_exact"]["differ"], 2);
  EXPECT_EQ(j["integer_vs_exact"]["codes"], 10);
  const std::string said = sq::describe_comparison(j["integer_vs_exact"], "the integer graph");
  EXPECT_NE(said.find("differs from the exact evaluation on 2 of 10 codes"), std::string::npos) << said;
  EXPECT_NE(said.find("'features.1.conv.0.2' (2 of 4 codes)"), std::string::npos) << said;
  EXPECT_NE(said.find("1 images"), std::string::npos) << said;
  const std::string equal = sq::describe_comparison(j["fake_quant_vs_exact"], "the fake-quant forward");
  EXPECT_NE(equal.find("equals the exact evaluation on all 0 codes"), std::string::npos) << equal;
}

}  // namespace
