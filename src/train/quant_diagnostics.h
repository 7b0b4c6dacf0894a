// What a quantized model's quantizers do on real images, to catch a model that trains
// and evaluates "fine" while a quantizer is dead (every code equal) or clips heavily:
// per activation quantizer its scale, the fractions of codes at the low and high ends
// of its range, the fraction of zeros and the number of distinct codes; per layer the
// weights' relative quantization error ||Q(W) - W||^2 / ||W||^2; and whether the backbone
// output is the same for every image (a collapsed model, whose metrics are those of a
// constant predictor). `spacequant inspect` prints it; the trainer checks it after QAT
// calibration and after every epoch.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "data/loader.h"
#include "models/ursonet.h"

namespace sq {

struct QuantizerReport {
  std::string name;  // module name; ".proj" for a residual block's projection output
  int bits = 8;
  bool is_signed = false;
  double scale = 0;
  int64_t count = 0;                        // codes seen
  double low = 0, high = 0, zeros = 0;      // fractions at the range's ends and at 0
  int distinct = 0;
  bool dead() const { return count > 0 && distinct <= 1; }
  // More than kHeavyClipping of the codes at the top of the range (either end if signed).
  bool heavy_clipping() const;
};
constexpr double kHeavyClipping = 0.10;  // an MSE-calibrated 4-bit scale clips a few percent by design

struct WeightReport {
  std::string layer;
  int bits = 8;
  double relative_error = 0;
};

struct QuantReport {
  std::vector<QuantizerReport> quantizers;
  std::vector<WeightReport> weights;
  int images = 0;
  int distinct_outputs = 0;  // distinct backbone outputs over the images
  bool constant_output() const { return images > 1 && distinct_outputs <= 1; }
  // One line per dead or heavily clipping quantizer, and one for a constant output.
  std::vector<std::string> warnings() const;
  std::string to_text() const;
};
nlohmann::json quant_report_to_json(const QuantReport& r);

// Never a silently broken checkpoint: throws TrainingDiverged (train/divergence.h,
// naming the epoch, the tensor and `keeps`, the checkpoint that stays as it was) when a
// parameter holds NaN or Inf, or a learned activation scale reached its floor (the
// quantizer then emits code 0 only) or infinity, or a learned weight scale went
// negative. The trainer calls it after every epoch, before it writes a checkpoint.
// `keeps` "" (no checkpoint yet) says so.
void check_trainable_state(MobileURSONet& model, int epoch, const std::string& keeps);
// "'CKPT' keeps the state before it", or "no checkpoint was written yet" for "".
std::string kept_state(const std::string& checkpoint);

// Over the loader's first `max_batches` batches (0 = all), eval mode.
QuantReport inspect_quantization(MobileURSONet& model, DataLoader& loader, int max_batches, const torch::Device& device);

}  // namespace sq
