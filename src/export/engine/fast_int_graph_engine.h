// The fast integer engine: runs the same streamlined integer graph as the reference
// engine (export/engine/int_graph_engine.h) on a whole batch, bit for bit equal to it, at the speed
// of libtorch float inference.
//   Conv           libtorch's (oneDNN's) convolution over the integer codes held in
//                  float32, channels-last (NHWC: oneDNN then needs no reorders).
//                  Exact: every product and every partial sum of a dot product is an
//                  integer inside the conv's accumulator range (each term w x lies
//                  between the two extremes that range sums, and 0 lies in both), so
//                  float32 represents each one exactly while the range fits
//                  [-2^24, 2^24]; a conv whose accumulator datatype does not fit runs
//                  in float64 (exact to 2^53). oneDNN's direct and GEMM convolutions
//                  only add products; no Winograd or FFT path is taken on CPU.
//   MultiThreshold one vectorized pass over the accumulators, in place. The thresholds
//                  were found by bisection on the layer's float64 requantizer
//                  f(acc) = clamp(round((acc a_c + b_c) / s)). Any monotone step
//                  function of acc that reaches each level exactly at its threshold
//                  equals FINN's count of firing thresholds on the whole accumulator
//                  range; the engine checks that on both sides of every threshold when
//                  it is built and then evaluates, per layer, the first form that
//                  passes: round(acc a_c/s + b_c/s) (a multiply-add), f itself, or
//                  else (a graph whose requantizer does not match its thresholds) a
//                  binary search in the thresholds. Exact whatever the bit width.
//   Add            float adds of integer codes (exact).
// The reference engine stays the oracle (tests compare both on every code).
#pragma once

#include <torch/types.h>

#include <map>
#include <string>
#include <vector>

#include "export/ir/graph.h"
#include "quant/code_trace.h"

namespace sq {

class FastIntGraphEngine {
 public:
  // force_float64: run every conv in float64 (tests the wide path on small models).
  explicit FastIntGraphEngine(const ExportGraph& streamlined, bool force_float64 = false);

  // images [B, 3, H, W] float pixels -> output codes [B, C, h, w] as float32 integers;
  // `trace` (optional) receives the codes of every Quant, MultiThreshold and Add.
  torch::Tensor run(const torch::Tensor& images, CodeTrace* trace = nullptr) const;

  // Whether conv `name` accumulates in float64 (its accumulator exceeds 2^24).
  bool float64_conv(const std::string& name) const;
  // How MultiThreshold `name` runs: "multiply-add" or "divide" (a verified form of its
  // requantizer), or "search" (its thresholds).
  std::string threshold_form(const std::string& name) const;

  // One step at a time, as run() computes them (fault simulation, seu/): the steps in
  // graph order (a Conv's accumulators are its MultiThreshold's input) and step i on its
  // inputs, [B, ...] codes in steps()[i].inputs order (the images for the Quant step).
  // A MultiThreshold overwrites its input when `overwrite_input` (the caller's last use).
  struct StepInfo {
    OpType op;
    std::string name, output;
    std::vector<std::string> inputs;
  };
  std::vector<StepInfo> steps() const;
  torch::Tensor run_step(size_t i, const std::vector<torch::Tensor>& inputs, bool overwrite_input = false) const;

 private:
  enum class RequantForm { MultiplyAdd, Divide, Search };
  struct Thresholds {  // one MultiThreshold, flattened [C][L]
    int64_t levels = 0;
    double offset = 0;
    std::vector<float> t32;   // thresholds as float32 (exact where the step is float32)
    std::vector<double> t64;  // and as float64
    std::vector<uint8_t> increasing;
    // The layer's requantizer, when it equals the thresholds on every accumulator of
    // each channel's range (checked at construction): one vector pass per value.
    RequantForm form = RequantForm::Search;
    std::vector<double> mul, add;  // MultiplyAdd: a_c / s, b_c / s; Divide: a_c, b_c
    double out_scale = 1, qmin = 0, qmax = 0;
  };
  struct Step {
    OpType op = OpType::Quant;
    std::string name, output;
    std::vector<std::string> inputs;
    // Quant (the input quantizer)
    double scale = 1;
    double qmin = 0, qmax = 0;
    // Conv
    torch::Tensor weight;  // codes, float32 or float64
    int64_t stride = 1, pad = 0, groups = 1;
    bool wide = false;
    // MultiThreshold (after its conv, or alone after an add)
    Thresholds mt;
    std::vector<size_t> last_use;  // inputs no later step reads (freed after this one)
  };

  void requantize(const Thresholds& mt, torch::Tensor& acc) const;

  std::vector<Step> steps_;
  std::string input_, output_;
  std::vector<int64_t> input_shape_;
};

}  // namespace sq
