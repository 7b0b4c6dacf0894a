// The integer engine behind `eval / predict --engine int`: a quantized model's backbone
// lowered to the streamlined integer graph and run on batches of images, its codes then
// back to the features the float heads take. Two paths compute the same codes:
//   Fast      (default) export/engine/fast_int_graph_engine.h, libtorch convolutions over the codes;
//   Reference export/engine/int_graph_engine.h, plain integer loops, one image per thread: the oracle.
#pragma once

#include <torch/types.h>

#include <memory>
#include <string>

#include "export/engine/fast_int_graph_engine.h"
#include "export/engine/int_graph_engine.h"
#include "models/ursonet.h"
#include "quant/exact_evaluator.h"

namespace sq {

// What `eval` and `predict` run: torch, the model in libtorch (Float32, or for a
// quantized checkpoint its exact evaluation, quant/exact_evaluator.h), or int, the
// export's integer graph (quantized checkpoints). The two give the same codes.
enum class Engine { Torch, Integer };
// "torch" | "int"; errors name the value and what is allowed.
Engine parse_engine(const std::string& name);

enum class IntegerPath { Fast, Reference };
// "fast" | "reference"; errors name the value and what is allowed.
IntegerPath parse_integer_path(const std::string& name);

class IntGraphRunner {
 public:
  explicit IntGraphRunner(MobileURSONetImpl& model, IntegerPath path = IntegerPath::Fast);  // export + streamline
  explicit IntGraphRunner(ExportGraph streamlined, IntegerPath path = IntegerPath::Fast);

  // images [B, 3, H, W] -> output codes [B, C, h, w] (float64 integers) and their scale;
  // `trace` (fast path only) receives every value's codes.
  QuantTensor codes(const torch::Tensor& images, CodeTrace* trace = nullptr) const;
  // As the fake-quant backbone's output: float32 codes times the float32 scale.
  torch::Tensor features(const torch::Tensor& images) const;

  const IntGraphEngine& engine() const { return engine_; }  // the reference engine
  IntegerPath path() const { return path_; }

 private:
  IntGraphEngine engine_;
  std::unique_ptr<FastIntGraphEngine> fast_;  // set on the fast path
  IntegerPath path_;
};

}  // namespace sq
