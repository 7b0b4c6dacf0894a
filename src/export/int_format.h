// `export --format int`: the streamlined integer graph as DIR/graph.json plus one .npy
// file per array (integer weights, thresholds, scales, float heads), the README's
// "Integer graph format" section documents every field. read_int_graph() loads it back
// into the engine, so what is run can be exactly what was written.
#pragma once

#include <string>

#include "export/graph.h"

namespace sq {

constexpr const char* kIntGraphFormat = "spacequant.intgraph/1";

// Writes into an existing directory (the caller makes the directory appear atomically).
void write_int_graph(const ExportGraph& streamlined, const std::string& dir);
ExportGraph read_int_graph(const std::string& dir);

}  // namespace sq
