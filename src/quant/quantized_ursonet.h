// Quantization wraps the model: a Mobile-URSONet whose backbone is the quantized twin of
// a bit-width config (quant/quant_modules.h) under torchvision's names, built through
// the model's backbone hooks (BackboneParts); the bit widths travel with the model as
// its variant, so a checkpoint, the export and the sweep read them back from it.
#pragma once

#include "models/ursonet.h"
#include "quant/bitwidth_config.h"

namespace sq {

// The quantized model of `bits`, or the Float32 one for the "float" config. Errors when
// the config is for another layer table.
MobileURSONet make_ursonet(const ModelConfig& config, const BitWidthConfig& bits);

// The bit widths the model was built with (the "float" preset for a Float32 model).
BitWidthConfig model_bits(const MobileURSONetImpl& model);

}  // namespace sq
