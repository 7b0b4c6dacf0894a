// The cheap sensitivity estimators beside the paper's QAT sweep (sensitivity/sweep.h),
// on the same layer axis and written as the same rows:
//   PtqProbe         post-training probe: the int8 model with one layer's weights (or
//                    activations) lowered, batch norm re-estimated on a few hundred
//                    training images (cumulative average, as AdaBN), then the validation
//                    ESA and loss. Seconds per layer. Baseline repeats re-estimate on
//                    another subset: their spread is the method's noise. ptq-raw: no
//                    re-estimation, the probe's raw effect (batch norm as trained: what a
//                    Hessian's Taylor expansion predicts).
//   hessian_rows     HAWQ-V2: Omega_l(b) = Tr(H_l) / n_l * ||Q_b(W_l) - W_l||^2 with the
//                    trace from Hutchinson's estimator, E[v^T H v] over Rademacher v, H v by
//                    double backward of the Float32 loss; one pass gives every layer. The
//                    predicted increase at every weight bit width 1..8, and its standard
//                    error from the spread of the Hutchinson samples.
//                    hessian-int8: the trace on the int8 QAT model (fake quantizers on,
//                    straight through) and the error left after the per-channel rescale
//                    batch norm absorbs: min_a ||a Q_b(W_c) - Q_8(W_c)||^2 per output channel
//                    (a binarized weight's scale is free under batch norm).
#pragma once

#include <torch/types.h>

#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "sensitivity/results.h"

namespace sq {

struct EstimatorConfig {
  std::string data;   // ROOT[:DOMAIN]
  std::string init;   // ptq: the int8 QAT checkpoint (a Float32 one is calibrated to int8 first); hessian: any
  ModelConfig model;  // image size from here when set, width and bins from init
  uint64_t split_seed = 1001;  // the split the QAT runs use
  int batch = 16;
  int ptq_images = 256;        // batch-norm re-estimation images
  int calib_steps = 8;         // ptq from a Float32 init: calibration batches
  int hessian_samples = 32;    // Hutchinson samples (one Rademacher vector per batch)
  int workers = 2;
  std::string device = "cpu";
};

class PtqProbe {
 public:
  // `method` ptq or ptq-raw (no batch-norm re-estimation).
  PtqProbe(const EstimatorConfig& c, const BitWidthConfig& base, SweepMethod method = SweepMethod::Ptq);
  ~PtqProbe();
  // The base config with `row`'s probe applied to its layer (none for a baseline);
  // `repeat` picks the re-estimation subset. Fills the row's metrics and val_loss.
  SweepRow measure(SweepRow row, const BitWidthConfig& bits);

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Hutchinson's estimator: for each of `samples` calls of `loss` (a fresh batch each), a
// Rademacher v over all `params` and v_p^T (H v)_p per parameter tensor p, H v by double
// backward. Returns [param][sample]; the mean over samples estimates Tr(H_pp).
std::vector<std::vector<double>> hutchinson_samples(const std::function<torch::Tensor()>& loss,
                                                    const std::vector<torch::Tensor>& params, int samples);

// ||Q_b(W) - W||^2 over the weight tensor (the stats-scale quantizer of `bits`), or with
// `rescaled` the error from Q_8(W) to alpha_c Q_b(W_c) with the best alpha_c per output
// channel, summed over the channels.
double quantization_error(const torch::Tensor& w, int bits, bool rescaled);

// One row per layer of `layers` for a weight probe of `probe_bits` by `method` (hessian or
// hessian-int8); `repeat` picks other batches and Rademacher vectors (a test-retest);
// `baseline` receives the validation loss (and ESA) of the model the Hessian is of.
std::vector<SweepRow> hessian_rows(const EstimatorConfig& c, SweepMethod method, const std::vector<int>& layers,
                                   int probe_bits, const std::string& base, int repeat, SweepRow* baseline);

}  // namespace sq
