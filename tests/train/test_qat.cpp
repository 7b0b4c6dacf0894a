// Quantization-aware training end to end on the tiny synthetic set: int8 QAT from a
// Float32 checkpoint stays close to it, the paper's mixed precision trains without
// NaN, QAT resumes exactly, and predict/eval give the same poses through the model's
// exact evaluation and through the export's integer graph.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <set>
#include <sstream>
#include <nlohmann/json.hpp>

#include "quant/quant_modules.h"
#include "quant/quantized_ursonet.h"
#include "support/test_support.h"
#include "support/tiny_dataset.h"
#include "train/checkpoint.h"
#include "train/divergence.h"
#include "train/quant_diagnostics.h"
#include "train/evaluation.h"
#include "train/trainer.h"
#include "util/fs.h"

namespace fs = std::filesystem;
using sq::test::tiny_config;

namespace {

std::string tmp(const std::string& name) {
  const std::string d = (fs::temp_directory_path() / (name + "_" + std::to_string(::getpid()))).string();
  fs::remove_all(d);
  return d;
}

// A Float32 run trained once per process, the starting point of every QAT run.
const std::string& float_run() {
  static const std::string out = [] {
    const std::string d = tmp("sq_qat_float");
    auto c = tiny_config(d);
    c.epochs = 6;
    c.augment = false;
    c.milestones = {0.8};
    sq::train(c);
    return d;
  }();
  return out;
}

sq::TrainConfig qat_config(const std::string& out, const std::string& bits) {
  auto c = tiny_config(out);
  c.bits = bits;
  c.init = float_run() + "/best.pt";
  c.epochs = 3;
  c.lr = 0.001;
  c.milestones = {2};
  c.augment = false;
  c.calib_steps = 2;
  return c;
}

}  // namespace

TEST(Qat, Int8FromFloatEndsCloseToTheFloatModel) {
  // The same fine-tuning in Float32 is the reference.
  const auto float_res = sq::train(qat_config(tmp("sq_qat_float_tuned"), "float"));
  const std::string out = tmp("sq_qat_int8");
  auto res = sq::train(qat_config(out, "int8"));
  ASSERT_EQ(res.history.size(), 3u);
  std::printf("val ESA: Float32 fine-tuned %.4f, int8 QAT %.4f\n", float_res.best.esa_score, res.best.esa_score);
  EXPECT_NEAR(res.best.esa_score, float_res.best.esa_score, 0.05 * float_res.best.esa_score);
  // The checkpoint is quantized, and calibration moved every learned scale off its default.
  auto q = sq::load_checkpoint(out + "/best.pt");
  ASSERT_TRUE(q.model->quantized());
  EXPECT_EQ(q.meta.bits, sq::BitWidthConfig::preset("int8", q.model->table()).to_json());
  for (const auto& a : sq::act_quantizers(*q.model)) {
    if (!a->options().learned) continue;
    const double def = (a->options().is_signed ? 4.0 : 6.0) / a->range().qmax;
    EXPECT_GT(std::abs(a->scale_value() - def), 1e-4 * def);
  }
}

TEST(Qat, PaperConfigTrainsWithoutNanAndResumesExactly) {
  const std::string full = tmp("sq_qat_paper_full"), part = tmp("sq_qat_paper_part");
  auto res = sq::train(qat_config(full, "paper"));
  ASSERT_EQ(res.history.size(), 3u);
  for (const auto& r : res.history) {
    EXPECT_TRUE(std::isfinite(r.train_loss));
    EXPECT_TRUE(std::isfinite(r.val.esa_score));
  }
  auto c = qat_config(part, "paper");
  c.stop_after = 1;
  sq::train(c);
  sq::TrainConfig resume;
  resume.out = part;
  resume.resume = true;
  resume.threads = 1;
  sq::train(resume);
  auto a = sq::load_checkpoint(full + "/last.pt").model, b = sq::load_checkpoint(part + "/last.pt").model;
  auto pb = b->named_parameters(true);
  for (const auto& p : a->named_parameters(true)) EXPECT_TRUE(torch::equal(p.value(), pb[p.key()])) << p.key();
}

