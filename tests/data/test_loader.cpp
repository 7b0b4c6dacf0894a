#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <set>

#include "data/loader.h"
#include "data_test_util.h"
#include "util/error.h"

using ::testing::HasSubstr;
using sqtest::TempDir;

namespace {

// 11 labeled 64x40 PNG images: 3 batches of 4 (the last one partial), with the SPEED
// camera scaled to that size (the loader requires every image at the camera's size).
class LoaderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::make_unique<TempDir>("loader");
    sqtest::write_speed_dataset(dir_->path(), 11, 0, 64, 40);
    sqtest::write_json(dir_->path() + "/camera.json", sq::camera_to_json(sq::Camera::speed().resized(64, 40)));
    ds_ = sq::open_dataset(dir_->path());
  }
  sq::LoaderOptions options(bool train) const {
    sq::LoaderOptions o;
    o.batch_size = 4;
    o.image_size = {24, 32};
    o.shuffle = train;
    o.augment = train;
    o.augment_options.roll_p = 0.7;
    o.augment_options.noise_p = 0.5;
    o.seed = 17;
    return o;
  }
  std::vector<sq::Batch> epoch(sq::DataLoader& l, int e) const {
    l.start_epoch(e);
    std::vector<sq::Batch> out;
    sq::Batch b;
    while (l.next(b)) out.push_back(b);
    return out;
  }
  std::unique_ptr<TempDir> dir_;
  sq::Dataset ds_;
};

std::vector<std::string> names(const std::vector<sq::Batch>& bs) {
  std::vector<std::string> n;
  for (const auto& b : bs) n.insert(n.end(), b.filenames.begin(), b.filenames.end());
  return n;
}

void expect_equal(const std::vector<sq::Batch>& a, const std::vector<sq::Batch>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a[i].filenames, b[i].filenames) << "batch " << i;
    EXPECT_TRUE(torch::equal(a[i].images, b[i].images)) << "batch " << i;
    EXPECT_TRUE(torch::equal(a[i].q, b[i].q)) << "batch " << i;
    EXPECT_TRUE(torch::equal(a[i].t, b[i].t)) << "batch " << i;
  }
}

}  // namespace

TEST_F(LoaderTest, SameSeedGivesIdenticalBatchesWhateverTheWorkers) {
  auto o = options(true);
  sq::DataLoader a(ds_.train, ds_.camera, o);
  o.workers = 3;
  o.prefetch = 2;
  sq::DataLoader b(ds_.train, ds_.camera, o);
  o.workers = 0;
  sq::DataLoader c(ds_.train, ds_.camera, o);
  const auto ea = epoch(a, 3);
  ASSERT_EQ(ea.size(), 3u);
  EXPECT_EQ(ea[0].images.sizes(), (std::vector<int64_t>{4, 3, 24, 32}));
  EXPECT_EQ(ea[2].images.size(0), 3);
  expect_equal(ea, epoch(b, 3));
  expect_equal(ea, epoch(c, 3));
  expect_equal(ea, epoch(a, 3));  // restarting an epoch replays it
}

TEST_F(LoaderTest, EpochsShuffleDifferentlyAndCoverEverySample) {
  sq::DataLoader l(ds_.train, ds_.camera, options(true));
  const auto n0 = names(epoch(l, 0)), n1 = names(epoch(l, 1));
  EXPECT_NE(n0, n1);
  EXPECT_EQ(std::set<std::string>(n0.begin(), n0.end()).size(), 11u);
  EXPECT_EQ(std::set<std::string>(n1.begin(), n1.end()).size(), 11u);
  auto o = options(true);
  o.seed = 18;
  sq::DataLoader other(ds_.train, ds_.camera, o);
  EXPECT_NE(names(epoch(other, 0)), n0);
}

TEST_F(LoaderTest, AugmentationChangesTrainingBatches) {
  auto o = options(true);
  o.shuffle = false;
  sq::DataLoader aug(ds_.train, ds_.camera, o);
  o.augment = false;
  sq::DataLoader plain(ds_.train, ds_.camera, o);
  const auto a = epoch(aug, 0), p = epoch(plain, 0);
  EXPECT_FALSE(torch::equal(a[0].images, p[0].images));
  EXPECT_FALSE(torch::equal(a[0].q, p[0].q));  // roll p = 0.7 over 4 samples
  EXPECT_TRUE(torch::allclose(a[0].t.norm(2, 1), p[0].t.norm(2, 1)));  // a roll keeps |t|
}

