// Float32 training of Mobile-URSONet: plain free functions over a config struct.
// Data flows one way: dataset -> loader -> model -> loss -> SGD; each epoch ends with a
// validation pass and an atomic checkpoint, so a run can always be resumed exactly.
#pragma once

#include <cstdint>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "data/augment.h"
#include "models/ursonet.h"
#include "train/metrics.h"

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

}  // namespace sq
