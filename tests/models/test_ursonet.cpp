#include "models/ursonet.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "helpers.h"
#include "models/backbone.h"
#include "util/error.h"
#include "util/fs.h"

using ::testing::HasSubstr;

namespace {

std::map<std::string, std::vector<int64_t>> shapes(const torch::OrderedDict<std::string, torch::Tensor>& d) {
  std::map<std::string, std::vector<int64_t>> out;
  for (const auto& kv : d) out[kv.key()] = kv.value().sizes().vec();
  return out;
}

std::map<std::string, std::vector<int64_t>> shapes(const nlohmann::json& j) {
  std::map<std::string, std::vector<int64_t>> out;
  for (auto it = j.begin(); it != j.end(); ++it) out[it.key()] = it.value().get<std::vector<int64_t>>();
  return out;
}

}  // namespace

TEST(MobileURSONet, NamesAndShapesEqualTorchvisionPlusHeads) {
  SQ_REQUIRE_TORCH_REFERENCE();
  const auto ref = sq::read_json_file(sq::test::torch_reference_dir() + "/names.json");
  sq::MobileURSONet m(sq::ModelConfig{});
  EXPECT_EQ(shapes(m->named_parameters()), shapes(ref["params"]));
  EXPECT_EQ(shapes(m->named_buffers()), shapes(ref["buffers"]));
}

TEST(MobileURSONet, TableNamesAreModuleNames) {
  sq::ModelConfig c;
  c.width_mult = 0.5;
  c.ori_bins = 8;
  sq::MobileURSONet m(c);
  const auto params = m->named_parameters();
  const auto buffers = m->named_buffers();
  for (const auto& l : m->table().layers()) {
    ASSERT_TRUE(params.contains(l.name + ".weight")) << l.name;
    EXPECT_EQ(params[l.name + ".weight"].sizes().vec(),
              (std::vector<int64_t>{l.cout, l.cin / l.groups, l.k, l.k}));
    EXPECT_FALSE(params.contains(l.name + ".bias")) << l.name;
    EXPECT_TRUE(params.contains(l.bn_name + ".bias")) << l.bn_name;
    EXPECT_TRUE(buffers.contains(l.bn_name + ".running_var")) << l.bn_name;
    EXPECT_TRUE(buffers.contains(l.bn_name + ".num_batches_tracked")) << l.bn_name;
  }
  EXPECT_EQ(params["ori.1.weight"].sizes().vec(), (std::vector<int64_t>{512, 1280}));
  EXPECT_EQ(params["pos.0.weight"].sizes().vec(), (std::vector<int64_t>{3, 1280}));
  int64_t backbone_params = 0;
  for (const auto& p : m->features->parameters()) backbone_params += p.numel();
  EXPECT_EQ(backbone_params, m->table().total_params());
}

TEST(MobileURSONet, ForwardShapes) {
  sq::ModelConfig c;
  c.ori_bins = 4;
  c.width_mult = 0.35;
  c.image_h = 97;
  c.image_w = 131;
  sq::MobileURSONet m(c);
  m->eval();
  torch::NoGradGuard no_grad;
  auto x = torch::rand({2, 3, 97, 131});
  auto [ori, pos] = m->forward(x);
  EXPECT_EQ(ori.sizes().vec(), (std::vector<int64_t>{2, 64}));
  EXPECT_EQ(pos.sizes().vec(), (std::vector<int64_t>{2, 3}));
  const auto& last = m->table().at(51);
  EXPECT_EQ(m->backbone(x).sizes().vec(), (std::vector<int64_t>{2, last.cout, last.out_h, last.out_w}));
  try {
    m->forward(torch::rand({3, 97, 131}));
    FAIL() << "no error";
  } catch (const sq::Error& e) {
    EXPECT_THAT(e.what(), HasSubstr("[batch, 3, H, W]"));
  }
}

