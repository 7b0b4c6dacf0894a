// `export --format int`: the streamlined integer graph as DIR/graph.json plus one .npy
// file per array (integer weights, thresholds, scales, float heads); docs/integer-graph.md
// documents every field. read_int_graph() loads it back
// into the engine, so what is run can be exactly what was written.
#pragma once

#include <nlohmann/json_fwd.hpp>
#include <string>

#include "export/ir/graph.h"

namespace sq {

constexpr const char* kIntGraphFormat = "spacequant.intgraph/1";

// Writes into an existing directory (the caller makes the directory appear atomically).
void write_int_graph(const ExportGraph& streamlined, const std::string& dir);
// Errors name the file and key. graph.json records "fnv1a", a checksum of its own
// contents (without that key), and "arrays_fnv1a", one per array file: a graph or array
// whose bytes changed after export is refused, never run.
ExportGraph read_int_graph(const std::string& dir);
// The "fnv1a" of a graph.json document (any "fnv1a" key in it is left out).
std::string int_graph_checksum(nlohmann::json graph);

}  // namespace sq
