#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "data/augment.h"
#include "util/error.h"

namespace {

// A Gaussian blob (sigma 1.5 px) centred at sub-pixel position c.
cv::Mat blob_image(const sq::Camera& cam, const Eigen::Vector2d& c) {
  cv::Mat m(cam.height, cam.width, CV_8UC1, cv::Scalar(0));
  for (int y = 0; y < m.rows; ++y)
    for (int x = 0; x < m.cols; ++x) {
      const double d2 = (x - c.x()) * (x - c.x()) + (y - c.y()) * (y - c.y());
      m.at<uchar>(y, x) = cv::saturate_cast<uchar>(250.0 * std::exp(-d2 / (2 * 1.5 * 1.5)));
    }
  return m;
}

Eigen::Vector2d centroid(const cv::Mat& m) {
  const cv::Moments mo = cv::moments(m, false);
  return {mo.m10 / mo.m00, mo.m01 / mo.m00};
}

// Rolls image and pose by `deg` and returns the distance between the blob's centroid
// and the projection of the body point under the updated pose.
double roll_error(const sq::Camera& cam, double deg, double* moved = nullptr) {
  sq::Pose pose;
  pose.q = sq::quat_from_euler_zyx(0.4, -0.3, 1.1);
  pose.t = Eigen::Vector3d(0.6, -0.35, 9.0);
  const Eigen::Vector3d p_body(0.5, 0.3, -0.4);
  const Eigen::Vector2d before = cam.project(pose.q * p_body + pose.t);
  cv::Mat img = blob_image(cam, before);
  sq::roll_image_and_pose(img, pose, cam, deg * M_PI / 180.0);
  const Eigen::Vector2d expected = cam.project(pose.q * p_body + pose.t);
  if (moved) *moved = (expected - before).norm();
  return (centroid(img) - expected).norm();
}

}  // namespace

TEST(Augment, RollMovesBlobToProjectionOfUpdatedPose) {
  const sq::Camera cam = sq::Camera::speed().resized(320, 200);
  for (double deg : {20.0, -25.0, 7.5}) {
    double moved = 0;
    EXPECT_LT(roll_error(cam, deg, &moved), 1.0) << deg << " deg";
    EXPECT_GT(moved, 5.0) << "the test point must actually move";
  }
}

TEST(Augment, RollIsConsistentWithNonSquarePixels) {
  // The loader squeezes 1920x1200 into 240x240: fx != fy after resizing.
  const sq::Camera cam = sq::Camera::speed().resized(240, 240);
  EXPECT_LT(roll_error(cam, 18.0), 1.0);
  EXPECT_LT(roll_error(cam, -23.0), 1.0);
}

TEST(Augment, RollUpdatesLabelAsRotationAboutOpticalAxis) {
  const sq::Camera cam = sq::Camera::speed().resized(64, 40);
  cv::Mat img(40, 64, CV_8UC1, cv::Scalar(0));
  sq::Pose p;
  p.q = sq::quat_from_euler_zyx(1.0, 0.2, -0.5);
  p.t = Eigen::Vector3d(1.0, 0.0, 10.0);
  const sq::Pose before = p;
  sq::roll_image_and_pose(img, p, cam, M_PI / 2);
  EXPECT_LT((p.t - Eigen::Vector3d(0.0, 1.0, 10.0)).norm(), 1e-12);
  const Eigen::Matrix3d rz = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  EXPECT_LT((p.q.toRotationMatrix() - rz * before.q.toRotationMatrix()).norm(), 1e-12);
  EXPECT_NEAR(p.q.norm(), 1.0, 1e-12);

  cv::Mat wrong(10, 10, CV_8UC1);
  EXPECT_THROW(sq::roll_image_and_pose(wrong, p, cam, 0.1), sq::Error);
}