// Trained QAT checkpoints (int8, the paper's map): predict through the model (its exact
// evaluation) and through the export's integer graph writes the same CSV byte for byte,
// eval the same metrics, and `agreement` finds no value whose codes differ.
TEST(Qat, PredictTorchAndIntWriteIdenticalCsvs) {
  for (const std::string bits : {"int8", "paper"}) {
    SCOPED_TRACE(bits);
    const std::string out = tmp("sq_qat_engine_" + bits);
    sq::train(qat_config(out, bits));
    const std::string base = " --data " + sq::test::tiny_dataset() + " --checkpoint " + out + "/best.pt --threads 1";
    for (const std::string split : {"val", "test"}) {
      auto torch_run = sq::test::run_cli("predict" + base + " --split " + split + " --engine torch --out " + out + "/t.csv");
      auto int_run = sq::test::run_cli("predict" + base + " --split " + split + " --engine int --out " + out + "/i.csv");
      ASSERT_EQ(torch_run.rc, 0) << torch_run.output;
      ASSERT_EQ(int_run.rc, 0) << int_run.output;
      const std::string t = sq::read_text_file(out + "/t.csv"), i = sq::read_text_file(out + "/i.csv");
      EXPECT_EQ(t, i) << split;
      // Not a collapsed model: a distinct pose on every row.
      std::set<std::string> poses;
      std::istringstream lines(t);
      int rows = 0;
      for (std::string line; std::getline(lines, line); ++rows) poses.insert(line.substr(line.find(',')));
      EXPECT_GE(rows, 4);
      EXPECT_EQ(static_cast<int>(poses.size()), rows) << split;
    }
    auto te = sq::test::run_cli("eval" + base + " --engine torch --json " + out + "/torch.json");
    auto ie = sq::test::run_cli("eval" + base + " --engine int --json " + out + "/int.json");
    ASSERT_EQ(te.rc, 0) << te.output;
    ASSERT_EQ(ie.rc, 0) << ie.output;
    EXPECT_EQ(sq::read_json_file(out + "/torch.json"), sq::read_json_file(out + "/int.json"));
    auto agree = sq::test::run_cli("agreement" + base + " --json " + out + "/agreement.json");
    ASSERT_EQ(agree.rc, 0) << agree.output;
    const auto j = sq::read_json_file(out + "/agreement.json");
    EXPECT_EQ(j["integer_vs_exact"]["differ"], 0);
    EXPECT_GT(j["integer_vs_exact"]["codes"].get<int64_t>(), 100000);
    EXPECT_THAT(agree.output, ::testing::HasSubstr("The integer graph equals the exact evaluation"));
    std::printf("[%s] fake quant vs exact: %lld of %lld codes differ\n", bits.c_str(),
                static_cast<long long>(j["fake_quant_vs_exact"]["differ"].get<int64_t>()),
                static_cast<long long>(j["fake_quant_vs_exact"]["codes"].get<int64_t>()));
  }
  const std::string base = "eval --data " + sq::test::tiny_dataset() + " --checkpoint " + float_run() + "/best.pt";
  auto bad = sq::test::run_cli(base + " --engine fpga");
  EXPECT_NE(bad.rc, 0);
  EXPECT_THAT(bad.output, ::testing::HasSubstr("'fpga'"));
  EXPECT_THAT(bad.output, ::testing::HasSubstr("int"));
  auto float_int = sq::test::run_cli(base + " --engine int");
  EXPECT_NE(float_int.rc, 0);
  EXPECT_THAT(float_int.output, ::testing::HasSubstr("Float32"));
  auto float_agree = sq::test::run_cli("agreement --data " + sq::test::tiny_dataset() + " --checkpoint " + float_run() +
                                       "/best.pt");
  EXPECT_NE(float_agree.rc, 0);
  EXPECT_THAT(float_agree.output, ::testing::HasSubstr("Float32"));
}

TEST(Qat, CliUsesFineTuningDefaultsAndRejectsBadBits) {
  const std::string out = tmp("sq_qat_cli");
  const std::string args = "train --data " + sq::test::tiny_dataset() + " --out " + out +
                           " --image-size 48x64 --width-mult 0.25 --ori-bins 4 --batch 8 --threads 1 --calib-steps 1"
                           " --stop-after 1 --init " + float_run() + "/best.pt";
  auto r = sq::test::run_cli(args + " --bits w4a4");
  ASSERT_EQ(r.rc, 0) << r.output;
  EXPECT_THAT(r.output, ::testing::HasSubstr("calibrated"));
  const auto cfg = sq::read_json_file(out + "/config.json");
  EXPECT_EQ(cfg["epochs"], 20);
  EXPECT_EQ(cfg["milestones"], nlohmann::json({7.0, 15.0}));
  EXPECT_DOUBLE_EQ(cfg["lr"].get<double>(), 0.001);
  EXPECT_EQ(cfg["bits"], "w4a4");

  auto bad = sq::test::run_cli(args + " --force --bits w9a4");
  EXPECT_NE(bad.rc, 0);
  EXPECT_THAT(bad.output, ::testing::HasSubstr("weight_bits 9"));

  // Without the model flags the run takes the init's model (48x64, width 0.25, 4 bins),
  // not the flags' defaults (240x240, width 1.0, 16 bins); a size given on purpose wins.
  const std::string bare = "train --data " + sq::test::tiny_dataset() + " --out " + out +
                           " --batch 8 --threads 1 --calib-steps 1 --stop-after 1 --force --bits w4a4 --init " +
                           float_run() + "/best.pt";
  r = sq::test::run_cli(bare);
  ASSERT_EQ(r.rc, 0) << r.output;
  auto model = sq::read_checkpoint_meta(out + "/last.pt").model;
  EXPECT_EQ(model.image_h, 48);
  EXPECT_EQ(model.image_w, 64);
  EXPECT_DOUBLE_EQ(model.width_mult, 0.25);
  EXPECT_EQ(model.ori_bins, 4);
  r = sq::test::run_cli(bare + " --image-size 32x48");
  ASSERT_EQ(r.rc, 0) << r.output;
  model = sq::read_checkpoint_meta(out + "/last.pt").model;
  EXPECT_EQ(model.image_h, 32);
  EXPECT_EQ(model.ori_bins, 4);
}

