// Per-layer bit widths (docs/bitwidth-config.md): one BitWidthConfig drives the quantized model,
// the sensitivity sweep, the allocator and the exporter. JSON, human-edited, versioned:
//   {"format": "spacequant.bitwidths/1", "input_bits": 8,
//    "default": {"weight_bits": 8, "act_bits": 8}, "shared_act_bits": 8,
//    "layers": {"features.0.0": {"weight_bits": 4, "act_bits": 4}, "7": {"weight_bits": 3}}}
// Layers are keyed by state-dict name or by index from the layer table. Weight bits
// 1..8 (1 = binarized), activation bits 2..8 (FINN thresholds stop at 8). Anything else,
// an unknown layer or an unknown key is an error naming it and listing what is allowed.
// The FPGA-SpacePose repository's bit_width.json is read too (quant/fpga_spacepose_format.h).
// Extension (optional keys): "weight_scale": "stats" (default) | "learned" for weights of
// 2..8 bits, "binary_scale": "mean" (default) | "const" for binarized weights.
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "models/layer_table.h"

namespace sq {

enum class WeightScaleMode { Stats, Learned };
enum class BinaryScaleMode { Mean, Const };

struct LayerBits {
  int weight_bits = 8;
  int act_bits = 8;  // the quantizer after this layer's activation
};

class BitWidthConfig {
 public:
  static constexpr const char* kFormat = "spacequant.bitwidths/1";

  // Presets: "float", "int8", "w<b>a<b>" (uniform, e.g. "w4a4"), "paper" (input 8,
  // activations and shared quantizers 4, weights 4/6/4 for layers 0/1/2, 3 elsewhere).
  static BitWidthConfig preset(const std::string& name, const LayerTable& table);
  // A preset name or a path to a JSON file.
  static BitWidthConfig load(const std::string& name_or_path, const LayerTable& table);
  static BitWidthConfig from_json(const nlohmann::json& j, const LayerTable& table, const std::string& where);
  static std::vector<std::string> preset_names();  // for help and error messages

  // Float32: no quantization at all (to_json gives null).
  bool is_float() const { return float_; }
  int input_bits() const { return input_bits_; }
  int shared_act_bits() const { return shared_act_bits_; }
  const LayerBits& layer(int index) const { return layers_.at(index); }
  const std::vector<LayerBits>& layers() const { return layers_; }
  WeightScaleMode weight_scale() const { return weight_scale_; }
  BinaryScaleMode binary_scale() const { return binary_scale_; }
  void set_layer(int index, LayerBits bits);  // validated like the JSON

  // Full form: every layer listed by name, so a file is explicit and diffable.
  nlohmann::json to_json() const;
  // Bits shown by `info` (32/32 for Float32).
  LayerTable::BitsFn bits_fn() const;

 private:
  bool float_ = false;
  int input_bits_ = 8, shared_act_bits_ = 8;
  WeightScaleMode weight_scale_ = WeightScaleMode::Stats;
  BinaryScaleMode binary_scale_ = BinaryScaleMode::Mean;
  std::vector<LayerBits> layers_;
  std::vector<std::string> names_;
};

}  // namespace sq
