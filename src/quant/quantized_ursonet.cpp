#include "quant/quantized_ursonet.h"

#include <torch/torch.h>

#include "quant/quant_modules.h"
#include "util/error.h"

namespace sq {

MobileURSONet make_ursonet(const ModelConfig& config, const BitWidthConfig& bits) {
  if (bits.is_float()) return MobileURSONet(config);
  const size_t layers = LayerTable::build(config).layers().size();
  SQ_CHECK(bits.layers().size() == layers,
           "bit-width config has " << bits.layers().size() << " layers, the model " << layers);
  return MobileURSONet(config, quant_backbone_parts(bits), std::any(bits));
}

BitWidthConfig model_bits(const MobileURSONetImpl& model) {
  if (const auto* bits = std::any_cast<BitWidthConfig>(&model.variant())) return *bits;
  SQ_CHECK(!model.quantized(), "the model's backbone was not built by make_ursonet: its bit widths are unknown");
  return BitWidthConfig::preset("float", model.table());
}

}  // namespace sq
