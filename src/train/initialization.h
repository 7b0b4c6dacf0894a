// How a run's model starts from what it is given: another checkpoint's weights (--init)
// and activation quantizer scales calibrated on the first batches (QAT).
#pragma once

#include <string>

#include "data/loader.h"
#include "models/ursonet.h"
#include "quant/act_quantizer.h"

namespace sq {

// QAT: sets every activation quantizer's scale from the first `steps` batches (float
// forward, batch norm on batch statistics as in training; the running statistics are
// left as they were), by `how` (quant/act_quantizer.h). Returns how many.
int calibrate_quantizers(MobileURSONet& model, DataLoader& loader, int steps, const torch::Device& device,
                         Calibration how = Calibration::Mse);

// Copies `src`'s weights into `dst` by name (same architecture, any device); everything
// but quantizer state must be present with the same shape. Quantizer scales are copied
// when both are quantized and (IfSameBits) the bit widths are equal, or (Always) at any
// bit widths; returns whether they were. A Float32 dst takes a quantized src's weights.
enum class QuantizerStates { IfSameBits, Always };
bool copy_weights(MobileURSONet& dst, MobileURSONet& src, const std::string& src_path, QuantizerStates which);

}  // namespace sq