TEST(Augment, NoneLeavesImageAndPoseAndDrawsFixedCount) {
  const sq::Camera cam = sq::Camera::speed().resized(64, 40);
  cv::Mat img(40, 64, CV_8UC1);
  cv::randu(img, 0, 256);
  const cv::Mat orig = img.clone();
  sq::Pose p;
  p.t = Eigen::Vector3d(0.1, 0.2, 5.0);
  std::mt19937_64 r1(42), r2(42);
  sq::augment(img, p, cam, sq::AugmentOptions::none(), r1);
  EXPECT_EQ(cv::norm(img, orig, cv::NORM_INF), 0.0);
  EXPECT_EQ(p.t, Eigen::Vector3d(0.1, 0.2, 5.0));

  sq::AugmentOptions all;
  all.roll_p = all.blur_p = all.brightness_contrast_p = all.noise_p = 1.0;
  cv::Mat img2 = orig.clone();
  sq::Pose p2 = p;
  sq::augment(img2, p2, cam, all, r2);
  EXPECT_GT(cv::norm(img2, orig, cv::NORM_L1), 0.0);
  EXPECT_EQ(img2.type(), CV_8UC1);
  EXPECT_GT(sq::quat_angle(p2.q, p.q), 0.0);
  EXPECT_EQ(r1(), r2()) << "the number of draws must not depend on which augmentations apply";
}

TEST(Augment, SameRngSeedSameResult) {
  const sq::Camera cam = sq::Camera::speed().resized(64, 40);
  cv::Mat base(40, 64, CV_8UC1);
  cv::randu(base, 0, 256);
  sq::AugmentOptions opt;
  opt.roll_p = opt.blur_p = opt.brightness_contrast_p = opt.noise_p = 1.0;
  auto run = [&](uint64_t seed) {
    cv::Mat img = base.clone();
    sq::Pose p;
    p.t = Eigen::Vector3d(0, 0, 5);
    std::mt19937_64 rng(seed);
    sq::augment(img, p, cam, opt, rng);
    return std::make_pair(img, p);
  };
  const auto a = run(3), b = run(3), c = run(4);
  EXPECT_EQ(cv::norm(a.first, b.first, cv::NORM_INF), 0.0);
  EXPECT_EQ(a.second.q.coeffs(), b.second.q.coeffs());
  EXPECT_GT(cv::norm(a.first, c.first, cv::NORM_L1), 0.0);
}

TEST(Augment, EachAugmentationAloneChangesOnlyPixels) {
  const sq::Camera cam = sq::Camera::speed().resized(64, 40);
  cv::Mat base(40, 64, CV_8UC1);
  cv::randu(base, 20, 230);
  for (int which = 0; which < 3; ++which) {
    sq::AugmentOptions opt = sq::AugmentOptions::none();
    (which == 0 ? opt.blur_p : which == 1 ? opt.brightness_contrast_p : opt.noise_p) = 1.0;
    int changed = 0;
    for (uint64_t seed = 0; seed < 4; ++seed) {
      cv::Mat img = base.clone();
      sq::Pose p;
      std::mt19937_64 rng(seed);
      sq::augment(img, p, cam, opt, rng);
      EXPECT_EQ(p.q.coeffs(), Eigen::Quaterniond::Identity().coeffs());
      changed += cv::norm(img, base, cv::NORM_L1) > 0;
    }
    EXPECT_GE(changed, 3) << "augmentation " << which;
  }
}

TEST(Augment, BadProbabilityNamesOption) {
  const sq::Camera cam = sq::Camera::speed().resized(8, 8);
  cv::Mat img(8, 8, CV_8UC1, cv::Scalar(0));
  sq::Pose p;
  std::mt19937_64 rng(0);
  sq::AugmentOptions opt;
  opt.blur_p = 1.5;
  try {
    sq::augment(img, p, cam, opt, rng);
    FAIL() << "no error";
  } catch (const sq::Error& e) {
    EXPECT_THAT(e.what(), ::testing::HasSubstr("blur_p"));
  }
}
