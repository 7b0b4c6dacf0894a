// The quantized Mobile-URSONet: structure from the bit-width config, shared residual
// scales, checkpoint round trip, and the requantizer's rounding.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>

#include "models/ursonet.h"
#include "quant/exact_evaluator.h"
#include "quant/fake_quant.h"
#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"
#include "train/checkpoint.h"
#include "support/quant_models.h"

namespace fs = std::filesystem;

namespace {

using namespace sq::test;

TEST(QuantModel, PaperConfigGivesTheBitsPerLayer) {
  const auto c = small_config();
  sq::MobileURSONet m = sq::make_ursonet(c, bits_of("paper", c));
  std::vector<int> wbits;
  for (auto& mod : m->modules(false))
    if (auto* conv = mod->as<sq::QuantConv2dImpl>()) wbits.push_back(conv->weight_quant->bits());
  ASSERT_EQ(wbits.size(), 52u);
  EXPECT_EQ(wbits[0], 4);
  EXPECT_EQ(wbits[1], 6);
  EXPECT_EQ(wbits[2], 4);
  for (size_t i = 3; i < wbits.size(); ++i) EXPECT_EQ(wbits[i], 3) << "layer " << i;
  const auto acts = sq::act_quantizers(*m);
  // input + 35 post-ReLU (every conv but the 17 projections) + 17 block + 1 before the last conv
  ASSERT_EQ(acts.size(), 54u);
  int input = 0, shared = 0;
  for (const auto& q : acts) {
    if (!q->options().learned) {
      ++input;
      EXPECT_EQ(q->options().bits, 8);
      EXPECT_DOUBLE_EQ(q->scale_value(), static_cast<double>(1.0f / 255));
    } else {
      EXPECT_EQ(q->options().bits, 4);
      shared += q->options().is_signed;
    }
  }
  EXPECT_EQ(input, 1);
  EXPECT_EQ(shared, 18);
  // Float32 weights load by name: the quantized model has every float tensor.
  sq::MobileURSONet f(c);
  auto qp = m->named_parameters(true);
  for (const auto& p : f->named_parameters(true)) EXPECT_NE(qp.find(p.key()), nullptr) << p.key();
}

TEST(QuantModel, BothAddendsOfEveryResidualAddShareOneScale) {
  const auto c = small_config();
  auto m = trained_like("w4a4", c);
  torch::NoGradGuard g;
  auto x = pixels(2, c, 2);
  int residual_blocks = 0;
  for (const auto& child : m->features->children()) {
    if (auto* block = child->as<sq::QuantInvertedResidualImpl>()) {
      if (block->residual) {
        ++residual_blocks;
        const double s = block->shared_quant->scale_value();
        const auto xq = block->shared_quant->forward(x);
        const auto yq = block->shared_quant->forward(block->conv->forward(xq));
        for (const auto& t : {xq, yq}) {
          const auto codes = t.to(torch::kDouble) / s;
          EXPECT_LT((codes - codes.round()).abs().max().item<double>(), 1e-3);
          EXPECT_GT(codes.abs().max().item<double>(), 1);  // not all zero
        }
        EXPECT_TRUE(torch::equal(block->forward(x), xq + yq));
      }
    }
    x = child->as<sq::QuantInvertedResidualImpl>() ? child->as<sq::QuantInvertedResidualImpl>()->forward(x)
                                                   : child->as<sq::ConvNormActImpl>()->forward(x);
  }
  EXPECT_EQ(residual_blocks, 10);  // MobileNetV2's residual blocks
}

TEST(QuantModel, CheckpointRoundTripGivesIdenticalOutputs) {
  const auto c = small_config();
  for (const std::string preset : {"paper", "w1a2", "learned"}) {
    auto m = trained_like(preset, c);
    const std::string path = (fs::temp_directory_path() / ("sq_quant_ckpt_" + preset + ".pt")).string();
    sq::CheckpointMeta meta;
    meta.model = c;
    sq::save_checkpoint(path, m, meta);
    auto loaded = sq::load_checkpoint(path);
    EXPECT_EQ(loaded.meta.bits, sq::model_bits(*m).to_json());
    ASSERT_TRUE(loaded.model->quantized());
    loaded.model->eval();
    torch::NoGradGuard g;
    const auto x = pixels(2, c, 3);
    auto [la, pa] = m->forward(x);
    auto [lb, pb] = loaded.model->forward(x);
    EXPECT_TRUE(torch::equal(la, lb)) << preset;
    EXPECT_TRUE(torch::equal(pa, pb)) << preset;
  }
}

TEST(Requantizer, IsMonotoneAndRoundsHalfToEvenInEveryForm) {
  sq::Requantizer r;
  r.a = {0.5, -0.5};
  r.b = {0.0, 0.25};
  r.out_scale = 1.0;
  r.range = sq::int_range(4, false, false);
  // channel 0: acc 1 -> 0.5 -> 0 (tie to even), acc 3 -> 1.5 -> 2, acc 100 -> 15 (clamped)
  EXPECT_EQ(r.apply_one(0, 1), 0);
  EXPECT_EQ(r.apply_one(0, 3), 2);
  EXPECT_EQ(r.apply_one(0, 100), 15);
  // channel 1 (negative gamma): decreasing in acc, clamped at 0
  EXPECT_EQ(r.apply_one(1, -4.5), 2);  // 2.25 + 0.25 = 2.5 -> 2
  EXPECT_EQ(r.apply_one(1, 10), 0);
  // The vectorized kernel (float64 and float32 accumulators) rounds the same ties.
  const auto expected = torch::tensor({0.0, 2.0, 15.0, 2.0, 0.0, 0.0}, torch::kFloat).reshape({1, 2, 3, 1});
  for (auto dtype : {torch::kDouble, torch::kFloat}) {
    const auto acc = torch::tensor({1.0, 3.0, 100.0, -4.5, 10.0, 0.0}, dtype).reshape({1, 2, 3, 1});
    EXPECT_TRUE(torch::equal(sq::apply_requantizer(r, acc), expected)) << dtype;
  }
  // Every tie of a long run: half to even, as apply_one and the fake quantizer.
  sq::Requantizer half;
  half.a = {0.5};
  half.b = {0.0};
  half.out_scale = 1.0;
  half.range = sq::int_range(8, true, false);
  const auto acc = torch::arange(-255, 256, torch::kFloat).reshape({1, 1, 1, -1});
  const auto got = sq::apply_requantizer(half, acc);
  const auto fake = sq::fake_quant_per_tensor(acc * 0.5f, torch::ones({}), half.range);
  for (int64_t i = 0; i < acc.numel(); ++i) {
    const float v = acc.flatten()[i].item<float>();
    ASSERT_EQ(got.flatten()[i].item<float>(), static_cast<float>(half.apply_one(0, v))) << v;
    ASSERT_EQ(got.flatten()[i].item<float>(), std::min(127.0f, std::nearbyint(v * 0.5f))) << v;  // 127.5 -> 128 -> 127
  }
  EXPECT_TRUE(torch::equal(got, fake));
  EXPECT_EQ(got.flatten()[256].item<float>(), 0.0f);   // acc 1: 0.5 -> 0
  EXPECT_EQ(got.flatten()[258].item<float>(), 2.0f);   // acc 3: 1.5 -> 2
  EXPECT_EQ(got.flatten()[254].item<float>(), 0.0f);   // acc -1: -0.5 -> -0
}

}  // namespace
