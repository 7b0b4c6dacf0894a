// `spacequant study` end to end on a tiny synthetic dataset: every stage writes its
// outputs, report.md carries the Table I rows from them (the integer engine and csim
// rows equal the allocated mixed row exactly), a study killed during a stage resumes
// and skips what was finished, and bad input is named.
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <thread>

#include "study/study.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace {

using namespace sq::test;

const char* kTiny =
    " --image-size 32x32 --width-mult 0.35 --ori-bins 4 --batch 8 --float-epochs 2 --qat-epochs 1 --sweep-epochs 1"
    " --sweep-layers 0,4 --target-fps 5000 --workers 1";

std::string make_data(const std::string& root) {
  const auto r = run_cli("synth --out " + root + "/data --count 24 --test-count 2 --size 64x48 --seed 4");
  EXPECT_EQ(r.rc, 0) << r.output;
  return root + "/data";
}

nlohmann::json read(const std::string& path) { return nlohmann::json::parse(std::ifstream(path)); }

TEST(Study, TinyStudyKilledMidwayResumesAndReports) {
  const std::string root = (fs::temp_directory_path() / "sq_study").string();
  fs::remove_all(root);
  fs::create_directories(root);
  const std::string data = make_data(root), out = root + "/study";

  // Start it in the background and kill it once the float stage is recorded.
  const std::string log = root + "/first.log";
  const auto start = run_shell(std::string(SPACEQUANT_CLI_PATH) + " study --data " + data + " --out " + out + kTiny +
                               " > " + log + " 2>&1 & echo $!");
  const pid_t pid = static_cast<pid_t>(std::stol(start.output));
  bool float_done = false;
  for (int i = 0; i < 1200 && !float_done; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    if (fs::exists(out + "/study.json")) {
      try {
        float_done = read(out + "/study.json")["stages"].contains("float");
      } catch (const nlohmann::json::exception&) {
      }
    }
  }
  ASSERT_TRUE(float_done) << std::ifstream(log).rdbuf();
  ::kill(pid, SIGKILL);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_FALSE(read(out + "/study.json")["stages"].contains("csim"));

  // Resume: float is skipped, everything else runs to the report.
  auto r = run_cli("study --out " + out + " --resume --workers 1");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("study float: done before"), std::string::npos) << r.output;
  const auto state = read(out + "/study.json");
  for (const auto& s : sq::study_stages()) EXPECT_TRUE(state["stages"].contains(s)) << s;
  for (const char* f : {"float/best.pt", "int8/best.pt", "paper/best.pt", "allocated/best.pt", "allocated.json",
                        "sensitivity/results.csv", "eval.json", "csim.json", "export/model.onnx", "export/hls/top.cpp",
                        "report.md"})
    EXPECT_TRUE(fs::exists(out + "/" + f)) << f;

  // The sweep measured the two layers asked for, plus its baseline.
  std::ifstream csv(out + "/sensitivity/results.csv");
  int lines = 0;
  for (std::string l; std::getline(csv, l);) ++lines;
  EXPECT_EQ(lines, 1 + 3);

  // Table I rows: the integer engine's and csim's metrics equal the allocated model's.
  const auto eval = read(out + "/eval.json")["rows"];
  ASSERT_EQ(eval.size(), 5u);
  EXPECT_EQ(eval[0]["name"], "Float32");
  // To every digit: the rows are one exact evaluation, whichever engine runs it.
  for (const char* k : {"esa_score", "e_q_deg", "e_t_m", "count"}) EXPECT_EQ(eval[4][k], eval[3][k]) << k;
  const auto agreement = read(out + "/eval.json")["agreement"];
  EXPECT_EQ(agreement["integer_vs_exact"]["differ"], 0);
  EXPECT_GT(agreement["integer_vs_exact"]["codes"].get<int64_t>(), 0);
  EXPECT_GE(agreement["fake_quant_vs_exact"]["differ"].get<int64_t>(), 0);
  const auto csim = read(out + "/csim.json");
  EXPECT_TRUE(csim["bit_exact"].get<bool>());
  EXPECT_GT(csim["images"].get<int>(), 0);
  EXPECT_EQ(csim["metrics"]["esa_score"], eval[4]["esa_score"]);
  EXPECT_EQ(csim["metrics"]["e_q_deg"], eval[4]["e_q_deg"]);
  EXPECT_EQ(csim["metrics"]["count"], eval[4]["count"]);
  std::stringstream report;
  report << std::ifstream(out + "/report.md").rdbuf();
  for (const char* s : {"Table I", "Int8 QAT", "allocated, csim (HLS C++)", "equals the allocated mixed row",
                        "the csim row equals it too", "the integer graph equals the exact evaluation on all",
                        " 0 of ", "Bit-width map", "Folding and resources", "Stage times", ".png"})
    EXPECT_NE(report.str().find(s), std::string::npos) << s << "\n" << report.str();

  // A second resume has nothing left to do.
  r = run_cli("study --out " + out + " --resume");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("0 stages ran, 9 were done before"), std::string::npos) << r.output;
}

TEST(Study, BadInputIsNamed) {
  const std::string root = (fs::temp_directory_path() / "sq_study_bad").string();
  fs::remove_all(root);
  fs::create_directories(root + "/busy");
  std::ofstream(root + "/busy/file") << "x";
  auto r = run_cli("study --data " + root + " --out " + root + "/x --scale medium");
  EXPECT_NE(r.rc, 0);
  EXPECT_NE(r.output.find("'medium'"), std::string::npos) << r.output;
  r = run_cli("study --out " + root + "/nothing --resume");
  EXPECT_NE(r.rc, 0);
  EXPECT_NE(r.output.find("nothing to resume"), std::string::npos) << r.output;
  r = run_cli("study --data " + root + " --out " + root + "/busy");
  EXPECT_NE(r.rc, 0);
  EXPECT_NE(r.output.find("--force"), std::string::npos) << r.output;
  EXPECT_TRUE(fs::exists(root + "/busy/file"));
}

}  // namespace
