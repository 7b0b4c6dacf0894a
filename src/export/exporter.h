// `spacequant export`: checkpoint -> export graph -> passes -> each requested format,
// written into a directory that appears whole or not at all (util/fs.h StagedDir):
//   DIR/model.onnx      --format qonnx (export/qonnx.h)
//   DIR/int/            --format int: graph.json + .npy arrays (export/int_format.h)
//   DIR/export.json     what was exported: checkpoint, bit widths, formats, files
#pragma once

#include <string>
#include <vector>

#include "export/graph.h"

namespace sq {

enum class ExportFormat { Qonnx, Int };
// "qonnx,int" -> formats; errors name the value and what is allowed.
std::vector<ExportFormat> parse_export_formats(const std::string& list);

struct ExportOptions {
  std::string checkpoint, out;
  std::vector<ExportFormat> formats{ExportFormat::Qonnx, ExportFormat::Int};
  bool backbone_only = false;  // QONNX without the float heads
  bool force = false;          // replace an existing non-empty DIR
};

struct ExportResult {
  ExportGraph graph;  // streamlined
  std::vector<std::string> files;  // relative to DIR
};

ExportResult export_checkpoint(const ExportOptions& o);

// One line per conv: name, weight / accumulator / output datatypes, thresholds.
std::string datatype_report(const ExportGraph& streamlined);

}  // namespace sq
