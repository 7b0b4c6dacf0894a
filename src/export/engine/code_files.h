// Integer codes that spacequant hands to a generated design's simulator and reads back
// (csim, rtlsim): the files (int32 little-endian, frames one after another), the input
// codes of images, and the comparison of the simulator's output with the engine's.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace sq {

class IntGraphEngine;

void write_codes(const std::string& path, const std::vector<int32_t>& codes);
// Exactly `count` codes; fewer is an error naming the file.
std::vector<int32_t> read_codes(const std::string& path, size_t count);

// The engine's input codes of `images` (each [3, H, W] float pixels at the export's
// size), frames one after another; a wrong size is an error naming `who`.
std::vector<int32_t> input_codes(const IntGraphEngine& engine, const std::vector<std::vector<float>>& images,
                                 const std::string& who);

struct CodeComparison {
  int64_t codes = 0, mismatches = 0;
  std::vector<std::string> first_mismatches;  // up to 5: frame, channel, pixel, both codes
};
// Every output code `who` gave back for `images` against the engine's.
CodeComparison compare_with_engine(const IntGraphEngine& engine, const std::vector<std::vector<float>>& images,
                                   const std::vector<int32_t>& simulated, const std::string& who);

}  // namespace sq
