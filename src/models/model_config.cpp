#include "models/model_config.h"

#include <nlohmann/json.hpp>

#include "util/error.h"

namespace sq {

void validate_model_config(const ModelConfig& c, const std::string& where) {
  SQ_CHECK(c.width_mult > 0.0 && c.width_mult <= 4.0,
           where << ": width_mult " << c.width_mult << " is out of range (0, 4]");
  SQ_CHECK(c.ori_bins >= 2 && c.ori_bins <= 64,
           where << ": ori_bins " << c.ori_bins << " is out of range 2..64");
  SQ_CHECK(c.image_h >= 1 && c.image_w >= 1 && c.image_h <= 8192 && c.image_w <= 8192,
           where << ": image size " << c.image_h << "x" << c.image_w
                 << " is out of range 1..8192 per side");
  SQ_CHECK(c.dropout >= 0.0 && c.dropout < 1.0,
           where << ": dropout " << c.dropout << " is out of range [0, 1)");
}

nlohmann::json model_config_to_json(const ModelConfig& c) {
  return {{"width_mult", c.width_mult}, {"ori_bins", c.ori_bins}, {"image_h", c.image_h},
          {"image_w", c.image_w},       {"dropout", c.dropout}};
}

ModelConfig model_config_from_json(const nlohmann::json& j, const std::string& where) {
  static const char* kAllowed = "width_mult, ori_bins, image_h, image_w, dropout";
  SQ_CHECK(j.is_object(), where << ": model config must be a JSON object with keys " << kAllowed
                                << ", got " << j.dump());
  ModelConfig c;
  for (auto it = j.begin(); it != j.end(); ++it) {
    const std::string& key = it.key();
    const nlohmann::json& value = it.value();
    auto number = [&] {
      SQ_CHECK(value.is_number(), where << ": model config key '" << key
                                        << "' must be a number, got " << value.dump());
      return value.get<double>();
    };
    auto integer = [&] {
      SQ_CHECK(value.is_number_integer(), where << ": model config key '" << key
                                                << "' must be an integer, got " << value.dump());
      return value.get<int>();
    };
    if (key == "width_mult") c.width_mult = number();
    else if (key == "ori_bins") c.ori_bins = integer();
    else if (key == "image_h") c.image_h = integer();
    else if (key == "image_w") c.image_w = integer();
    else if (key == "dropout") c.dropout = number();
    else SQ_FAIL(where << ": unknown model config key '" << key << "' (allowed: " << kAllowed << ")");
  }
  validate_model_config(c, where);
  return c;
}

ModelConfig at_input_size(ModelConfig c, int h, int w, const std::string& where) {
  if (h == 0 && w == 0) return c;
  c.image_h = h;
  c.image_w = w;
  validate_model_config(c, where);
  return c;
}

}  // namespace sq