TEST(MobileURSONet, TorchvisionInitialization) {
  torch::manual_seed(3);
  sq::MobileURSONet m(sq::ModelConfig{});
  const auto p = m->named_parameters();
  // kaiming normal, fan_out: std = sqrt(2 / (cout * k * k))
  const auto& w = p["features.18.0.weight"];  // 1280 x 320 x 1 x 1
  EXPECT_NEAR(w.std().item<double>(), std::sqrt(2.0 / 1280), 0.002);
  const auto& dw = p["features.2.conv.1.0.weight"];  // 96 x 1 x 3 x 3
  EXPECT_NEAR(dw.std().item<double>(), std::sqrt(2.0 / (96 * 9)), 0.005);
  EXPECT_TRUE(torch::equal(p["features.5.conv.1.1.weight"], torch::ones({192})));
  EXPECT_TRUE(torch::equal(p["features.5.conv.1.1.bias"], torch::zeros({192})));
  EXPECT_NEAR(p["ori.1.weight"].std().item<double>(), 0.01, 0.0005);
  EXPECT_EQ(p["ori.1.bias"].abs().max().item<float>(), 0.0f);
  EXPECT_EQ(p["pos.0.bias"].abs().max().item<float>(), 0.0f);
}

TEST(MobileURSONet, ResidualBlocksAddTheirInput) {
  sq::MobileURSONet m(sq::ModelConfig{});
  m->eval();
  // Block 3 (24 -> 24, stride 1) adds its input; block 2 (16 -> 24, stride 2) does not.
  auto b3 = m->features[3]->as<sq::InvertedResidualImpl>();
  auto b2 = m->features[2]->as<sq::InvertedResidualImpl>();
  ASSERT_NE(b3, nullptr);
  ASSERT_NE(b2, nullptr);
  EXPECT_TRUE(b3->residual);
  EXPECT_FALSE(b2->residual);
  torch::NoGradGuard no_grad;
  for (auto& t : b3->conv->parameters()) t.zero_();  // conv(x) = 0 ...
  auto x = torch::rand({1, 24, 8, 8});
  EXPECT_TRUE(torch::allclose(b3->forward(x), x));  // ... so the block is the identity
}

TEST(MobileURSONet, ReLU6ClampsActivations) {
  sq::MobileURSONet m(sq::ModelConfig{});
  m->eval();
  torch::NoGradGuard no_grad;
  auto first = m->features[0]->as<sq::ConvNormActImpl>();
  ASSERT_NE(first, nullptr);
  auto y = first->forward(torch::rand({1, 3, 32, 32}) * 100);
  EXPECT_LE(y.max().item<float>(), 6.0f);
  EXPECT_GE(y.min().item<float>(), 0.0f);
}

TEST(MobileURSONet, OrientationHeadIsDropoutThenLinear) {
  sq::ModelConfig c;
  c.ori_bins = 4;
  c.dropout = 0.5;
  sq::MobileURSONet m(c);
  auto drop = m->ori[0]->as<torch::nn::DropoutImpl>();
  ASSERT_NE(drop, nullptr);
  EXPECT_EQ(drop->options.p(), 0.5);
  ASSERT_NE(m->ori[1]->as<torch::nn::LinearImpl>(), nullptr);
  ASSERT_NE(m->pos[0]->as<torch::nn::LinearImpl>(), nullptr);
  torch::NoGradGuard no_grad;
  auto f = torch::ones({1, 1280});
  m->eval();
  auto a = m->ori->forward(f);
  EXPECT_TRUE(torch::equal(a, m->ori->forward(f)));
  m->train();
  EXPECT_FALSE(torch::allclose(a, m->ori->forward(f)));
}

