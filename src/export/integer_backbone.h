// The integer reference engine behind `eval / predict --engine int`: a quantized
// model's backbone lowered to the streamlined integer graph and run on batches of
// images (one image per thread), its codes then back to the features the float heads
// take.
#pragma once

#include <torch/types.h>

#include "export/int_engine.h"
#include "models/ursonet.h"
#include "quant/integer_engine.h"

namespace sq {

// Output codes and their scale as the fake-quant backbone's output: float32 codes
// times the float32 scale, on `device`.
torch::Tensor features_from_codes(const QuantTensor& q, const torch::Device& device);

class IntegerBackbone {
 public:
  explicit IntegerBackbone(MobileURSONetImpl& model);  // export graph + streamline
  explicit IntegerBackbone(ExportGraph streamlined);

  // images [B, 3, H, W] -> output codes [B, C, h, w] (float64 integers) and their scale.
  QuantTensor codes(const torch::Tensor& images) const;
  // As the fake-quant backbone's output: float32 codes times the float32 scale.
  torch::Tensor features(const torch::Tensor& images) const;

  const IntegerEngine& engine() const { return engine_; }

 private:
  IntegerEngine engine_;
};

}  // namespace sq
