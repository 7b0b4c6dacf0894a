// Float32 training of Mobile-URSONet: plain free functions over a config struct.
// Data flows one way: dataset -> loader -> model -> loss -> SGD; each epoch ends with a
// validation pass and an atomic checkpoint, so a run can always be resumed exactly.
#pragma once

#include <cstdint>
#include <functional>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "data/augment.h"
#include "data/dataset.h"
#include "data/loader.h"
#include "models/ursonet.h"
#include "quant/act_quantizer.h"
#include "train/metrics.h"
#include "train/orientation.h"

namespace sq {

struct TrainConfig {
  std::string data;      // ROOT[:DOMAIN]
  std::string out;       // run directory
  std::string init;      // optional checkpoint to start from
  std::string bits = "float";  // bit-width preset or JSON path (docs/bitwidth-config.md); not float = QAT
  int calib_steps = 8;   // QAT: batches that initialize the activation scales
  std::string calibration = "mse";  // QAT: how (quant/act_quantizer.h): mse or percentile
  ModelConfig model;     // width, ori bins, image size
  int epochs = 12;
  int batch = 8;
  double lr = 0.01;
  double momentum = 0.9;
  double weight_decay = 4e-5;
  std::vector<double> milestones = {0.5, 0.75};  // fractions of `epochs` (< 1) or epoch numbers
  double gamma = 0.1;                            // MultiStepLR factor
  double beta = 1.0;                             // orientation loss weight
  double ori_smooth = 3.0;                       // soft-label smoothing s
  uint64_t seed = 1001;                          // split, shuffling, augmentation, init
  uint64_t split_seed = 0;                       // the split's own seed (0 = seed): repeats on one split
  std::string split_file;  // a split.json to train and validate on instead of a seeded split (compare-maps)
  bool augment = true;
  AugmentOptions augment_options;
  int threads = 0;  // 0 = from the process's CPUs (util/cpus.h)
  int workers = -1;  // loader threads; -1 = from the process's CPUs, 0 = in the calling thread
  int cpu_sharers = 1;  // processes dividing this node's CPUs besides the local ranks (sweep shards); not saved
  std::string device = "cpu";
  bool resume = false;
  bool force = false;
  // Data parallel (train/distributed.h), when launched by torchrun or srun: `batch` is
  // per process, the global batch batch * world_size. world_size is recorded in
  // config.json; --resume needs the same. sync_bn: batch norm over the global batch
  // (models/backbone.h SyncableBatchNorm2d; in one process the same arithmetic).
  int world_size = 1;
  bool sync_bn = false;
  std::string dist_backend;  // "" = nccl on CUDA, gloo on the CPU
  int dist_timeout = 1800;   // seconds a collective may wait before it is an error
  int stop_after = 0;  // stop after this many epochs in total (0 = run to `epochs`); resume later
  // A divergence (train/divergence.h): restarts from the last good checkpoint at
  // lr * retry_lr_factor, at most `retries` times in the run's life (RUN/retries.json),
  // then TrainingDiverged. How it runs, not saved in config.json.
  int retries = 0;
  double retry_lr_factor = 0.3;
};

// Fine-tuning defaults of a QAT run (the paper: 20 epochs, milestones at 7 and 15),
// used where the command line does not say otherwise.
struct QatDefaults {
  static constexpr int epochs = 20;
  static constexpr double lr = 0.001;
  static std::vector<double> milestones() { return {7, 15}; }
};

nlohmann::json train_config_to_json(const TrainConfig& c);
TrainConfig train_config_from_json(const nlohmann::json& j, const std::string& where);
// Milestone epochs of a MultiStepLR schedule; lr at epoch e (0-based).
std::vector<int> milestone_epochs(const TrainConfig& c);
double learning_rate_at(const TrainConfig& c, int epoch);
// "cpu", "cuda", "cuda:1"; errors when the device is unknown or unavailable.
torch::Device parse_device(const std::string& name);

struct EpochRecord {
  int epoch = 0;  // 1-based
  double lr = 0, train_loss = 0, seconds = 0;
  PoseMetrics val;
};

struct TrainResult {
  std::vector<EpochRecord> history;
  int best_epoch = 0;
  PoseMetrics best;
  // Data parallel: gradient bytes all-reduced per step, the buckets, and the time a step
  // waited for them after its backward (communication the backward did not hide).
  int64_t allreduce_bytes_per_step = 0;
  int allreduce_buckets = 0;
  double allreduce_wait_ms_per_step = 0;
  double images_per_second = 0;  // global training images per second, last epoch
};

// Runs (or resumes) training into c.out: config.json, split.json, metrics.csv,
// last.pt, best.pt (by validation ESA score), retries.json after a retry. Throws
// TrainingDiverged when the run diverged (after c.retries restarts). In a data-parallel job every rank calls it;
// rank 0 alone writes, each rank trains on its shard of each global batch and validates
// on its share of the validation set, and the metrics are summed over the ranks.
TrainResult train(const TrainConfig& c);

// Evaluation without augmentation; `predictions` (optional) receives one pose per image.
// A quantized model's backbone runs its exact evaluation (quant/exact_backbone.h), a
// Float32 model its forward. `backbone` (optional) replaces either, e.g. by the integer
// graph (export/int_graph_backbone.h) or the HLS C simulation; the model's float heads run
// on its output.
using BackboneFn = std::function<torch::Tensor(const torch::Tensor& images)>;
PoseMetrics evaluate(MobileURSONet& model, DataLoader& loader, const OrientationBins& bins,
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

// QAT: sets every activation quantizer's scale from the first `steps` batches (float
// forward, batch norm on batch statistics as in training; the running statistics are
// left as they were), by `how` (quant/act_quantizer.h). Returns how many.
int calibrate_quantizers(MobileURSONet& model, DataLoader& loader, int steps, const torch::Device& device,
                         Calibration how = Calibration::Mse);

// Copies `src`'s weights into `dst` by name (same architecture, any device); everything
// but quantizer state must be present with the same shape. Quantizer scales are copied
// when both are quantized and (IfSameBits) the bit widths are equal, or (Always) at any
// bit widths; returns whether they were. A Float32 dst takes a quantized src's weights.
enum class QuantizerStates { IfSameBits, Always };
bool copy_weights(MobileURSONet& dst, MobileURSONet& src, const std::string& src_path, QuantizerStates which);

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
