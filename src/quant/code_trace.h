// Codes of every quantized value of a backbone forward, named as the export graph names
// them, to find where two evaluations part: the quantizer's module name
// ("features.3.conv.0.2", "features.18.0.input_quant"), a residual block's shared
// quantizer on its projection output with ".proj", a residual add "features.N.add".
#pragma once

#include <torch/types.h>

#include <map>
#include <string>
#include <vector>

namespace sq {

class ActQuantizerImpl;

// Integer codes (integer-valued float tensors) of a value equal to codes * scale.
struct QuantTensor {
  torch::Tensor codes;
  double scale = 1;
};

struct NamedCodes {
  std::string name;
  torch::Tensor codes;  // [B, C, h, w], any float dtype and memory format
};
using CodeTrace = std::vector<NamedCodes>;

// How many codes of one value differ between two evaluations (summed over batches).
struct CodeDifference {
  std::string name;
  int64_t codes = 0, differ = 0;
};
// Adds the differences of the values both traces hold, in a's order, to `into` (one
// entry per name, created on first sight).
void accumulate_differences(const CodeTrace& a, const CodeTrace& b, std::vector<CodeDifference>& into);
// The first value with differing codes, or nullptr.
const CodeDifference* first_difference(const std::vector<CodeDifference>& d);
int64_t total_differing(const std::vector<CodeDifference>& d);

// While alive, records every activation quantizer's output codes that the fake-quant
// forward computes on this thread, named by `names` (module -> name; a second use of the
// same quantizer in one forward, a residual's projection, gets ".proj").
class ActQuantRecorder {
 public:
  explicit ActQuantRecorder(std::map<const ActQuantizerImpl*, std::string> names);
  ~ActQuantRecorder();
  ActQuantRecorder(const ActQuantRecorder&) = delete;
  ActQuantRecorder& operator=(const ActQuantRecorder&) = delete;

  static ActQuantRecorder* current();
  void record(const ActQuantizerImpl& q, const torch::Tensor& values, double scale);
  CodeTrace take();

 private:
  std::map<const ActQuantizerImpl*, std::string> names_;
  std::map<const ActQuantizerImpl*, int> uses_;
  CodeTrace trace_;
  ActQuantRecorder* previous_;
};

}  // namespace sq
