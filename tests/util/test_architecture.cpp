// Data flows one way through the house: each layer of src/ (src/layers.txt: a folder and
// the folders directly below it) includes only its own folder and the folders below it.
// The build enforces it (each layer's include path holds nothing above it: see
// tests/layer_probes); this test reads the sources against the same file, so that an
// include that runs back up is named with its line before anything is compiled.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

namespace {

namespace fs = std::filesystem;

struct Layers {
  std::vector<std::string> order;                         // lowest first
  std::map<std::string, std::set<std::string>> reaches;   // a layer and everything below it
};

Layers read_layers(const fs::path& file) {
  std::ifstream in(file);
  EXPECT_TRUE(in) << file;
  Layers layers;
  std::string line;
  while (std::getline(in, line)) {
    if (line.empty() || line[0] == '#') continue;
    std::istringstream words(line);
    std::string folder, below;
    words >> folder;
    std::set<std::string> reach{folder};
    while (words >> below) {
      const auto b = layers.reaches.find(below);
      EXPECT_NE(b, layers.reaches.end()) << file << ": '" << folder << "' is above '" << below
                                         << "', which is not a layer listed before it";
      if (b != layers.reaches.end()) reach.insert(b->second.begin(), b->second.end());
    }
    layers.order.push_back(folder);
    layers.reaches[folder] = reach;
  }
  return layers;
}

// The layer a path under src/ belongs to: the longest layer folder it lies in ("" if none).
std::string layer_of(const Layers& layers, const std::string& path) {
  std::string best;
  for (const auto& folder : layers.order)
    if (path.compare(0, folder.size() + 1, folder + "/") == 0 && folder.size() > best.size()) best = folder;
  return best;
}

}  // namespace

TEST(Architecture, EveryLayerIncludesOnlyItselfAndTheLayersBelowIt) {
  const fs::path src = fs::path(SPACEQUANT_SOURCE_DIR) / "src";
  const Layers layers = read_layers(src / "layers.txt");
  ASSERT_GE(layers.order.size(), 15u);
  // The layers the house is known by, in the order data flows.
  for (const auto& [lower, upper] : std::vector<std::pair<std::string, std::string>>{
           {"util", "io"}, {"data", "train"}, {"quant", "train"}, {"quant", "export/ir"}, {"train", "export/engine"},
           {"export/ir", "export/dataflow"},
           {"export/dataflow", "export/hls"}, {"export/dataflow", "export/rtl"}, {"export/formats", "export/finn"},
           {"export", "sensitivity"}, {"sensitivity", "codesign"}, {"codesign", "study"}})
    EXPECT_TRUE(layers.reaches.at(upper).count(lower)) << upper << " must reach " << lower;
  // The arrows that must not exist: the dataflow layer both generators read reads neither.
  for (const auto& [lower, upper] : std::vector<std::pair<std::string, std::string>>{
           {"export/dataflow", "export/hls"}, {"export/dataflow", "export/finn"}, {"export/dataflow", "sensitivity"},
           {"export/ir", "export/engine"}, {"train", "export"}})
    EXPECT_FALSE(layers.reaches.at(lower).count(upper)) << lower << " must not reach " << upper;

  const std::regex include("#include \"([a-z_/]+)/[a-z_0-9]+\\.h\"");
  int files = 0;
  for (const auto& entry : fs::recursive_directory_iterator(src)) {
    const std::string ext = entry.path().extension().string();
    if (!entry.is_regular_file() || (ext != ".h" && ext != ".cpp")) continue;
    const std::string rel = fs::relative(entry.path(), src).string();
    // The generators' static files are written out, not compiled into the library.
    if (rel.rfind("export/hls/lib/", 0) == 0 || rel.rfind("export/rtl/files/", 0) == 0) continue;
    const std::string own = layer_of(layers, rel);
    ASSERT_FALSE(own.empty()) << "src/" << rel << " lies in no layer of src/layers.txt";
    ASSERT_EQ(own, fs::path(rel).parent_path().string())
        << "src/" << rel << ": its folder is not a layer of src/layers.txt (CMake builds only the layers' own files)";
    std::ifstream in(entry.path());
    std::string line;
    for (int n = 1; std::getline(in, line); ++n) {
      std::smatch m;
      if (!std::regex_search(line, m, include)) continue;
      const std::string to = layer_of(layers, m[1].str() + "/");
      if (to.empty()) continue;  // not a folder of src/
      EXPECT_TRUE(layers.reaches.at(own).count(to))
          << entry.path().string() << ":" << n << ": " << own << " includes " << to
          << ", which is not below it in src/layers.txt: " << line;
    }
    ++files;
  }
  EXPECT_GT(files, 150);
}
