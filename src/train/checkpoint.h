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
  std::string weights_checksum;  // read back: the "weights_fnv1a" written with it ("" if none)
  std::string train_checksum;    // read back: "train_fnv1a", over the optimizer and RNG records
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

// FNV-1a over the names and bytes of a model's tensors, in name order. Equal
// fingerprints: bitwise equal states, e.g. across the ranks of a data-parallel job, or a
// rank's state against the checkpoint rank 0 wrote.
//   Parameters       every parameter (weights, batch norm affine, learned scales)
//   QuantizerScales  the quantizer scales alone
//   Everything       parameters and buffers: what save_checkpoint records in the meta
//                    ("weights_fnv1a") and load_checkpoint checks, so a checkpoint whose
//                    bytes changed after writing is an error, never loaded as valid
enum class StateSet { Parameters, QuantizerScales, Everything };
uint64_t state_fingerprint(MobileURSONet& model, StateSet which = StateSet::Parameters);

}  // namespace sq
