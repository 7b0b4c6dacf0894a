// Hyper-parameters that define a Mobile-URSONet; stored in every checkpoint.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>

namespace sq {

struct ModelConfig {
  double width_mult = 1.0;  // torchvision's width_mult (channels rounded to multiples of 8)
  int ori_bins = 16;        // N: the orientation head has N^3 outputs
  int image_h = 240;        // input size the model was trained at
  int image_w = 240;
  double dropout = 0.2;     // before the orientation head's Linear
};

nlohmann::json model_config_to_json(const ModelConfig& c);
// Keys as the struct's fields; a missing key keeps its default, an unknown key or a
// value out of range is an error naming `where` (e.g. the checkpoint file) and the key.
ModelConfig model_config_from_json(const nlohmann::json& j, const std::string& where);
// Throws naming `where` and the field when a value is out of range.
void validate_model_config(const ModelConfig& c, const std::string& where);
// The same model for another input size (h, w > 0; 0, 0: unchanged), checked: a design
// for a deployment size (the weights do not depend on it).
ModelConfig at_input_size(ModelConfig c, int h, int w, const std::string& where);

}  // namespace sq
