// Checkpoints (.pt, format spacequant.checkpoint/3): a torch.save dict that PyTorch opens
// with torch.load(f, weights_only=True):
//   "model"      the state dict (parameters and buffers by name)
//   "meta"       JSON text with everything needed to rebuild the model (ModelConfig,
//                bit-width config, epoch, the trainer's state) and two checksums
//   "optimizer"  SGD's momentum buffers as "<group>.<index>.momentum_buffer"
//   "torch_rng"  the CPU generator's state
// Read back by spacequant's bounded torch.save reader only (format 1 files, libtorch
// archives, too), never by libtorch's TorchScript loader. Writes are atomic. Formats 1
// and 2 held learned activation scales raw ("X.scale"); they are converted on load to
// format 3's log domain ("X.log_scale", quant/act_quantizer.h), the same scales exactly.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "models/state_dict.h"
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
  std::string format;            // read back: "spacequant.checkpoint/3" (or /2, /1)
};

void save_checkpoint(const std::string& path, MobileURSONet& model, const CheckpointMeta& meta,
                     torch::optim::Optimizer* optimizer = nullptr);

struct LoadedCheckpoint {
  MobileURSONet model{nullptr};
  CheckpointMeta meta;
  std::vector<std::string> converted;  // raw activation scales ("X.scale") now "X.log_scale" (formats 1, 2)
};

// Errors name the file when it is missing, unreadable or not a spacequant checkpoint.
// input_h, input_w > 0: the model is built for that input size instead of the one it was
// trained at (its weights do not depend on it: convolutions, global pooling, the heads),
// e.g. to export a design for a deployment size.
LoadedCheckpoint load_checkpoint(const std::string& path, int input_h = 0, int input_w = 0);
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
// `raw_scales` (convert_raw_act_scales' return): the fingerprint of the state as a
// format 1 or 2 file wrote it, before its scales were converted.
enum class StateSet { Parameters, QuantizerScales, Everything };
uint64_t state_fingerprint(MobileURSONet& model, StateSet which = StateSet::Parameters,
                           const StateDict* raw_scales = nullptr);

}  // namespace sq