TEST_F(LoaderTest, ValidationBatchesArePlainPreprocessedImages) {
  sq::DataLoader l(ds_.train, ds_.camera, options(false));
  EXPECT_EQ(l.batches_per_epoch(), 3);
  EXPECT_EQ(l.size(), 11u);
  const auto bs = epoch(l, 5);
  ASSERT_EQ(bs.size(), 3u);
  int k = 0;
  for (const auto& b : bs) {
    ASSERT_EQ(b.images.dtype(), torch::kFloat32);
    for (int64_t i = 0; i < b.images.size(0); ++i, ++k) {
      const sq::Sample& s = ds_.train[k];
      EXPECT_EQ(b.filenames[i], s.filename);
      const cv::Mat g = sq::load_gray(s.image_path, {24, 32});
      const torch::Tensor expect =
          torch::from_blob(g.data, {24, 32}, torch::kUInt8).to(torch::kFloat32).div(255.0f);
      for (int c = 0; c < 3; ++c) EXPECT_TRUE(torch::equal(b.images[i][c], expect)) << s.filename << " channel " << c;
      EXPECT_NEAR(b.q[i][0].item<float>(), s.pose.q.w(), 1e-7);
      EXPECT_NEAR(b.q[i][3].item<float>(), s.pose.q.z(), 1e-7);
      EXPECT_NEAR(b.t[i][2].item<float>(), s.pose.t.z(), 1e-6);
    }
    // Values are k/255 in [0, 1].
    const torch::Tensor k255 = b.images * 255.0f;
    EXPECT_TRUE(torch::allclose(k255, k255.round(), 0, 1e-4));
    EXPECT_GE(b.images.min().item<float>(), 0.0f);
    EXPECT_LE(b.images.max().item<float>(), 1.0f);
  }
  EXPECT_EQ(k, 11);
}

TEST_F(LoaderTest, DropLastAndUnlabeledSamples) {
  auto o = options(false);
  o.drop_last = true;
  std::vector<sq::Sample> s = ds_.train;
  s[1].has_label = false;
  sq::DataLoader l(s, ds_.camera, o);
  EXPECT_EQ(l.batches_per_epoch(), 2);
  const auto bs = epoch(l, 0);
  ASSERT_EQ(bs.size(), 2u);
  EXPECT_EQ(bs[0].q[1].abs().sum().item<float>(), 0.0f);
  EXPECT_EQ(bs[0].t[1].abs().sum().item<float>(), 0.0f);
  EXPECT_GT(bs[0].q[0].abs().sum().item<float>(), 0.0f);
}

TEST_F(LoaderTest, MissingImageIsAnErrorNamingThePath) {
  const std::string gone = ds_.train[6].image_path;  // batch 1 of the unshuffled epoch
  sqtest::fs::remove(gone);
  for (int workers : {2, 0}) {
    auto o = options(false);
    o.workers = workers;
    sq::DataLoader l(ds_.train, ds_.camera, o);
    l.start_epoch(0);
    sq::Batch b;
    EXPECT_TRUE(l.next(b));
    try {
      l.next(b);
      FAIL() << "no error";
    } catch (const sq::Error& e) {
      EXPECT_THAT(e.what(), HasSubstr(gone));
    }
  }
}

TEST_F(LoaderTest, DestroyMidEpochAndEmptyAndBadOptions) {
  {
    auto o = options(true);
    o.prefetch = 1;
    sq::DataLoader l(ds_.train, ds_.camera, o);
    sq::Batch b;
    EXPECT_TRUE(l.next(b));  // implicit epoch 0
  }  // the destructor stops workers that are waiting or decoding
  {
    sq::DataLoader l({}, ds_.camera, options(true));
    sq::Batch b;
    EXPECT_EQ(l.batches_per_epoch(), 0);
    EXPECT_FALSE(l.next(b));
  }
  auto o = options(true);
  o.batch_size = 0;
  try {
    sq::DataLoader l(ds_.train, ds_.camera, o);
    FAIL() << "no error";
  } catch (const sq::Error& e) {
    EXPECT_THAT(e.what(), HasSubstr("batch_size"));
  }
}
