// The integer reference engine: runs a streamlined export graph on one image with
// integer arithmetic alone after the input quantizer (the pixels' only float step):
//   Conv           integer codes x integer weights, int32 accumulators where the
//                  accumulator's datatype fits 32 bits, int64 otherwise;
//   MultiThreshold threshold comparisons (FINN's semantics, direction per channel);
//   Add            integer adds.
// It is what an FPGA generator's pipeline must compute; the float heads run after it on
// codes * scale. No libtorch: export/engine/int_graph_runner.h runs it on batches of tensors.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "export/ir/graph.h"

namespace sq {

// The least and greatest value a tensor took (to check the datatypes by running).
struct ObservedRange {
  int64_t lo = INT64_MAX, hi = INT64_MIN;
  void add(int64_t v) {
    lo = v < lo ? v : lo;
    hi = v > hi ? v : hi;
  }
};
using ObservedRanges = std::map<std::string, ObservedRange>;

class IntGraphEngine {
 public:
  explicit IntGraphEngine(ExportGraph graph);  // must be streamlined

  // image: [3, H, W] float pixels (the input quantizer's domain). Returns the output
  // codes [C, h, w]; `observed` (optional) receives every value's range, accumulators
  // included.
  std::vector<int32_t> run(const float* image, ObservedRanges* observed = nullptr) const;

  // The input quantizer's codes of an image [3, H, W] (what an accelerator is fed).
  std::vector<int32_t> quantize_input(const float* image) const;

  const ExportGraph& graph() const { return g_; }
  const Value& output() const { return g_.value(g_.output); }
  // Whether a conv accumulates in int64 (its accumulator needs more than 32 bits).
  bool wide_accumulator(const std::string& conv) const;

 private:
  ExportGraph g_;
};

}  // namespace sq
