#include <gtest/gtest.h>
#include <unistd.h>
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "support/quant_models.h"
#include "support/test_support.h"
#include "support/tiny_dataset.h"
#include "train/checkpoint.h"
#include "util/fs.h"

namespace {

using sq::test::error_of;
using sq::test::run_cli;

namespace fs = std::filesystem;

// A w4a4 model exported as the integer graph and the HLS project (folded for 10 FPS).
const std::string& exported() {
  static const std::string dir = [] {
    sq::ModelConfig c = sq::test::tiny_model_config();
    const std::string base = (fs::temp_directory_path() / ("sq_seu_cli_" + std::to_string(::getpid()))).string();
    fs::remove_all(base);
    fs::create_directories(base);
    sq::CheckpointMeta meta;
    meta.model = c;
    sq::MobileURSONet m = sq::test::trained_like("w4a4", c);
    sq::save_checkpoint(base + "/w4a4.pt", m, meta);
    const auto r = run_cli("export --checkpoint " + base + "/w4a4.pt --out " + base + "/export --format int,hls --target-fps 10");
    EXPECT_EQ(r.rc, 0) << r.output;
    return base;
  }();
  return dir;
}

TEST(SeuCli, WritesTheReportFiguresAndTrialsReproducibly) {
  const std::string base = exported();
  const std::string data = sq::test::tiny_dataset();
  const std::string args = "seu --export w4a4=" + base + "/export --data " + data +
                           " --trials 3 --images 5 --protect top:2 --seed 9 --threads 2 --out ";
  auto r = run_cli(args + base + "/seu");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("w4a4: "), std::string::npos) << r.output;
  for (const char* file : {"report.md", "seu.json", "trials.csv", "vulnerability_w4a4.png"})
    EXPECT_TRUE(fs::exists(base + "/seu/" + file)) << file;
  const auto j = nlohmann::json::parse(std::ifstream(base + "/seu/seu.json"));
  EXPECT_EQ(j["format"], "spacequant.seu/1");
  const auto& e = j["exports"][0];
  EXPECT_EQ(e["baseline"]["trials"].get<int>(), 3 * static_cast<int>(e["baseline"]["spaces"].size()));
  EXPECT_GT(e["baseline"]["frames"].get<int>(), 1);
  ASSERT_EQ(e["protected_units"].size(), 2u);
  ASSERT_EQ(e["mitigations"].size(), 2u);
  for (const auto& m : e["mitigations"]) {
    for (const auto& u : m["units"]) {
      if (m["mitigation"] == "tmr") EXPECT_EQ(u["memory_bits_after"], 3 * u["memory_bits_before"].get<int64_t>());
      if (m["mitigation"] == "ecc") EXPECT_GT(u["memory_bits_after"], u["memory_bits_before"]);
      EXPECT_GT(u["resources_after"]["lut"], u["resources_before"]["lut"]);
      EXPECT_EQ(u["sdc_fraction_after"], 0.0);  // one upset per trial: corrected, or outvoted
    }
    EXPECT_GE(m["budget"]["total"]["lut"], e["budget"]["total"]["lut"]);
  }
  const std::string md = sq::read_text_file(base + "/seu/report.md");
  EXPECT_NE(md.find("### Mitigations"), std::string::npos);
  EXPECT_NE(md.find("vulnerability_w4a4.png"), std::string::npos);
  // The same seed, the same trials.
  r = run_cli(args + base + "/seu2");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_EQ(sq::read_text_file(base + "/seu/trials.csv"), sq::read_text_file(base + "/seu2/trials.csv"));
}

TEST(SeuCli, BadInputIsNamed) {
  const std::string base = exported();
  const std::string data = sq::test::tiny_dataset();
  const std::string ok = " --export " + base + "/export --data " + data + " --trials 1 --images 2";
  auto r = run_cli("seu" + ok + " --targets weight --out " + base + "/bad1");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("allowed weights, thresholds, activations"), std::string::npos) << r.output;
  r = run_cli("seu" + ok + " --protect features.99 --out " + base + "/bad2");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("features.99"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("features.0.0"), std::string::npos) << r.output;  // the units it has
  r = run_cli("seu --export " + base + " --data " + data + " --out " + base + "/bad3");
  EXPECT_EQ(r.rc, 1);
  EXPECT_NE(r.output.find("int/graph.json"), std::string::npos) << r.output;
  r = run_cli("seu" + ok + " --scope everywhere --out " + base + "/bad4");
  EXPECT_NE(r.output.find("allowed layer, design"), std::string::npos) << r.output;
  r = run_cli("seu" + ok + " --persistence forever --out " + base + "/bad5");
  EXPECT_NE(r.output.find("allowed persistent, transient"), std::string::npos) << r.output;
  r = run_cli("seu" + ok + " --mitigations scrub --out " + base + "/bad6");
  EXPECT_NE(r.output.find("allowed ecc, tmr"), std::string::npos) << r.output;
  // A full output directory is kept unless --force.
  fs::create_directories(base + "/full");
  std::ofstream(base + "/full/keep.txt") << "mine";
  r = run_cli("seu" + ok + " --out " + base + "/full");
  EXPECT_EQ(r.rc, 1);
  EXPECT_EQ(sq::read_text_file(base + "/full/keep.txt"), "mine");
}

}  // namespace
