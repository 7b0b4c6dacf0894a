// Integer-exact evaluation of a quantized Mobile-URSONet backbone: what an integer
// dataflow accelerator computes, and the reference the export must match bit for bit.
//   - every convolution runs on the integer codes (input codes x weight codes), with an
//     exact integer accumulator (float64 holds every partial sum exactly);
//   - batch norm, the two scales and the next quantizer act on that accumulator as one
//     monotone per-channel map (Requantizer), which export turns into thresholds;
//   - residual adds are integer adds on the block's shared scale.
// The fake-quant forward computes the same in float32 and can differ only where a value
// lands within float32 rounding of a rounding tie.
#pragma once

#include <torch/types.h>

#include <vector>

#include "models/ursonet.h"
#include "quant/fake_quant.h"
#include "quant/requantizer.h"

namespace sq {

// Applies r to every element of an accumulator tensor [B, C, ...] (float64 integers).
torch::Tensor requantize(const Requantizer& r, const torch::Tensor& acc);

// Codes (integer-valued float64) of a tensor that equals codes * scale.
struct QuantTensor {
  torch::Tensor codes;
  double scale = 1;
};

enum class Engine { Torch, Integer };
// "torch" | "int"; errors name the value and what is allowed.
Engine parse_engine(const std::string& name);

// The integer backbone: the backbone output's codes and its one float scale.
QuantTensor integer_backbone(MobileURSONetImpl& model, const torch::Tensor& images);
// The fake-quant backbone's output as codes of the same last quantizer.
QuantTensor fake_quant_backbone(MobileURSONetImpl& model, const torch::Tensor& images);

// Backbone output as float features (codes * scale in float32, as the fake-quant forward).
torch::Tensor backbone_features(MobileURSONetImpl& model, const torch::Tensor& images, Engine engine);

}  // namespace sq
