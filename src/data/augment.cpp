#include "data/augment.h"

#include <opencv2/core/eigen.hpp>
#include <opencv2/imgproc.hpp>

#include "util/error.h"
#include "util/random.h"

namespace sq {

namespace {

// Uniform in [0, 1) from the top 53 bits: unlike std::uniform_real_distribution, the
// result is fixed by the generator alone, so augmentations are the same everywhere.

void check_p(double p, const char* name) {
  SQ_CHECK(p >= 0.0 && p <= 1.0, "augmentation probability " << name << " = " << p << " is outside [0, 1]");
}

}  // namespace

void roll_image_and_pose(cv::Mat& gray, Pose& pose, const Camera& cam, double angle) {
  SQ_CHECK(gray.cols == cam.width && gray.rows == cam.height,
           "roll augmentation: image is " << gray.cols << "x" << gray.rows << " but the camera is "
                                          << cam.width << "x" << cam.height << " (use Camera::resized)");
  const Eigen::Quaterniond q_r = roll_about_optical_axis(angle);
  const Eigen::Matrix3d K = cam.K();
  // A camera-frame point p moves to R p, so its pixel x = K p / z moves to K R K^-1 x.
  const Eigen::Matrix3d H = K * q_r.toRotationMatrix() * K.inverse();
  cv::Mat h;
  cv::eigen2cv(H, h);
  cv::Mat out;
  cv::warpPerspective(gray, out, h, gray.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar(0));
  gray = out;
  pose.t = q_r * pose.t;
  pose.q = (q_r * pose.q).normalized();
}

void augment(cv::Mat& gray, Pose& pose, const Camera& cam, const AugmentOptions& opt, std::mt19937_64& rng) {
  check_p(opt.roll_p, "roll_p");
  check_p(opt.blur_p, "blur_p");
  check_p(opt.brightness_contrast_p, "brightness_contrast_p");
  check_p(opt.noise_p, "noise_p");
  SQ_CHECK(gray.type() == CV_8UC1, "augment: expected an 8-bit grayscale image");

  // Every draw happens whether or not its augmentation applies, always in this order, so
  // changing one probability does not shift the draws of the others.
  const bool do_roll = uniform01(rng) < opt.roll_p;
  const double roll_deg = uniform(rng, -opt.roll_max_deg, opt.roll_max_deg);
  const bool do_blur = uniform01(rng) < opt.blur_p;
  const double blur_sigma = uniform(rng, 0.3, 1.2);
  const bool do_bc = uniform01(rng) < opt.brightness_contrast_p;
  const double contrast = uniform(rng, 0.7, 1.3);
  const double brightness = uniform(rng, -0.1, 0.1);
  const bool do_noise = uniform01(rng) < opt.noise_p;
  const double noise_std = uniform(rng, 0.0, 0.03);
  const uint64_t noise_seed = rng();

  if (do_roll && roll_deg != 0.0) roll_image_and_pose(gray, pose, cam, roll_deg * M_PI / 180.0);
  if (do_blur) cv::GaussianBlur(gray, gray, cv::Size(0, 0), blur_sigma, blur_sigma, cv::BORDER_REFLECT_101);
  // On [0, 1] intensities x -> a x + b; in 8 bits v -> a v + 255 b, rounded and saturated.
  if (do_bc) gray.convertTo(gray, CV_8U, contrast, 255.0 * brightness);
  if (do_noise && noise_std > 0.0) {
    cv::Mat noise(gray.size(), CV_16S);
    cv::RNG cvrng(noise_seed);  // OpenCV's generator is fixed by its seed as well
    cvrng.fill(noise, cv::RNG::NORMAL, 0.0, 255.0 * noise_std);
    cv::Mat sum;
    cv::add(gray, noise, sum, cv::noArray(), CV_16S);
    sum.convertTo(gray, CV_8U);
  }
}

}  // namespace sq
