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

#include "models/layer_table.h"
#include "quant/bitwidth_config.h"
#include "study/report.h"
#include "study/study.h"
#include "train/checkpoint.h"
#include "sensitivity/method_choice.h"
#include "support/doc_examples.h"
#include "support/test_support.h"

namespace fs = std::filesystem;

namespace {

using namespace sq::test;

const char* kTiny =
    " --image-size 32x32 --width-mult 0.35 --ori-bins 4 --batch 8 --float-epochs 2 --qat-epochs 1 --sweep-epochs 1"
    " --sweep-layers 0,4 --ptq-images 8 --hessian-samples 4 --target-fps 5000 --rtlsim-images 2 --workers 1"
    " --compare-seeds 2 --compare-random 1 --compare-epochs 1 --codesign-rates 5000 --deploy-size 48x48 --no-codesign-synth";

std::string make_data(const std::string& root) {
  const auto r = run_cli("render --out " + root + "/data --count 24 --test-count 2 --size 64x48 --seed 4");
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
  for (const char* f : {"float/best.pt", "int8/best.pt", "paper/best.pt", "allocated/best.pt", "paper_seed2/best.pt",
                        "allocated_seed2/best.pt", "allocated_fpga/best.pt", "allocated_fpga.json", "allocated.json", "allocation.json", "allocated_bit_width.json",
                        "sensitivity/results.csv", "eval.json", "csim.json", "rtlsim.json", "export/model.onnx",
                        "export/hls/top.cpp", "export/rtl/spacequant_top.v", "compare/b1/comparison.json",
                        "compare/b0.7/comparison.json", "compare/pareto_kbits.png", "compare/pareto.md",
                        "codesign/frontier.json", "codesign/frontier.png", "codesign/chosen/rtlsim.json", "report.md"})
    EXPECT_TRUE(fs::exists(out + "/" + f)) << f;

  // The qat sweep measured the two layers asked for and its two baselines; ptq every
  // layer and two baselines; hessian every layer and its Float32 baseline.
  std::ifstream csv(out + "/sensitivity/results.csv");
  int lines = 0;
  for (std::string l; std::getline(csv, l);) ++lines;
  EXPECT_EQ(lines, 1 + 4 + 54 + 53);
  // The FPGA-SpacePose form of the allocation is the same map; the seed-2 runs used the
  // next seed on the first one's split.
  const auto table = sq::LayerTable::build(sq::read_checkpoint_meta(out + "/allocated/best.pt").model);
  EXPECT_EQ(sq::BitWidthConfig::load(out + "/allocated_bit_width.json", table).to_json(),
            sq::BitWidthConfig::load(out + "/allocated.json", table).to_json());
  EXPECT_EQ(read(out + "/paper_seed2/config.json")["seed"], read(out + "/paper/config.json")["seed"].get<uint64_t>() + 1);
  EXPECT_EQ(read(out + "/paper_seed2/split.json"), read(out + "/paper/split.json"));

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
  // The Verilog of the same design, cycle by cycle, equals the integer engine too.
  const auto rtlsim = read(out + "/rtlsim.json");
  EXPECT_TRUE(rtlsim["bit_exact"].get<bool>()) << rtlsim.dump(1);
  EXPECT_GT(rtlsim["frames"].get<int>(), 0);
  EXPECT_GT(rtlsim["fps"].get<double>(), 0);
  // Its row (its codes through the heads) equals the allocated model's on the same frames.
  EXPECT_EQ(rtlsim["metrics"]["count"], rtlsim["frames"]);
  for (const char* k : {"esa_score", "e_q_deg", "e_t_m", "count"})
    EXPECT_EQ(rtlsim["metrics"][k], rtlsim["reference_metrics"][k]) << k;
  EXPECT_GT(rtlsim["metrics"]["esa_score"].get<double>(), 0);
  // The allocation read the method the sweep's evidence ranks best, and says why.
  const auto allocation = read(out + "/allocation.json");
  const sq::MethodChoice choice = sq::choose_allocation_method(sq::read_sweep_results(out + "/sensitivity"), table);
  EXPECT_EQ(allocation["method"], choice.method);
  EXPECT_EQ(allocation["method_reason"], choice.reason);
  // The codesign stage: the frontier at the deployment size, read with the same method;
  // its chosen design simulated bit-exactly on the study's rtlsim frames.
  const auto frontier = read(out + "/codesign/frontier.json");
  EXPECT_EQ(frontier["allocation_method"]["method"], allocation["method"]);
  EXPECT_EQ(frontier["config"]["deploy_size"], nlohmann::json::array({48, 48}));
  EXPECT_TRUE(frontier["chosen"]["rtlsim"]["bit_exact"].get<bool>()) << frontier["chosen"].dump(1);
  EXPECT_EQ(frontier["chosen"]["rtlsim"]["frames"], 2);
  EXPECT_FALSE(frontier["chosen"].contains("synthesis"));
  std::stringstream report;
  report << std::ifstream(out + "/report.md").rdbuf();
  for (const char* s : {"Table I", "Int8 QAT", "allocated, csim (HLS C++)", "equals the allocated mixed row",
                        "the csim row equals it too", "allocated, rtlsim (Verilog), first 2 val images",
                        "its row equals the allocated model's on the same frames", "the integer graph equals the exact evaluation on all",
                        " 0 of ", "Bit-width map", "Folding and resources", "Stage times", ".png",
                        "Sensitivity methods", "Rank agreement", "Allocation against the paper map",
                        "Quantizer health", "`paper_seed2`: ", "equal LUT and BRAM18",
                        "Does the allocation beat maps of equal cost?", "0.7 of the paper map's weight memory",
                        "against random_1 **", "against paper **", "compare/pareto_kbits.png",
                        "How fast at the paper map's accuracy? (codesign)", "- target 5000.0 FPS at 187.5 MHz", "- FIFOs: ", "codesign/frontier.png", "(chosen: "})
    EXPECT_NE(report.str().find(s), std::string::npos) << s << "\n" << report.str();

  // A second resume has nothing left to do.
  r = run_cli("study --out " + out + " --resume");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_NE(r.output.find("0 stages ran, " + std::to_string(sq::study_stages().size()) + " were done before"),
            std::string::npos)
      << r.output;
  EXPECT_EQ(read(out + "/eval.json")["seed_rows"].size(), 4u);
  EXPECT_EQ(read(out + "/eval.json")["diagnostics"].size(), 7u);
  // The FPGA allocation stays within the paper map's LUT and BRAM18.
  const auto fpga = read(out + "/allocation.json")["fpga"];
  EXPECT_LE(fpga["used"].empty() ? 0.0 : fpga["used"][0].get<double>(), fpga["budget_lut"].get<double>());
  EXPECT_LE(fpga["used"].empty() ? 0.0 : fpga["used"][1].get<double>(), fpga["budget_bram18"].get<double>());
  EXPECT_GT(fpga["budget_lut"].get<double>(), 0.0);
}

TEST(StudyReport, TheAllocationWinsLosesOrTiesAgainstTheSeedSpread) {
  // Paper seeds 0.50, 0.52 (s = 0.01414), allocated 0.40, 0.41 (s = 0.00707):
  // sigma = sqrt(0.0002 / 2 + 0.00005 / 2) = 0.01118, difference 0.105.
  auto m = sq::compare_maps({0.50, 0.52}, {0.40, 0.41});
  EXPECT_NEAR(m.difference, 0.105, 1e-12);
  EXPECT_NEAR(m.sigma, std::sqrt(0.000125), 1e-12);
  EXPECT_EQ(m.verdict, "won");
  EXPECT_EQ(sq::compare_maps({0.40, 0.41}, {0.50, 0.52}).verdict, "lost");
  EXPECT_EQ(sq::compare_maps({0.50, 0.52}, {0.505, 0.515}).verdict, "tied");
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
  // The compare stage's knobs and a method the sensitivity stage does not run.
  for (const auto& [args, named] : std::vector<std::pair<std::string, std::string>>{
           {"--compare-budgets 1.0,x", "'x' is not a number"},
           {"--compare-budgets 1.5", "1.5 is not a fraction"},
           {"--compare-seeds 0", "--compare-seeds 0"},
           {"--allocation-method hessian-int8", "'hessian-int8': allowed: auto, qat, ptq, hessian"},
           {"--codesign-rates 500,250", "250: allowed: frame rates above 0, rising"},
           {"--codesign-rates 500 --deploy-size 0x48", "0x48"}}) {
    r = run_cli("study --data " + root + " --out " + root + "/y " + args);
    EXPECT_NE(r.rc, 0) << args;
    EXPECT_NE(r.output.find(named), std::string::npos) << args << "\n" << r.output;
    EXPECT_FALSE(fs::exists(root + "/y/study.json")) << args;  // refused before anything is written
  }
}

}  // namespace

// The study.json of docs/study.md, read by the reader --resume uses.
TEST(Study, TheDocumentedStateReads) {
  const std::string path = sq::test::doc_example("study.md", "study.json");
  const nlohmann::json state = sq::read_study_state(path);
  EXPECT_EQ(state["stages"].size(), sq::study_stages().size());
  const sq::StudyConfig c = sq::study_config_from_json(state["config"], path);
  EXPECT_EQ(c.scale, "quick");
  EXPECT_EQ(c.model.image_h, 96);
  EXPECT_EQ(c.model.ori_bins, 8);
  EXPECT_EQ(c.float_epochs, 8);
  EXPECT_EQ(c.sweep_layers, "roles");
  EXPECT_DOUBLE_EQ(c.target_fps, 250);
}
