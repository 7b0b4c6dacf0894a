// Quantized models for tests: a small config, presets, random pixels, and batch-norm
// statistics as a trained network has them (negative gammas) with calibrated scales.
#pragma once

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include "models/ursonet.h"
#include "quant/quant_backbone.h"

namespace sq::test {

inline sq::ModelConfig small_config() {
  sq::ModelConfig c;
  c.width_mult = 0.5;
  c.ori_bins = 4;
  c.image_h = 64;
  c.image_w = 80;
  return c;
}

// A preset, or "learned": 4-bit weights with learned scales.
inline sq::BitWidthConfig bits_of(const std::string& preset, const sq::ModelConfig& c) {
  const auto table = sq::LayerTable::build(c);
  if (preset != "learned") return sq::BitWidthConfig::preset(preset, table);
  const nlohmann::json j = {{"format", sq::BitWidthConfig::kFormat},
                            {"default", {{"weight_bits", 4}, {"act_bits", 4}}},
                            {"weight_scale", "learned"}};
  return sq::BitWidthConfig::from_json(j, table, "learned");
}

inline torch::Tensor pixels(int batch, const sq::ModelConfig& c, uint64_t seed) {
  torch::manual_seed(seed);
  return torch::randint(0, 256, {batch, 3, c.image_h, c.image_w}).to(torch::kFloat) / 255;
}

// Batch-norm statistics as a trained network has them (some gammas negative), then
// calibrated activation scales: the integer engine must handle both directions.
inline sq::MobileURSONet trained_like(const std::string& preset, const sq::ModelConfig& c) {
  torch::manual_seed(11);
  sq::MobileURSONet m(c, bits_of(preset, c));
  {
    torch::NoGradGuard g;
    for (auto& mod : m->modules(false)) {
      if (auto* bn = mod->as<torch::nn::BatchNorm2dImpl>()) {
        bn->weight.copy_(torch::randn_like(bn->weight) * 0.5 + 0.6);
        bn->bias.copy_(torch::randn_like(bn->bias) * 0.2);
        bn->running_mean.copy_(torch::randn_like(bn->running_mean) * 0.1);
        bn->running_var.copy_(torch::rand_like(bn->running_var) * 2 + 0.5);
      }
    }
  }
  m->eval();
  sq::start_calibration(*m);
  {
    torch::NoGradGuard g;
    m->forward(pixels(4, c, 1));
  }
  EXPECT_EQ(sq::finish_calibration(*m), static_cast<int>(sq::act_quantizers(*m).size()) - 1);  // all but the input
  return m;
}

// `bits` everywhere except two binarized layers (a depthwise and a projection),
// activation scales calibrated.
inline sq::MobileURSONet binarized_model(const sq::ModelConfig& c, int bits) {
  const nlohmann::json j = {{"format", sq::BitWidthConfig::kFormat},
                            {"default", {{"weight_bits", bits}, {"act_bits", bits}}},
                            {"layers", {{"4", {{"weight_bits", 1}}}, {"5", {{"weight_bits", 1}}}}}};
  torch::manual_seed(3);
  sq::MobileURSONet m(c, sq::BitWidthConfig::from_json(j, sq::LayerTable::build(c), "binarized"));
  m->eval();
  sq::start_calibration(*m);
  {
    torch::NoGradGuard g;
    m->forward(pixels(4, c, 1));
  }
  sq::finish_calibration(*m);
  return m;
}

}  // namespace sq::test
