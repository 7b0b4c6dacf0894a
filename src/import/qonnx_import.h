// `spacequant import --qonnx`: a QONNX graph of a Mobile-URSONet backbone (as Brevitas'
// export_qonnx and spacequant's own `export --format qonnx` write it) as a quantized
// checkpoint, so that every backend (integer engine, HLS, Verilog, FINN, SEU,
// compare-maps) takes a model trained elsewhere.
//
// Accepted (docs/import.md): Quant / BipolarQuant on every conv's float weights
// (per-channel or per-tensor scale, signed, narrow range, zero point 0, ROUND); a
// per-tensor Quant at every place spacequant quantizes an activation (unsigned after
// Relu or Clip(0, 6), signed on the residual path; zero point 0, full range, ROUND);
// batch norm as BatchNormalization nodes, or folded into the conv's bias, or absent;
// residual Adds; heads as GlobalAveragePool -> Flatten -> two Gemms (position 3, orientation
// N^3 outputs). Anything else is an error naming the node and what is allowed.
#pragma once

#include <string>
#include <vector>

#include "models/ursonet.h"
#include "train/checkpoint.h"

namespace sq {

struct QonnxImportOptions {
  std::string heads;                 // a checkpoint whose pos / ori heads to take when the graph has none
  bool allow_missing_heads = false;  // no heads anywhere: keep their initialization (integer backends only)
};

struct QonnxImport {
  MobileURSONet model{nullptr};
  CheckpointMeta meta;
  std::vector<std::string> notes;  // what the import decided (batch norm folded, heads from --heads, ...)
};

QonnxImport import_qonnx(const std::string& path, const QonnxImportOptions& options = {});

}  // namespace sq
