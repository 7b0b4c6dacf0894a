// codesign end to end on the tiny set: a two-rate frontier with its table, figure and
// answer; each design's fit against the cost model by hand; a kill -9 loses no finished
// run and --resume completes the same frontier; bad rate lists and boards are named.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <filesystem>
#include <set>
#include <thread>

#include "codesign/codesign.h"
#include "export/dataflow/cost_model.h"
#include "export/exporter.h"
#include "train/checkpoint.h"
#include "sensitivity/sweep_fixture.h"
#include "util/fs.h"

using namespace sq::test;

namespace {

// A Hessian sweep of every layer of the tiny model (one pass), once per process.
const std::string& tiny_hessian_sweep() {
  static const std::string dir = [] {
    sq::SweepConfig c = tiny_sweep_config("sq_codesign_sweep", {});
    c.method = sq::SweepMethod::Hessian;
    c.hessian_samples = 4;
    sq::run_sweep(c);
    return c.out;
  }();
  return dir;
}

// Two rates on the Ultra96 (--method auto), the layers' units within 60% of it, so that the
// allocation binds; one seed, one epoch a run.
std::string codesign_args(const std::string& out, int epochs = 1) {
  return "codesign --sensitivity " + tiny_hessian_sweep() + " --out " + out +
         " --rates 250,4000 --board ultra96 --allocation-budget 0.6 --random 1 --seeds 1 --data " + tiny_dataset() +
         " --init " + tiny_float_checkpoint() + " --epochs " + std::to_string(epochs) +
         " --milestones 0.9 --calib-steps 1 --threads 1 --workers 1 --report-split holdout"
         " --holdout-fraction 0.2 --bootstrap 300 --measure-frames 0 --no-synth";
}

}  // namespace

TEST(Codesign, TwoRateFrontierWithItsFiguresAndFitsByHand) {
  const std::string out = fresh_dir("sq_codesign");
  const auto r = run_cli(codesign_args(out));
  ASSERT_EQ(r.rc, 0) << r.output;
  const nlohmann::json f = sq::read_json_file(out + "/frontier.json");
  // --method auto: the sweep has only Hessian rows, without repeats: that method, said why.
  EXPECT_EQ(f["allocation_method"]["method"], "hessian");
  EXPECT_NE(f["allocation_method"]["reason"].get<std::string>().find("the first method that measured every layer"),
            std::string::npos) << f["allocation_method"];
  // The reference and, at each rate, the allocation and its controls.
  std::set<std::pair<double, std::string>> seen;
  for (const auto& d : f["designs"]) seen.insert({d["fps"].get<double>(), d["role"].get<std::string>()});
  for (double rate : {250.0, 4000.0}) {
    EXPECT_EQ(seen.count({rate, "alloc"}), 1u) << rate;
    EXPECT_EQ(seen.count({rate, "uniform"}), 1u) << rate;
    EXPECT_EQ(seen.count({rate, "random"}), 1u) << rate;
  }
  EXPECT_EQ(seen.count({250.0, "reference"}), 1u);
  // Not a constant model: the scored images differ.
  const auto result = sq::read_json_file(out + "/compare/runs/reference/seed1/result.json");
  std::set<double> distinct;
  for (const auto& v : result["scores"]) distinct.insert(v.get<double>());
  EXPECT_GE(distinct.size(), 4u);
  // Every design's fit, by hand: each resource of its folded design within 85% of the
  // Ultra96, its budget met; the layers' units within the allocation's 60%.
  const sq::Board board = sq::board_by_name("ultra96");
  bool one_by_hand = false;
  for (const auto& d : f["designs"]) {
    const auto& g = d["design"];
    ASSERT_TRUE(g.contains("total")) << d["map"];
    const auto& res = g["total"];
    const bool fits = res["lut"].get<double>() <= 0.85 * board.capacity.lut &&
                      res["bram18"].get<double>() <= 0.85 * board.capacity.bram18 &&
                      res["dsp"].get<double>() <= 0.85 * board.capacity.dsp &&
                      res["uram"].get<double>() <= 0.85 * std::max(board.capacity.uram, 0.0) + 1e-9;
    EXPECT_EQ(g["fits"].get<bool>(), fits) << d["map"] << " " << g.dump();
    if (d["role"] != "reference") {
      EXPECT_LE(d["layer_cost"]["lut"].get<double>(), 0.6 * board.capacity.lut + 1e-6) << d["map"];
      EXPECT_LE(d["layer_cost"]["bram18"].get<double>(), 0.6 * board.capacity.bram18 + 1e-6) << d["map"];
    }
    if (!one_by_hand && d["role"] == "alloc") {
      // The folding of its checkpoint at its rate, done here, gives the same design.
      const sq::FoldingPlan p = sq::fold_checkpoint(g["from"], d["fps"], 187.5, "ultra96");
      EXPECT_DOUBLE_EQ(p.total.lut, res["lut"].get<double>());
      EXPECT_DOUBLE_EQ(p.total.bram18, res["bram18"].get<double>());
      EXPECT_EQ(p.fits, g["fits"].get<bool>());
      one_by_hand = true;
    }
  }
  EXPECT_TRUE(one_by_hand);
  // The answer follows the rows: the highest rate whose allocation fits and is no worse.
  double highest = 0;
  for (const auto& d : f["designs"]) {
    if (d["role"] != "alloc" || !d["design"]["fits"].get<bool>()) continue;
    const std::string v = d["against_reference"]["verdict"];
    if (v == "equivalent" || v == "better") highest = std::max(highest, d["fps"].get<double>());
  }
  EXPECT_DOUBLE_EQ(f["answer"]["highest_fps"].get<double>(), highest);
  const std::string md = sq::read_text_file(out + "/frontier.md");
  EXPECT_NE(md.find(f["answer"]["line"].get<std::string>()), std::string::npos) << md;
  EXPECT_NE(md.find("| 4000 | allocated |"), std::string::npos) << md;
  const cv::Mat png = cv::imread(out + "/frontier.png");
  ASSERT_FALSE(png.empty());
  EXPECT_GT(png.cols, 400);
  // Every map is on disk; identical maps trained once.
  for (const auto& d : f["designs"]) {
    if (d["role"] != "reference") {
      EXPECT_TRUE(sq::file_exists(out + "/" + d["config"].get<std::string>())) << d["map"];
    }
  }
}