// Quantizer health: a healthy QAT model passes; one whose block-1 shared quantizer is
// forced dead (scale so large every code is 0) is flagged dead, its output constant,
// by the library, by the trainer's report and by `inspect` (exit 1).
TEST(QuantDiagnostics, HealthyModelPassesAForcedDeadQuantizerIsFlagged) {
  const std::string out = tmp("sq_qat_health");
  auto c = qat_config(out, "paper");
  c.epochs = 1;
  sq::train(c);
  const auto report = sq::read_json_file(out + "/quant_report.json");
  EXPECT_EQ(report["when"], "after epoch 1");
  auto loaded = sq::load_checkpoint(out + "/best.pt");
  const sq::Dataset ds = sq::open_dataset(sq::test::tiny_dataset());
  sq::LoaderOptions lo;
  lo.batch_size = 8;
  lo.image_size = sq::ImageSize{48, 64};
  lo.workers = 1;
  sq::DataLoader loader(sq::samples_for_split(ds, out + "/best.pt", "val"), ds.camera, lo);
  const auto healthy = sq::inspect_quantization(loaded.model, loader, 0, torch::kCPU);
  EXPECT_FALSE(healthy.constant_output());
  EXPECT_GT(healthy.distinct_outputs, 1);
  ASSERT_FALSE(healthy.quantizers.empty());
  for (const auto& q : healthy.quantizers) {
    EXPECT_FALSE(q.dead()) << q.name;
    EXPECT_GE(q.distinct, 2) << q.name;
    EXPECT_TRUE(std::isfinite(q.scale) && q.scale > 0) << q.name;
    EXPECT_LT(q.zeros, 1.0) << q.name;
  }
  ASSERT_EQ(healthy.weights.size(), 52u);
  for (const auto& w : healthy.weights) {
    EXPECT_GT(w.relative_error, 0.0) << w.layer;  // 3..6-bit weights cannot be exact
    EXPECT_LT(w.relative_error, 1.0) << w.layer;
  }
  // The input quantizer: 8-bit pixels, at most 256 codes, all at or above 0.
  EXPECT_EQ(healthy.quantizers.front().name, "features.0.0.input_quant");
  EXPECT_LE(healthy.quantizers.front().distinct, 256);
  EXPECT_EQ(healthy.quantizers.front().low, healthy.quantizers.front().zeros);

  {
    torch::NoGradGuard g;
    for (auto& item : loaded.model->named_parameters(true))
      if (item.key() == "features.1.shared_quant.log_scale") item.value().fill_(std::log(1e6));
  }
  const auto dead = sq::inspect_quantization(loaded.model, loader, 0, torch::kCPU);
  EXPECT_TRUE(dead.constant_output());
  EXPECT_EQ(dead.distinct_outputs, 1);
  const auto warnings = dead.warnings();
  ASSERT_GE(warnings.size(), 2u);
  EXPECT_THAT(warnings[0], ::testing::HasSubstr("collapsed"));
  EXPECT_THAT(warnings[1], ::testing::HasSubstr("features.1.shared_quant is dead"));
  sq::CheckpointMeta meta = loaded.meta;
  sq::save_checkpoint(out + "/dead.pt", loaded.model, meta, nullptr);
  auto cli = sq::test::run_cli("inspect --data " + sq::test::tiny_dataset() + " --checkpoint " + out + "/dead.pt --threads 1");
  EXPECT_EQ(cli.rc, 1) << cli.output;
  EXPECT_THAT(cli.output, ::testing::HasSubstr("WARNING: the backbone output is the same for all"));
  EXPECT_THAT(cli.output, ::testing::HasSubstr("DEAD"));
  auto ok = sq::test::run_cli("inspect --data " + sq::test::tiny_dataset() + " --checkpoint " + out + "/best.pt --threads 1");
  EXPECT_EQ(ok.rc, 0) << ok.output;
  EXPECT_THAT(ok.output, ::testing::HasSubstr("no dead quantizer"));
}

