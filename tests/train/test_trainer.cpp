// Trainer: the loss falls on a tiny synthetic set, --resume after an interruption
// gives exactly the weights of an uninterrupted run, and the schedule is MultiStepLR.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <unistd.h>

#include <filesystem>
#include <nlohmann/json.hpp>

#include "support/test_support.h"
#include "support/tiny_dataset.h"
#include "train/checkpoint.h"
#include "train/evaluation.h"
#include "train/trainer.h"
#include "util/error.h"
#include "util/fs.h"

namespace fs = std::filesystem;

namespace {

using sq::test::tiny_config;

void expect_same_weights(const std::string& a, const std::string& b) {
  auto ma = sq::load_checkpoint(a).model, mb = sq::load_checkpoint(b).model;
  auto pa = ma->named_parameters(true), pb = mb->named_parameters(true);
  ASSERT_EQ(pa.size(), pb.size());
  for (const auto& p : pa) EXPECT_TRUE(torch::equal(p.value(), pb[p.key()])) << p.key();
  auto ba = ma->named_buffers(true), bb = mb->named_buffers(true);
  for (const auto& p : ba) EXPECT_TRUE(torch::equal(p.value(), bb[p.key()])) << p.key();
}

}  // namespace

TEST(Trainer, LossFallsAndRunDirectoryIsComplete) {
  const std::string out = (fs::temp_directory_path() / "sq_trainer_loss").string();
  fs::remove_all(out);
  auto c = tiny_config(out);
  c.epochs = 6;
  c.augment = false;
  c.milestones = {0.8};
  auto res = sq::train(c);
  ASSERT_EQ(res.history.size(), 6u);
  EXPECT_LT(res.history.back().train_loss, 0.8 * res.history.front().train_loss);
  for (const char* f : {"config.json", "split.json", "metrics.csv", "last.pt", "best.pt"})
    EXPECT_TRUE(fs::exists(fs::path(out) / f)) << f;
  const std::string csv = sq::read_text_file(out + "/metrics.csv");
  EXPECT_THAT(csv, ::testing::StartsWith("epoch,lr,train_loss,val_esa,val_e_q_deg,val_e_t_m,seconds\n"));
  EXPECT_EQ(std::count(csv.begin(), csv.end(), '\n'), 7);
  auto split = sq::read_json_file(out + "/split.json");
  EXPECT_EQ(split["train"].size() + split["val"].size(), 40u);
  EXPECT_EQ(sq::read_checkpoint_meta(out + "/last.pt").epoch, 6);
}

TEST(Trainer, ResumeAfterInterruptionMatchesUninterruptedRun) {
  const std::string a = (fs::temp_directory_path() / "sq_trainer_full").string();
  const std::string b = (fs::temp_directory_path() / "sq_trainer_resumed").string();
  fs::remove_all(a);
  fs::remove_all(b);
  auto ca = tiny_config(a);
  ca.epochs = 3;
  sq::train(ca);  // augmentation and dropout on: the RNG state must be restored too

  auto cb = tiny_config(b);
  cb.epochs = 3;
  cb.stop_after = 1;  // the "interruption"
  sq::train(cb);
  EXPECT_EQ(sq::read_checkpoint_meta(b + "/last.pt").epoch, 1);
  sq::TrainConfig resume;
  resume.out = b;
  resume.resume = true;
  resume.threads = 1;
  auto res = sq::train(resume);
  EXPECT_EQ(res.history.size(), 3u);
  expect_same_weights(a + "/last.pt", b + "/last.pt");
  EXPECT_EQ(sq::read_text_file(a + "/split.json"), sq::read_text_file(b + "/split.json"));
}

TEST(Trainer, MultiStepScheduleFromFractions) {
  sq::TrainConfig c;
  c.epochs = 20;
  c.milestones = {0.35, 0.75};
  EXPECT_EQ(sq::milestone_epochs(c), (std::vector<int>{7, 15}));
  EXPECT_DOUBLE_EQ(sq::learning_rate_at(c, 6), 0.01);
  EXPECT_NEAR(sq::learning_rate_at(c, 7), 0.001, 1e-12);
  EXPECT_NEAR(sq::learning_rate_at(c, 15), 0.0001, 1e-12);
  c.milestones = {7, 15};  // epoch numbers work too
  EXPECT_EQ(sq::milestone_epochs(c), (std::vector<int>{7, 15}));
}