// The chosen design measured, at a deployment size other than the training's (48x64):
// exported for it, simulated bit-exactly by Verilator, synthesized by Yosys.
TEST(Codesign, TheChosenDesignIsExportedSimulatedAndSynthesizedAtTheDeploySize) {
  const std::string out = fresh_dir("sq_codesign_measure");
  // Yosys on two units (a sliding window, an MVAU and a VVAU): the whole tiny design is
  // 200 blocks, 11 minutes of Yosys, too long for the suite.
  const std::string kTwoUnits = " --synth-units features.0.0,features.1.conv.0.0";
  std::string args = codesign_args(out);
  args = args.substr(0, args.find(" --measure-frames"));
  args.replace(args.find("--rates 250,4000"), 16, "--rates 250");
  const auto r = run_cli(args + " --no-uniform --random 0 --deploy-size 64x80 --measure-frames 2 --synth-timeout 120" + kTwoUnits);
  ASSERT_EQ(r.rc, 0) << r.output;
  const nlohmann::json f = sq::read_json_file(out + "/frontier.json");
  // Each design folded at the deployment size: the folding by hand at 64x80 agrees, and
  // differs from the folding at the training's size.
  const auto& alloc = f["designs"][1];
  ASSERT_EQ(alloc["role"], "alloc");
  const sq::FoldingPlan at_deploy = sq::fold_checkpoint(alloc["design"]["from"], 250, 187.5, "ultra96", 0.85, 64, 80);
  const sq::FoldingPlan at_training = sq::fold_checkpoint(alloc["design"]["from"], 250, 187.5, "ultra96");
  EXPECT_DOUBLE_EQ(at_deploy.total.lut, alloc["design"]["total"]["lut"].get<double>());
  EXPECT_NE(at_deploy.total.lut, at_training.total.lut);
  EXPECT_NE(sq::read_text_file(out + "/frontier.md").find("for 64x80 input"), std::string::npos);
  // One seed: every verdict inconclusive, no answer, so the reference's design is measured.
  EXPECT_EQ(f["answer"]["highest_fps"].get<double>(), 0.0);
  const nlohmann::json& m = f["chosen"];
  EXPECT_EQ(m["map"], "reference");
  const nlohmann::json e = sq::read_json_file(out + "/chosen/export/export.json");
  EXPECT_EQ(e["image_size"], nlohmann::json::array({64, 80}));
  EXPECT_EQ(e["checkpoint"], out + "/compare/runs/reference/seed1/best.pt");
  // What was exported names the checkpoint's weights: a retrained one is another design.
  EXPECT_EQ(sq::read_json_file(out + "/chosen/design.json")["weights"],
            sq::read_checkpoint_meta(out + "/compare/runs/reference/seed1/best.pt").weights_checksum);
  // rtlsim: both frames, every code equal to the integer engine's.
  ASSERT_FALSE(m["rtlsim"].contains("error")) << m["rtlsim"];
  EXPECT_TRUE(m["rtlsim"]["bit_exact"].get<bool>());
  EXPECT_EQ(m["rtlsim"]["frames"], 2);
  EXPECT_EQ(m["rtlsim"]["mismatches"], 0);
  EXPECT_GT(m["rtlsim"]["codes"].get<int64_t>(), 100);
  EXPECT_GT(m["rtlsim"]["fps"].get<double>(), 0.0);
  // synth-rtl: the two units' blocks mapped, the totals as shares of the Ultra96.
  ASSERT_FALSE(m["synthesis"].contains("error")) << m["synthesis"];
  EXPECT_EQ(m["synthesis"]["timed_out"], 0);
  EXPECT_EQ(m["synthesis"]["blocks"], 4);  // each unit's sliding window and its MVAU / VVAU
  const double lut = m["synthesis"]["lut"].get<double>();
  EXPECT_GT(lut, 100.0);
  EXPECT_DOUBLE_EQ(m["synthesis"]["utilization"]["lut"].get<double>(), lut / sq::board_by_name("ultra96").capacity.lut);
  EXPECT_TRUE(sq::file_exists(out + "/chosen/export/rtl/synthesis.md"));
  EXPECT_NE(sq::read_text_file(out + "/frontier.md").find("## The chosen design measured"), std::string::npos);
  // --resume exports nothing again (Verilator's build and Yosys's cache stand).
  const auto stamp = std::filesystem::last_write_time(out + "/chosen/export/export.json");
  const auto again = run_cli(args + " --no-uniform --random 0 --deploy-size 64x80 --measure-frames 2 --synth-timeout 120 --resume" + kTwoUnits);
  ASSERT_EQ(again.rc, 0) << again.output;
  EXPECT_EQ(std::filesystem::last_write_time(out + "/chosen/export/export.json"), stamp);
  EXPECT_EQ(sq::read_json_file(out + "/frontier.json")["chosen"]["synthesis"]["lut"].get<double>(), lut);
}

