// The front end of the export: a quantized Mobile-URSONet (eval mode) as the
// Brevitas-style export graph, every weight, scale, batch norm and quantizer as the
// fake-quant forward uses them. Float32 models are refused with a clear error.
#pragma once

#include "export/ir/graph.h"
#include "models/ursonet.h"

namespace sq {

ExportGraph build_export_graph(MobileURSONetImpl& model);

}  // namespace sq
