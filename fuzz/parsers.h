// Every parser of outside input, behind one entry point: the libFuzzer targets
// (fuzz/fuzz_<target>.cpp) and the suite's replay of the seed corpora and of every
// finding (tests/fuzz) run the same code. A rejected input must be an sq::Error, the
// project's named error; any other exception, a crash or a sanitizer report is a finding.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace sq::fuzz {

// label_json, camera_json, bitwidth_config, results_jsonl, study_json, kelvins_csv, npy,
// checkpoint, torch_zip, torch_pickle, int_graph
const std::vector<std::string>& targets();

// Once per process before the first input (int_graph: exports a tiny model whose
// graph.json the inputs replace). With `seed_path`, also writes a seed input there
// (int_graph: that graph.json; checkpoint: a tiny checkpoint).
void init_target(const std::string& target, const std::string& seed_path = "");

// Parses one input: true when it is valid, false on an sq::Error (a named rejection).
bool parse_input(const std::string& target, const uint8_t* data, size_t size);

}  // namespace sq::fuzz