TEST(Codesign, KilledRunResumesToTheSameFrontier) {
  const std::string out = fresh_dir("sq_codesign_kill");
  const std::string log = out + ".log";
  const int pid = start_cli_in_background(codesign_args(out, 4), log);  // 4 epochs: runs long enough to be killed
  // Kill it once the first run has finished (its result.json) and before the last.
  const std::string first = out + "/compare/runs/reference/seed1/result.json";
  for (int i = 0; i < 6000 && !sq::file_exists(first); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  ASSERT_TRUE(sq::file_exists(first)) << sq::read_text_file(log);
  kill_and_wait(pid);
  EXPECT_FALSE(sq::file_exists(out + "/frontier.json"));
  const auto kept = sq::read_json_file(first);
  const auto r = run_cli(codesign_args(out, 4) + " --resume");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_EQ(sq::read_json_file(first), kept);  // not trained again
  const nlohmann::json f = sq::read_json_file(out + "/frontier.json");
  EXPECT_EQ(f["designs"].size(), 7u);
  // An uninterrupted codesign gives the same designs and scores (one thread, paired seeds).
  const std::string again = fresh_dir("sq_codesign_again");
  ASSERT_EQ(run_cli(codesign_args(again, 4)).rc, 0);
  const nlohmann::json g = sq::read_json_file(again + "/frontier.json");
  ASSERT_EQ(g["designs"].size(), f["designs"].size());
  for (size_t i = 0; i < f["designs"].size(); ++i) {
    EXPECT_EQ(g["designs"][i]["map"], f["designs"][i]["map"]);
    EXPECT_EQ(g["designs"][i]["esa_mean"], f["designs"][i]["esa_mean"]) << f["designs"][i]["map"];
    EXPECT_EQ(g["designs"][i]["design"]["total"], f["designs"][i]["design"]["total"]);
  }
  EXPECT_EQ(g["answer"], f["answer"]);
  // A design whose checkpoint cannot be read is reported as not folded; the rest stands.
  const std::string broken = again + "/compare/runs/r4000_uniform/seed1/best.pt";
  ASSERT_TRUE(sq::file_exists(broken));
  sq::write_file_atomic(broken, "not a checkpoint");
  const auto r2 = run_cli(codesign_args(again, 4) + " --resume");
  ASSERT_EQ(r2.rc, 0) << r2.output;
  const nlohmann::json h = sq::read_json_file(again + "/frontier.json");
  int folded = 0;
  for (const auto& d : h["designs"]) {
    if (d["map"] == "r4000_uniform") {
      EXPECT_FALSE(d["design"]["fits"].get<bool>());
      EXPECT_NE(d["design"]["binding"].get<std::string>().find("not folded"), std::string::npos) << d["design"];
    } else {
      folded += d["design"].contains("total") ? 1 : 0;
    }
  }
  EXPECT_EQ(folded, 6);
  // --resume with other settings is refused, by name.
  const auto other = run_cli(codesign_args(out, 4) + " --resume --rates 250,500");
  EXPECT_NE(other.rc, 0);
  EXPECT_NE(other.output.find("other settings"), std::string::npos) << other.output;
}

TEST(Codesign, BadRateListsAndBoardsAreNamed) {
  const std::string out = fresh_dir("sq_codesign_bad");
  struct Case {
    std::string args, says;
  };
  const std::string base = "codesign --sensitivity " + out + "/none --out " + out + " --data " + tiny_dataset() + " --init x";
  for (const Case& c : {Case{" --rates 250,abc", "'abc' is not a number"}, Case{" --rates 250,-5", "-5 is not a frame rate above 0"},
                        Case{" --rates 250,500,250", "names 250 twice"}, Case{" --rates ,", "is not a number"},
                        Case{" --board zcu999", "zcu999"}, Case{" --allocation-budget 1.5", "--allocation-budget 1.5"}}) {
    const auto r = run_cli(base + c.args);
    EXPECT_NE(r.rc, 0) << c.args;
    EXPECT_NE(r.output.find(c.says), std::string::npos) << c.args << ": " << r.output;
  }
  // The board's error lists the boards there are.
  const auto r = run_cli(base + " --board zcu999");
  EXPECT_NE(r.output.find("zcu104"), std::string::npos) << r.output;
  // With a sweep that exists: a missing --init, an unknown --method or --reference.
  const std::string real = "codesign --sensitivity " + tiny_hessian_sweep() + " --out " + out + " --data " + tiny_dataset();
  for (const Case& c : {Case{" --init " + out + "/no.pt", "no.pt' does not exist"},
                        Case{" --init " + tiny_float_checkpoint() + " --method bogus", "bogus"},
                        Case{" --init " + tiny_float_checkpoint() + " --reference nomap", "nomap"}}) {
    const auto bad = run_cli(real + c.args);
    EXPECT_NE(bad.rc, 0) << c.args;
    EXPECT_NE(bad.output.find(c.says), std::string::npos) << c.args << ": " << bad.output;
  }
  EXPECT_FALSE(sq::file_exists(out + "/codesign.json"));  // nothing written
}
