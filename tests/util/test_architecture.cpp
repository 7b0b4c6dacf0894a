// Data flows one way through the house: each folder of src/ includes only the folders
// below it (util at the bottom, study at the top). Read from the sources, so that an
// include that runs back up (export/ reading sensitivity/, as layer_cost.h once did)
// fails here by name.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <string>

namespace {

// The layers, lowest first; folders of one rank do not include each other.
const std::map<std::string, int>& layer_rank() {
  static const std::map<std::string, int> rank{
      {"util", 0},   {"data", 1},        {"models", 1}, {"quant", 2},    {"train", 3},  {"export", 4},
      {"seu", 5},    {"sensitivity", 5}, {"bench", 6},  {"codesign", 6}, {"study", 7}};
  return rank;
}

}  // namespace

TEST(Architecture, EveryFolderIncludesOnlyTheFoldersBelowIt) {
  const std::filesystem::path src = std::filesystem::path(SPACEQUANT_SOURCE_DIR) / "src";
  const std::regex include("#include \"([a-z_]+)/");
  int files = 0;
  for (const auto& entry : std::filesystem::recursive_directory_iterator(src)) {
    const std::string ext = entry.path().extension().string();
    if (!entry.is_regular_file() || (ext != ".h" && ext != ".cpp")) continue;
    const std::string folder = std::filesystem::relative(entry.path(), src).begin()->string();
    const auto own = layer_rank().find(folder);
    ASSERT_NE(own, layer_rank().end()) << "src/" << folder << " has no place in the layers; add it to layer_rank()";
    std::ifstream in(entry.path());
    std::string line;
    for (int n = 1; std::getline(in, line); ++n) {
      std::smatch m;
      if (!std::regex_search(line, m, include)) continue;
      const auto to = layer_rank().find(m[1].str());
      if (to == layer_rank().end() || to->first == folder) continue;  // not a folder of src/, or its own
      EXPECT_LT(to->second, own->second) << entry.path().string() << ":" << n << ": " << folder << " includes "
                                         << to->first << ", which is not below it: " << line;
    }
    ++files;
  }
  EXPECT_GT(files, 150);
}
