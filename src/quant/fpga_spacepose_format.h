// The FPGA-SpacePose repository's bit_width.json, read and written as a BitWidthConfig:
//   {"image": "8", "first_conv": "(4, 4)", "last_conv": "(3, 4)", "shared_act": "4",
//    "inverted_residual": ["[(None, None), (6, 4), (4,)]", "[(3, 4), (3, 4), (3,)]", ...]}
// Tuples are (weight_bits, act_bits); per inverted residual block (features.1..17):
// expand, depthwise, projection (weight only: its output goes to the shared quantizer).
// Block 1 has no expand convolution; its first tuple is ignored ("(None, None)" or any).
// "fully_connected" and "pooling" (the paper's heads, which stay Float32 here) are
// accepted and ignored. Values are strings, as the repository writes them.
#pragma once

#include <nlohmann/json.hpp>
#include <string>

#include "quant/bitwidth_config.h"

namespace sq {

// A JSON object with the keys above (and no "format").
bool is_fpga_spacepose_bits(const nlohmann::json& j);
// Errors name `where`, the key and the value, and what is allowed.
BitWidthConfig fpga_spacepose_to_config(const nlohmann::json& j, const LayerTable& table, const std::string& where);
nlohmann::json config_to_fpga_spacepose(const BitWidthConfig& bits, const LayerTable& table);

}  // namespace sq
