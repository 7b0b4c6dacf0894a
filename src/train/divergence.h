// A run that diverged, and what a long job does about it (docs/training.md, "When a run
// diverges"). train() throws TrainingDiverged when the training loss or a parameter goes
// non-finite, or a learned quantizer scale collapses (reaches its floor or infinity);
// with TrainConfig::retries > 0 it first restarts from the run's last good checkpoint
// (last.pt, or the start when no epoch finished) at lr * retry_lr_factor, each retry
// logged and recorded in RUN/retries.json. Sweeps, comparisons and studies catch the
// final TrainingDiverged and record the run as diverged instead of ending.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>
#include <utility>

#include "util/error.h"

namespace sq {

class TrainingDiverged : public Error {
 public:
  TrainingDiverged(const std::string& what, int epoch, std::string tensor, int retries = 0)
      : Error(what), epoch_(epoch), tensor_(std::move(tensor)), retries_(retries) {}
  int epoch() const { return epoch_; }                   // 1-based, the epoch it happened in
  const std::string& tensor() const { return tensor_; }  // "loss", or the parameter's name
  int retries() const { return retries_; }               // restarts at a lower lr before it

 private:
  int epoch_;
  std::string tensor_;
  int retries_;
};

// {"epoch", "tensor", "retries", "message"}: what a diverged run's record holds.
nlohmann::json diverged_to_json(const TrainingDiverged& d);
// "diverged at epoch E (tensor) after R retries"
std::string diverged_text(const nlohmann::json& record);

}  // namespace sq
