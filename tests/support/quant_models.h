// Quantized models for tests: a small config, presets, random pixels, and batch-norm
// statistics as a trained network has them (negative gammas) with calibrated scales.
#pragma once

#include <gtest/gtest.h>
#include <torch/torch.h>

#include <nlohmann/json.hpp>

#include "models/ursonet.h"
#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"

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

// Smooth random images (random blobs at 1/8 resolution, bilinear upsampling): pooled
// features then differ from image to image as on photographs, where i.i.d. noise pixels
// would average out.
inline torch::Tensor blob_images(int batch, const sq::ModelConfig& c, uint64_t seed) {
  torch::manual_seed(seed);
  const auto low = torch::randn({batch, 3, std::max(1, c.image_h / 8), std::max(1, c.image_w / 8)}) * 1.5;
  namespace F = torch::nn::functional;
  return torch::sigmoid(F::interpolate(low, F::InterpolateFuncOptions()
                                                .size(std::vector<int64_t>{c.image_h, c.image_w})
                                                .mode(torch::kBilinear)
                                                .align_corners(false)));
}

// A network as training leaves one: batch-norm affine parameters with some gammas
// negative, running statistics those of the data (one pass on batch statistics, as
// BN recalibration does), activation scales calibrated on the same pass. Every layer's
// codes then spread over its range and every image gets its own pose.
inline sq::MobileURSONet trained_like(const sq::BitWidthConfig& bits, const sq::ModelConfig& c) {
  torch::manual_seed(11);
  sq::MobileURSONet m = sq::make_ursonet(c, bits);
  std::vector<sq::SyncableBatchNorm2dImpl*> bns;
  {
    torch::NoGradGuard g;
    for (auto& mod : m->modules(false)) {
      if (auto* bn = mod->as<sq::SyncableBatchNorm2dImpl>()) {
        bn->weight.copy_(torch::randn_like(bn->weight) * 0.5 + 0.6);
        bn->bias.copy_(torch::randn_like(bn->bias) * 0.2);
        bn->options.momentum(1.0);  // running statistics := this batch's
        bns.push_back(bn);
      }
    }
  }
  m->train();
  sq::start_calibration(*m);
  {
    torch::NoGradGuard g;
    m->forward(blob_images(16, c, 1));
  }
  EXPECT_EQ(sq::finish_calibration(*m), static_cast<int>(sq::act_quantizers(*m).size()) - 1);  // all but the input
  for (auto* bn : bns) bn->options.momentum(0.1);
  m->eval();
  return m;
}

inline sq::MobileURSONet trained_like(const std::string& preset, const sq::ModelConfig& c) {
  return trained_like(bits_of(preset, c), c);
}

// A mixed map as allocation writes one: weight bits 2..8 and activation bits 3..8 varying
// layer by layer (no two neighbours alike).
inline sq::BitWidthConfig mixed_map(const sq::ModelConfig& c) {
  const auto table = sq::LayerTable::build(c);
  const int weight_bits[] = {2, 3, 4, 6, 8}, act_bits[] = {3, 4, 6, 8};
  nlohmann::json layers = nlohmann::json::object();
  for (const auto& l : table.layers())
    layers[std::to_string(l.index)] = {{"weight_bits", weight_bits[l.index % 5]}, {"act_bits", act_bits[l.index % 4]}};
  const nlohmann::json j = {{"format", sq::BitWidthConfig::kFormat},
                            {"default", {{"weight_bits", 8}, {"act_bits", 8}}},
                            {"layers", layers}};
  return sq::BitWidthConfig::from_json(j, table, "mixed map");
}

// `bits` everywhere except two binarized layers (a depthwise and a projection),
// activation scales calibrated.
inline sq::BitWidthConfig binarized_map(const sq::ModelConfig& c, int bits) {
  const nlohmann::json j = {{"format", sq::BitWidthConfig::kFormat},
                            {"default", {{"weight_bits", bits}, {"act_bits", bits}}},
                            {"layers", {{"4", {{"weight_bits", 1}}}, {"5", {{"weight_bits", 1}}}}}};
  return sq::BitWidthConfig::from_json(j, sq::LayerTable::build(c), "binarized");
}

inline sq::MobileURSONet binarized_model(const sq::ModelConfig& c, int bits) {
  torch::manual_seed(3);
  sq::MobileURSONet m = sq::make_ursonet(c, binarized_map(c, bits));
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