// Before a checkpoint is written: a healthy quantized model passes; a NaN weight and an
// activation scale at its floor are each an error naming the tensor and the checkpoint
// that is kept.
TEST(QuantDiagnostics, BrokenStateIsAnErrorBeforeAnyCheckpoint) {
  const sq::ModelConfig mc = sq::test::tiny_model_config();
  const auto bits = sq::BitWidthConfig::load("paper", sq::LayerTable::build(mc));
  auto fresh = [&] { return sq::make_ursonet(mc, bits); };
  auto model = fresh();
  sq::check_trainable_state(model, 3, "RUN/last.pt");  // healthy: no error
  torch::NoGradGuard g;
  auto params = model->named_parameters(true);
  params["features.5.conv.1.0.weight"].view(-1)[7] = std::nan("");
  EXPECT_THAT(sq::test::error_of([&] { sq::check_trainable_state(model, 3, "RUN/last.pt"); }),
              ::testing::AllOf(::testing::HasSubstr("after epoch 3: parameter 'features.5.conv.1.0.weight' holds NaN"),
                               ::testing::HasSubstr("'RUN/last.pt' keeps the state before it")));
  model = fresh();
  std::string act_scale;
  for (const auto& p : model->named_parameters(true))
    if (sq::is_quantizer_state(p.key()) && p.value().dim() == 0 && act_scale.empty()) act_scale = p.key();
  ASSERT_FALSE(act_scale.empty());
  model->named_parameters(true)[act_scale].fill_(-200.0);  // log domain: exp(-200) is 0 in float32
  try {
    sq::check_trainable_state(model, 1, "RUN/last.pt");
    ADD_FAILURE() << "a collapsed scale passed";
  } catch (const sq::TrainingDiverged& d) {
    EXPECT_THAT(d.what(), ::testing::HasSubstr("activation quantizer scale '" + act_scale + "' = 0 reached its floor"));
    EXPECT_EQ(d.epoch(), 1);
    EXPECT_EQ(d.tensor(), act_scale);
  }
  model->named_parameters(true)[act_scale].fill_(200.0);
  EXPECT_THAT(sq::test::error_of([&] { sq::check_trainable_state(model, 2, "RUN/last.pt"); }),
              ::testing::HasSubstr("reached infinity"));
}

// `train` alone: a divergence (SPACEQUANT_FAULT_LR: the run at a million times its
// learning rate) is a named error that keeps last.pt as it was; with --retries 1 it is
// restarted once from last.pt at 0.3 times the learning rate (RUN/retries.json, the
// run's config.json), then named with the retry.
TEST(Qat, ADivergenceIsANamedErrorAndRetriesRestartFromLastPt) {
  const std::string out = tmp("sq_qat_diverge");
  const std::string args = "train --data " + sq::test::tiny_dataset() + " --out " + out +
                           " --image-size 48x64 --width-mult 0.25 --ori-bins 4 --batch 8 --threads 1 --calib-steps 1"
                           " --epochs 3 --init " + float_run() + "/best.pt --bits w4a4";
  auto r = sq::test::run_cli(args + " --stop-after 1");
  ASSERT_EQ(r.rc, 0) << r.output;
  const std::string faulty = "SPACEQUANT_FAULT_LR=sq_qat_diverge=1e6 " + std::string(SPACEQUANT_CLI_PATH) +
                             " train --out " + out + " --resume --threads 1";
  r = sq::test::run_shell(faulty);
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::AllOf(::testing::HasSubstr("epoch 2"), ::testing::HasSubstr("keeps the state before it")));
  EXPECT_FALSE(sq::file_exists(out + "/retries.json"));
  EXPECT_EQ(sq::read_checkpoint_meta(out + "/last.pt").epoch, 1);
  r = sq::test::run_shell(faulty + " --retries 1");
  EXPECT_NE(r.rc, 0);
  EXPECT_THAT(r.output, ::testing::HasSubstr("retry 1 of 1: from last.pt (epoch 1) at lr 0.0003"));
  EXPECT_THAT(r.output, ::testing::HasSubstr("after 1 restarts at lower learning rates"));
  const auto retries = sq::read_json_file(out + "/retries.json");
  ASSERT_EQ(retries.size(), 1u);
  EXPECT_EQ(retries[0]["epoch"], 2);
  EXPECT_EQ(retries[0]["restart"], "last.pt (epoch 1)");
  EXPECT_DOUBLE_EQ(sq::read_json_file(out + "/config.json")["lr"].get<double>(), 0.3 * 0.001);
  EXPECT_EQ(sq::read_checkpoint_meta(out + "/last.pt").epoch, 1);
  auto bad = sq::test::run_cli("train --out " + out + " --resume --retries 11");
  EXPECT_NE(bad.rc, 0);
  EXPECT_THAT(bad.output, ::testing::HasSubstr("--retries 11 is outside 0..10"));
}
