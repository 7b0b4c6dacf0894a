// Scoring a model on a dataset split: the pose metrics of a model, a checkpoint or the
// constant predictor every trained model must beat, and which images a checkpoint's
// split names. Training validates with it; export/, seu/, sensitivity/ and eval score
// with it.
#pragma once

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "data/dataset.h"
#include "data/loader.h"
#include "models/ursonet.h"
#include "train/metrics.h"
#include "train/orientation.h"

namespace sq {

// Evaluation without augmentation; `predictions` (optional) receives one pose per image.
// A quantized model's backbone runs its exact evaluation (quant/exact_evaluator.h), a
// Float32 model its forward. `backbone` (optional) replaces either, e.g. by the integer
// graph (export/engine/int_graph_runner.h) or the HLS C simulation; the model's float
// heads run on its output.
using BackboneFn = std::function<torch::Tensor(const torch::Tensor& images)>;
PoseMetrics evaluate(MobileURSONet& model, DataLoader& loader, const OrientationBins& bins,
                     const torch::Device& device, std::vector<Prediction>* predictions = nullptr,
                     const BackboneFn& backbone = {});
// The sums behind evaluate(), which a data-parallel job adds over its ranks.
MetricsAccumulator accumulate_metrics(MobileURSONet& model, DataLoader& loader, const OrientationBins& bins,
                                      const torch::Device& device, std::vector<Prediction>* predictions = nullptr,
                                      const BackboneFn& backbone = {});

// A checkpoint's evaluate() on `samples` at its own input size and orientation bins,
// batch, workers and device as given.
struct CheckpointEvalOptions {
  int batch = 16;
  int workers = -1;  // -1: from the process's CPUs
  std::string device = "cpu";
};
PoseMetrics evaluate_checkpoint(const std::string& path, const std::vector<Sample>& samples, const Camera& camera,
                                const CheckpointEvalOptions& how, std::vector<Prediction>* predictions = nullptr,
                                const BackboneFn& backbone = {});

// The reference every trained model must beat: the mean training position and the
// training orientation with the least mean angular error to all training orientations.
struct ConstantPredictor {
  Pose pose;
};
ConstantPredictor fit_constant_predictor(const std::vector<Sample>& train);
PoseMetrics evaluate_constant(const ConstantPredictor& p, const std::vector<Sample>& samples);

// Row i of q [B, 4] (scalar first) and t [B, 3] (a batch's labels, a head's output) as a Pose.
Pose pose_from_row(const torch::Tensor& q, const torch::Tensor& t, int64_t i);

// The evaluation split of a checkpoint: the split.json beside it (a run directory) when
// there is one, else the dataset's deterministic split with the default seed.
std::vector<Sample> samples_for_split(const Dataset& ds, const std::string& checkpoint_path,
                                      const std::string& split);

}  // namespace sq
