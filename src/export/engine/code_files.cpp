#include "export/engine/code_files.h"

#include <fstream>
#include <sstream>

#include "export/engine/int_graph_engine.h"
#include "util/error.h"

namespace sq {

void write_codes(const std::string& path, const std::vector<int32_t>& codes) {
  std::ofstream f(path, std::ios::binary);
  f.write(reinterpret_cast<const char*>(codes.data()), static_cast<std::streamsize>(codes.size() * sizeof(int32_t)));
  SQ_CHECK(f.good(), "cannot write '" << path << "'");
}

std::vector<int32_t> read_codes(const std::string& path, size_t count) {
  std::vector<int32_t> codes(count);
  std::ifstream f(path, std::ios::binary);
  f.read(reinterpret_cast<char*>(codes.data()), static_cast<std::streamsize>(count * sizeof(int32_t)));
  SQ_CHECK(f.gcount() == static_cast<std::streamsize>(count * sizeof(int32_t)),
           "'" << path << "' holds fewer than the " << count << " output codes expected");
  return codes;
}

std::vector<int32_t> input_codes(const IntGraphEngine& engine, const std::vector<std::vector<float>>& images,
                                 const std::string& who) {
  const auto& shape = engine.graph().value(engine.graph().input).shape;
  const size_t in_size = static_cast<size_t>(shape[0] * shape[1] * shape[2]);
  std::vector<int32_t> input;
  for (size_t i = 0; i < images.size(); ++i) {
    SQ_CHECK(images[i].size() == in_size, who << ": image " << i << " has " << images[i].size()
                                              << " pixels, the export takes " << shape[0] << "x" << shape[1] << "x" << shape[2]);
    const auto codes = engine.quantize_input(images[i].data());
    input.insert(input.end(), codes.begin(), codes.end());
  }
  return input;
}

CodeComparison compare_with_engine(const IntGraphEngine& engine, const std::vector<std::vector<float>>& images,
                                   const std::vector<int32_t>& simulated, const std::string& who) {
  const Value& out = engine.output();
  const size_t out_size = static_cast<size_t>(out.shape[0] * out.shape[1] * out.shape[2]);
  SQ_CHECK(simulated.size() == out_size * images.size(), who << " gave " << simulated.size() << " output codes for "
                                                             << images.size() << " frames of " << out_size);
  CodeComparison c;
  for (size_t i = 0; i < images.size(); ++i) {
    const std::vector<int32_t> expected = engine.run(images[i].data());
    for (size_t j = 0; j < out_size; ++j) {
      ++c.codes;
      const int32_t got = simulated[i * out_size + j];
      if (got == expected[j]) continue;
      if (++c.mismatches <= 5) {
        const int64_t plane = out.shape[1] * out.shape[2];
        std::ostringstream m;
        m << "image " << i << " '" << out.name << "' channel " << j / plane << " (y " << (j % plane) / out.shape[2] << ", x "
          << j % out.shape[2] << "): engine " << expected[j] << ", " << who << " " << got;
        c.first_mismatches.push_back(m.str());
      }
    }
  }
  return c;
}

}  // namespace sq
