// Quantization-aware training end to end on the tiny synthetic set: int8 QAT from a
// Float32 checkpoint stays close to it, the paper's mixed precision trains without
// NaN, QAT resumes exactly, and eval's integer engine agrees with fake quant.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "quant/quant_backbone.h"
#include "support/test_support.h"
#include "support/tiny_dataset.h"
#include "train/checkpoint.h"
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

TEST(Qat, EvalIntegerEngineAgreesWithFakeQuant) {
  const std::string out = tmp("sq_qat_engine");
  sq::train(qat_config(out, "paper"));
  const std::string base = "eval --data " + sq::test::tiny_dataset() + " --checkpoint " + out + "/best.pt --threads 1";
  auto torch_run = sq::test::run_cli(base + " --engine torch --json " + out + "/torch.json");
  auto int_run = sq::test::run_cli(base + " --engine int --json " + out + "/int.json");
  ASSERT_EQ(torch_run.rc, 0) << torch_run.output;
  ASSERT_EQ(int_run.rc, 0) << int_run.output;
  const auto jt = sq::read_json_file(out + "/torch.json"), ji = sq::read_json_file(out + "/int.json");
  EXPECT_NEAR(jt["esa_score"].get<double>(), ji["esa_score"].get<double>(), 1e-9);
  EXPECT_NEAR(jt["e_q_deg"].get<double>(), ji["e_q_deg"].get<double>(), 1e-6);
  EXPECT_NEAR(jt["e_t_m"].get<double>(), ji["e_t_m"].get<double>(), 1e-6);

  auto bad = sq::test::run_cli(base + " --engine fpga");
  EXPECT_NE(bad.rc, 0);
  EXPECT_THAT(bad.output, ::testing::HasSubstr("'fpga'"));
  EXPECT_THAT(bad.output, ::testing::HasSubstr("int"));
  auto float_int = sq::test::run_cli("eval --data " + sq::test::tiny_dataset() + " --checkpoint " + float_run() +
                                     "/best.pt --engine int");
  EXPECT_NE(float_int.rc, 0);
  EXPECT_THAT(float_int.output, ::testing::HasSubstr("Float32"));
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
}
