#include "train/divergence.h"

#include <nlohmann/json.hpp>

namespace sq {

nlohmann::json diverged_to_json(const TrainingDiverged& d) {
  return {{"epoch", d.epoch()}, {"tensor", d.tensor()}, {"retries", d.retries()}, {"message", d.what()}};
}

std::string diverged_text(const nlohmann::json& record) {
  const int retries = record.value("retries", 0);
  return "diverged at epoch " + std::to_string(record.value("epoch", 0)) + " (" + record.value("tensor", std::string("?")) +
         ") after " + std::to_string(retries) + (retries == 1 ? " retry" : " retries");
}

}  // namespace sq
