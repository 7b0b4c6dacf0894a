// The quantized model's output, one definition: what `eval`, `predict`, the study, the
// sensitivity sweep and training's validation compute for a quantized checkpoint, and
// what the integer graph of the export equals bit for bit.
//   - the input pixels are quantized in float64: clamp(round(x / s), range);
//   - every convolution runs on the integer codes (input codes x weight codes) with an
//     exact accumulator: float32 where every partial sum of the layer fits [-2^24, 2^24]
//     (bounded from its weight codes and the input code range), else float64 (exact to
//     2^53); libtorch's CPU convolutions only add products (no Winograd or FFT);
//   - batch norm, the two scales and the next quantizer act on that accumulator as one
//     requantizer in float64 (quant/requantizer.h), the very function export folds
//     into thresholds;
//   - residual adds are integer adds on the block's shared scale.
// Training's fake-quant forward (the model's forward()) computes the same values in
// float32 with gradients, and can land on the other side of a code boundary where a
// value lies within float32 rounding of it; it is never used to evaluate a quantized
// checkpoint. The exact forward runs on the CPU whatever the model's device (a GPU's
// convolutions are not guaranteed exact).
#pragma once

#include <torch/types.h>

#include <string>
#include <vector>

#include "models/ursonet.h"
#include "quant/code_trace.h"
#include "quant/requantizer.h"

namespace sq {

// Applies r to accumulators [B, C, ...] (integer-valued float32 or float64): float32
// codes, channels-last.
torch::Tensor apply_requantizer(const Requantizer& r, const torch::Tensor& acc);

// Codes times the scale as float32, as the fake-quant backbone's output, on `device`.
torch::Tensor features_from_codes(const QuantTensor& q, const torch::Device& device);

class ExactEvaluator {
 public:
  // Snapshot of the model's weight codes, scales and batch norms (the model must be
  // quantized; later changes to it are not seen). force_float64: every conv in float64.
  explicit ExactEvaluator(MobileURSONetImpl& model, bool force_float64 = false);

  // images [B, 3, H, W] -> backbone output codes [B, C, h, w] (float64) and their scale;
  // `trace` (optional) receives every quantized value's codes.
  QuantTensor codes(const torch::Tensor& images, CodeTrace* trace = nullptr) const;
  // As the fake-quant backbone's output (codes * scale in float32), on the images' device.
  torch::Tensor features(const torch::Tensor& images) const;

  // Whether layer `name`'s conv accumulates in float64.
  bool float64_conv(const std::string& name) const;

 private:
  enum class Op { QuantizeInput, Layer, Requantize, Add };
  struct Step {
    Op op = Op::Layer;
    std::string name;                // its output value, as the export graph names it
    std::vector<std::string> inputs;
    std::vector<std::string> last_use;  // inputs no later step reads (freed after it)
    double scale = 1;                // QuantizeInput
    IntRange range;                  // QuantizeInput
    std::string layer;               // Layer: the conv's name
    torch::Tensor weight;            // Layer: codes [cout, cin/g, k, k], channels-last
    int64_t stride = 1, pad = 0, groups = 1;
    bool wide = false;
    Requantizer requant;  // Layer, Requantize
  };
  class Builder;
  std::vector<Step> steps_;
  std::string output_;
  double out_scale_ = 1;
};

// The fake-quant backbone (training's forward, eval mode) as codes of its last
// quantizer; `trace` (optional) receives every activation quantizer's codes.
QuantTensor fake_quant_codes(MobileURSONetImpl& model, const torch::Tensor& images, CodeTrace* trace = nullptr);

}  // namespace sq
