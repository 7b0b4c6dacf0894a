#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <functional>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "support/test_support.h"
#include "data/preprocess.h"
#include "data_test_util.h"
#include "util/error.h"

using ::testing::HasSubstr;
using sqtest::TempDir;

namespace {

// A smooth image (gradients + a disc) so JPEG and area averaging behave like on photos.
cv::Mat smooth_image(int w, int h) {
  cv::Mat m(h, w, CV_8UC1);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) m.at<uchar>(y, x) = static_cast<uchar>((x * 200) / w + (y * 50) / h);
  cv::circle(m, {w / 3, h / 2}, h / 5, cv::Scalar(250), -1, cv::LINE_AA);
  return m;
}

}  // namespace

TEST(Preprocess, ParseImageSize) {
  auto s = sq::parse_image_size("240x320");
  EXPECT_EQ(s.h, 240);
  EXPECT_EQ(s.w, 320);
  s = sq::parse_image_size("96X128");
  EXPECT_EQ(s.h, 96);
  EXPECT_EQ(s.w, 128);
  for (const char* bad : {"240", "x240", "240x", "0x10", "10x0", "-5x10", "ax b", "240x240x3", ""}) {
    const std::string msg = sq::test::error_of([&] { sq::parse_image_size(bad); });
    EXPECT_THAT(msg, HasSubstr("'" + std::string(bad) + "'")) << bad;
    EXPECT_THAT(msg, HasSubstr("HxW")) << bad;
  }
}

TEST(Preprocess, ReducedJpegDecodeIsUsedAndMatchesFullDecode) {
  TempDir dir("pre_jpg");
  const std::string path = dir / "a.jpg";
  cv::imwrite(path, smooth_image(960, 600), {cv::IMWRITE_JPEG_QUALITY, 95});
  // 960x600 -> 240x150 is exactly the 1/4 reduced decode: the result must be that image.
  const cv::Mat img = sq::load_gray(path, {150, 240});
  ASSERT_EQ(img.type(), CV_8UC1);
  ASSERT_EQ(img.rows, 150);
  ASSERT_EQ(img.cols, 240);
  const cv::Mat reduced = cv::imread(path, cv::IMREAD_REDUCED_GRAYSCALE_4);
  ASSERT_EQ(reduced.size(), img.size());
  EXPECT_EQ(cv::norm(img, reduced, cv::NORM_INF), 0.0);
  // ...and close to decoding in full and area-averaging.
  cv::Mat full = cv::imread(path, cv::IMREAD_GRAYSCALE), area;
  cv::resize(full, area, img.size(), 0, 0, cv::INTER_AREA);
  EXPECT_LT(cv::norm(img, area, cv::NORM_L1) / img.total(), 2.0);

  // A target just under a reduction: 1/4 decode (240x150) then INTER_AREA to 200x130.
  auto expect_reduced = [&](sq::ImageSize size, int flag) {
    const cv::Mat got = sq::load_gray(path, size);
    ASSERT_EQ(got.rows, size.h);
    ASSERT_EQ(got.cols, size.w);
    cv::Mat reduced = cv::imread(path, flag), expect;
    cv::resize(reduced, expect, got.size(), 0, 0, cv::INTER_AREA);
    EXPECT_EQ(cv::norm(got, expect, cv::NORM_INF), 0.0) << size.h << "x" << size.w;
  };
  expect_reduced({130, 200}, cv::IMREAD_REDUCED_GRAYSCALE_4);
  // Just over it: 1/2 decode (480x300).
  expect_reduced({160, 260}, cv::IMREAD_REDUCED_GRAYSCALE_2);
  expect_reduced({75, 120}, cv::IMREAD_REDUCED_GRAYSCALE_8);
  expect_reduced({301, 100}, cv::IMREAD_GRAYSCALE);
}

TEST(Preprocess, FullDecodeWhenTargetIsLargeAndAspectMayChange) {
  TempDir dir("pre_png");
  const std::string path = dir / "a.png";
  const cv::Mat src = smooth_image(100, 60);
  cv::imwrite(path, src);
  // Same size: exact pixels.
  EXPECT_EQ(cv::norm(sq::load_gray(path, {60, 100}), src, cv::NORM_INF), 0.0);
  // Larger than the reduced image in one dimension: full decode + resize.
  const cv::Mat sq_img = sq::load_gray(path, {40, 40});
  ASSERT_EQ(sq_img.size(), cv::Size(40, 40));
  cv::Mat expect;
  cv::resize(src, expect, {40, 40}, 0, 0, cv::INTER_AREA);
  EXPECT_EQ(cv::norm(sq_img, expect, cv::NORM_INF), 0.0);
  const cv::Mat up = sq::load_gray(path, {120, 200});
  EXPECT_EQ(up.size(), cv::Size(200, 120));
}

TEST(Preprocess, ColorImageBecomesGray) {
  TempDir dir("pre_color");
  cv::Mat color(30, 40, CV_8UC3, cv::Scalar(10, 200, 50));
  cv::imwrite(dir / "c.png", color);
  const cv::Mat g = sq::load_gray(dir / "c.png", {30, 40});
  ASSERT_EQ(g.type(), CV_8UC1);
  EXPECT_NEAR(g.at<uchar>(5, 5), 0.114 * 10 + 0.587 * 200 + 0.299 * 50, 1.0);
}

TEST(Preprocess, UnreadableImagesNameThePath) {
  TempDir dir("pre_bad");
  EXPECT_THAT(sq::test::error_of([&] { sq::load_gray(dir / "missing.jpg", {10, 10}); }), HasSubstr(dir / "missing.jpg"));
  sq::write_file_atomic(dir / "junk.jpg", "this is not an image");
  EXPECT_THAT(sq::test::error_of([&] { sq::load_gray(dir / "junk.jpg", {10, 10}); }), HasSubstr(dir / "junk.jpg"));
}