TEST(ModelConfig, JsonRoundTripAndErrors) {
  sq::ModelConfig c;
  c.width_mult = 0.75;
  c.ori_bins = 8;
  c.image_h = 96;
  c.image_w = 128;
  const auto back = sq::model_config_from_json(sq::model_config_to_json(c), "x");
  EXPECT_EQ(back.width_mult, 0.75);
  EXPECT_EQ(back.ori_bins, 8);
  EXPECT_EQ(back.image_h, 96);
  EXPECT_EQ(back.image_w, 128);
  EXPECT_EQ(back.dropout, 0.2);
  try {
    sq::model_config_from_json({{"width", 1.0}}, "ckpt.pt");
    FAIL() << "no error";
  } catch (const sq::Error& e) {
    EXPECT_THAT(e.what(), HasSubstr("ckpt.pt"));
    EXPECT_THAT(e.what(), HasSubstr("'width'"));
    EXPECT_THAT(e.what(), HasSubstr("width_mult"));
  }
  EXPECT_THROW(sq::model_config_from_json({{"ori_bins", 2.5}}, "x"), sq::Error);
  EXPECT_THROW(sq::model_config_from_json({{"ori_bins", 1}}, "x"), sq::Error);
  EXPECT_THROW(sq::model_config_from_json(nlohmann::json::array(), "x"), sq::Error);
}

// The batch norm the backbone is built with: torch's, unless its statistics are summed
// over processes; with a one-process sum its forward, gradients and running statistics
// are torch's BatchNorm2d's; in evaluation it is torch's.
TEST(SyncableBatchNorm, WithAOneProcessSumItIsTorchBatchNorm) {
  torch::manual_seed(3);
  const auto opts = torch::nn::BatchNorm2dOptions(5).eps(1e-5).momentum(0.1);
  sq::SyncableBatchNorm2d s(opts);
  torch::nn::BatchNorm2d t(opts);
  {
    torch::NoGradGuard g;
    s->weight.uniform_(0.5, 1.5);
    s->bias.uniform_(-1, 1);
    t->weight.copy_(s->weight);
    t->bias.copy_(s->bias);
  }
  ASSERT_EQ(sq::set_batch_norm_sync(*s, [](const torch::Tensor& x) { return x; }), 1);
  const auto x = torch::randn({4, 5, 3, 3}) * 3 + 1;
  auto xs = x.clone().requires_grad_(), xt = x.clone().requires_grad_();
  const auto w = torch::randn({4, 5, 3, 3});
  auto ys = s->forward(xs), yt = t->forward(xt);
  EXPECT_TRUE(torch::allclose(ys, yt, 1e-4, 1e-5));
  (ys * w).sum().backward();
  (yt * w).sum().backward();
  EXPECT_TRUE(torch::allclose(xs.grad(), xt.grad(), 1e-4, 1e-5));
  EXPECT_TRUE(torch::allclose(s->weight.grad(), t->weight.grad(), 1e-4, 1e-5));
  EXPECT_TRUE(torch::allclose(s->running_mean, t->running_mean, 1e-5, 1e-6));
  EXPECT_TRUE(torch::allclose(s->running_var, t->running_var, 1e-5, 1e-6));
  EXPECT_EQ(s->num_batches_tracked.item<int64_t>(), 1);
  // Not the identity: the statistics were used (the output is normalized).
  EXPECT_NEAR(((ys - s->bias.view({1, 5, 1, 1})) / s->weight.view({1, 5, 1, 1})).mean().item<double>(), 0.0, 1e-4);
  s->eval();
  t->eval();
  EXPECT_TRUE(torch::allclose(s->forward(x), t->forward(x), 1e-5, 1e-6));
}

// Data flows one way: quantization wraps the model (quant/quantized_ursonet.h), so no
// file of src/models/ includes src/quant/.
TEST(Architecture, ModelsDoNotIncludeQuant) {
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(std::string(SPACEQUANT_SOURCE_DIR) + "/src/models")) {
    std::ifstream in(entry.path());
    std::string line;
    int n = 0;
    while (std::getline(in, line)) {
      ++n;
      EXPECT_EQ(line.find("#include \"quant/"), std::string::npos) << entry.path().string() << ":" << n << ": " << line;
    }
    ++files;
  }
  EXPECT_GE(files, 10);
}
