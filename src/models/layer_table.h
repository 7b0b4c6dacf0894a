// The 52 convolutions of the MobileNetV2 backbone in forward order. Built once from a
// ModelConfig; every other part (model, bit-width config, sweep, exporter, HLS) takes
// layer names and indices from here.
#pragma once

#include <cstdint>
#include <functional>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

#include "models/model_config.h"

namespace sq {

enum class LayerRole { First, Expand, Depthwise, Project, Last };
const char* layer_role_name(LayerRole r);  // "first", "expand", "depthwise", "project", "last"

struct LayerInfo {
  int index = 0;     // 0..51
  std::string name;  // state-dict prefix of the conv, e.g. "features.1.conv.0.0"
  std::string bn_name;  // its batch norm, e.g. "features.1.conv.0.1"
  LayerRole role = LayerRole::First;
  int block = 0;  // features.<block>: 0 first conv, 1..17 inverted residuals, 18 last conv
  int cin = 0, cout = 0, k = 1, stride = 1, groups = 1;
  int in_h = 0, in_w = 0, out_h = 0, out_w = 0;
  int64_t params = 0;     // conv weights: what is quantized and stored on the FPGA
  int64_t bn_params = 0;  // batch-norm gamma + beta (folded into thresholds at export)
  int64_t macs = 0;    // cout * cin/groups * k^2 * out_h * out_w
  bool residual_out = false;  // a project conv whose output is added to its block input
};

class LayerTable {
 public:
  static LayerTable build(const ModelConfig& c);
  const std::vector<LayerInfo>& layers() const { return layers_; }
  const LayerInfo& at(int index) const;
  // By state-dict name ("features.0.0") or by index as text ("7"); throws naming the
  // key and what is allowed when not found.
  const LayerInfo& find(const std::string& key) const;
  // Whole backbone: conv weights + batch-norm affine (= torchvision features, 2,223,872).
  int64_t total_params() const;
  int64_t total_macs() const;
  int feature_channels() const;  // channels of the backbone output (1280 at width 1.0)

  // Bits shown per layer: (weight_bits, act_bits); 32/32 means Float32.
  using BitsFn = std::function<std::pair<int, int>(const LayerInfo&)>;
  nlohmann::json to_json(const BitsFn& bits) const;
  std::string to_text(const BitsFn& bits) const;

 private:
  std::vector<LayerInfo> layers_;
};

}  // namespace sq
