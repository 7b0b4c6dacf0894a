// Checkpoints (.pt): a libtorch archive holding the model's parameters and buffers
// under "model.*", and a JSON string "meta" with everything needed to rebuild the
// model (ModelConfig, bit-width config, epoch...), so eval/predict/export need no flags.
// Training state (optimizer, schedule, RNG) is stored alongside under "train.*".
// Writes are atomic (temp + rename).
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>

#include "models/ursonet.h"

namespace torch::optim {
class Optimizer;
}

namespace sq {

struct CheckpointMeta {
  ModelConfig model;
  nlohmann::json bits;         // bit-width config JSON; null = Float32
  int epoch = 0;               // epochs completed
  nlohmann::json train_state;  // trainer's own state (schedule, RNG, best metric...)
};

void save_checkpoint(const std::string& path, MobileURSONet& model, const CheckpointMeta& meta,
                     torch::optim::Optimizer* optimizer = nullptr);

struct LoadedCheckpoint {
  MobileURSONet model{nullptr};
  CheckpointMeta meta;
};

// Errors name the file when it is missing, unreadable or not a spacequant checkpoint.
LoadedCheckpoint load_checkpoint(const std::string& path);
CheckpointMeta read_checkpoint_meta(const std::string& path);
// Restores the optimizer state saved with the checkpoint (error if none was saved).
void load_optimizer_state(const std::string& path, torch::optim::Optimizer& optimizer);

// FNV-1a over the bytes of every parameter, in name order (scales_only: the quantizer
// scales alone). Equal fingerprints: bitwise equal weights, e.g. across the ranks of a
// data-parallel job, or a rank's state against the checkpoint rank 0 wrote.
uint64_t state_fingerprint(MobileURSONet& model, bool scales_only = false);

}  // namespace sq