// A given split.json (compare-maps' DIR/split.json) is the run's: it trains and
// validates on exactly those images.
TEST(Trainer, AGivenSplitFileIsTheRunsSplit) {
  const std::string dir = (fs::temp_directory_path() / ("sq_train_split_" + std::to_string(::getpid()))).string();
  auto c = tiny_config(dir + "/run");
  const sq::Dataset ds = sq::open_dataset(c.data);
  nlohmann::json split = {{"method", "given"}, {"seed", 7}, {"train", nlohmann::json::array()}, {"val", nlohmann::json::array()}};
  for (size_t i = 0; i < 16; ++i) split["train"].push_back(ds.train[i].filename);
  for (size_t i = 16; i < 20; ++i) split["val"].push_back(ds.train[i].filename);
  fs::create_directories(dir);
  sq::write_json_atomic(dir + "/split.json", split);
  c.split_file = dir + "/split.json";
  c.epochs = 1;
  c.augment = false;
  sq::train(c);
  const auto used = sq::read_json_file(dir + "/run/split.json");
  EXPECT_EQ(used["train"], split["train"]);
  EXPECT_EQ(used["val"], split["val"]);
  EXPECT_EQ(sq::read_json_file(dir + "/run/config.json")["split_file"], c.split_file);
  EXPECT_EQ(sq::samples_for_split(ds, dir + "/run/best.pt", "val").size(), 4u);
  fs::remove_all(dir);
}

TEST(Trainer, ResumeWithoutRunIsAnError) {
  sq::TrainConfig c;
  c.out = (fs::temp_directory_path() / "sq_trainer_nothing").string();
  c.resume = true;
  try {
    sq::train(c);
    FAIL();
  } catch (const sq::Error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("last.pt"));
  }
}

TEST(ConstantPredictor, MeanPositionAndMedoidAttitude) {
  std::vector<sq::Sample> s(3);
  s[0].pose.t = {0, 0, 10};
  s[1].pose.t = {2, 0, 12};
  s[2].pose.t = {1, 3, 8};
  s[0].pose.q = sq::quat_from_euler_zyx(0, 0, 0);
  s[1].pose.q = sq::quat_from_euler_zyx(0.2, 0, 0);
  s[2].pose.q = sq::quat_from_euler_zyx(0.5, 0, 0);
  for (auto& x : s) x.has_label = true;
  auto p = sq::fit_constant_predictor(s);
  EXPECT_NEAR((p.pose.t - Eigen::Vector3d(1, 1, 10)).norm(), 0, 1e-12);
  EXPECT_NEAR(sq::quat_angle(p.pose.q, s[1].pose.q), 0, 1e-12);  // 0.2 is the middle attitude
  auto m = sq::evaluate_constant(p, s);
  // e_q: (0.2 + 0 + 0.3) / 3 rad; e_t_norm: |(1,1,0)|/10, |(1,-1,2)|/12 = ..., |(0,2,-2)|/|(1,3,8)|
  const double eq = (0.2 + 0.0 + 0.3) / 3;
  const double etn = (std::sqrt(2.0) / 10 + std::sqrt(6.0) / std::sqrt(148.0) + std::sqrt(8.0) / std::sqrt(74.0)) / 3;
  EXPECT_NEAR(m.esa_score, eq + etn, 1e-9);
}

// A checkpoint records a checksum of its weights and buffers; bytes changed after
// writing are an error naming the file, never a model loaded as if valid.
TEST(Checkpoint, BytesChangedAfterWritingAreDetected) {
  const std::string dir = (fs::temp_directory_path() / ("sq_ckpt_corrupt_" + std::to_string(::getpid()))).string();
  fs::create_directories(dir);
  const sq::ModelConfig mc = sq::test::tiny_model_config();
  torch::manual_seed(7);
  sq::MobileURSONet model(mc);
  sq::CheckpointMeta meta;
  meta.model = mc;
  const std::string good = dir + "/good.pt";
  sq::save_checkpoint(good, model, meta);
  auto loaded = sq::load_checkpoint(good);
  EXPECT_EQ(loaded.meta.weights_checksum.size(), 16u);
  EXPECT_EQ(sq::state_fingerprint(loaded.model, sq::StateSet::Everything),
            sq::state_fingerprint(model, sq::StateSet::Everything));
  // Flip one byte in the middle of the orientation head's weight (most of the file).
  std::string bytes = sq::read_text_file(good);
  int rejected = 0;
  for (double at : {0.3, 0.5, 0.7, 0.9}) {
    std::string bad = bytes;
    bad[static_cast<size_t>(at * bad.size())] ^= 0x10;
    const std::string path = dir + "/bad.pt";
    sq::write_file_atomic(path, bad);
    const std::string msg = sq::test::error_of([&] { sq::load_checkpoint(path); });
    EXPECT_THAT(msg, ::testing::HasSubstr(path)) << at;
    rejected += msg.find("do not match the checksum recorded") != std::string::npos ||
                msg.find("not a readable spacequant checkpoint") != std::string::npos;
  }
  EXPECT_EQ(rejected, 4);
}
