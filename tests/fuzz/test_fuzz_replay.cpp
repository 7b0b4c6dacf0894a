// The fuzz targets' parsers on every committed input: each seed of fuzz/corpus/<target>/
// is a valid example its real reader accepts, and each finding kept in
// fuzz/regressions/<target>/ (a crash, sanitizer report or stray exception the fuzzer
// once found) is now a named error or a valid input. Under scripts/test.sh --sanitize
// this replay runs with AddressSanitizer and UndefinedBehaviorSanitizer.
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <set>
#include <string>

#include "parsers.h"
#include "util/fs.h"

namespace fs = std::filesystem;

namespace {

const std::string kFuzzDir = std::string(SPACEQUANT_SOURCE_DIR) + "/fuzz";

std::vector<std::string> files_in(const std::string& dir) {
  std::vector<std::string> out;
  if (fs::is_directory(dir))
    for (const auto& e : fs::directory_iterator(dir))
      if (e.is_regular_file()) out.push_back(e.path().string());
  std::sort(out.begin(), out.end());
  return out;
}

bool parses(const std::string& target, const std::string& path) {
  const std::string bytes = sq::read_text_file(path);
  return sq::fuzz::parse_input(target, reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
}

}  // namespace

TEST(FuzzReplay, TargetsTxtListsEveryParser) {
  std::vector<std::string> listed;
  std::ifstream in(kFuzzDir + "/targets.txt");
  for (std::string line; std::getline(in, line);)
    if (!line.empty()) listed.push_back(line);
  EXPECT_EQ(listed, sq::fuzz::targets());
  EXPECT_EQ(listed.size(), 11u);
}

TEST(FuzzReplay, EverySeedIsAValidInput) {
  int seeds = 0;
  for (const std::string& t : sq::fuzz::targets()) {
    const std::string generated = (fs::temp_directory_path() / ("sq_fuzz_seed_" + t + std::to_string(::getpid()))).string();
    sq::fuzz::init_target(t, generated);
    std::vector<std::string> inputs = files_in(kFuzzDir + "/corpus/" + t);
    if (fs::exists(generated)) inputs.push_back(generated);  // int_graph, checkpoint
    EXPECT_FALSE(inputs.empty()) << t << " has no seed";
    for (const std::string& f : inputs) {
      EXPECT_TRUE(parses(t, f)) << t << ": seed '" << f << "' is rejected by its reader";
      ++seeds;
    }
    fs::remove(generated);
  }
  EXPECT_GE(seeds, 20);
}

TEST(FuzzReplay, EveryFindingIsNowANamedErrorOrValid) {
  for (const std::string& t : sq::fuzz::targets()) {
    sq::fuzz::init_target(t);
    for (const std::string& f : files_in(kFuzzDir + "/regressions/" + t)) {
      SCOPED_TRACE(f);
      EXPECT_NO_THROW(parses(t, f));  // anything but sq::Error escapes parse_input
    }
  }
}
