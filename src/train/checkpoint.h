// Checkpoints (.pt, format spacequant.checkpoint/2): a torch.save dict that PyTorch opens
// with torch.load(f, weights_only=True):
//   "model"      the state dict (parameters and buffers by name)
//   "meta"       JSON text with everything needed to rebuild the model (ModelConfig,
//                bit-width config, epoch, the trainer's state) and two checksums
//   "optimizer"  SGD's momentum buffers as "<group>.<index>.momentum_buffer"
//   "torch_rng"  the CPU generator's state
// Read back by spacequant's bounded torch.save reader only (format 1 files, libtorch
// archives, too), never by libtorch's TorchScript loader. Writes are atomic.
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
  std::string format;            // read back: "spacequant.checkpoint/2" (or /1)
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
// Restores the SGD state saved with the checkpoint (error if none was saved) and the RNG.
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
