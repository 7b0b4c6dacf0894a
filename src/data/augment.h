// Training augmentations. Validation and test images are never augmented.
// Everything that moves pixels updates the label exactly (camera roll).
#pragma once

#include <opencv2/core.hpp>
#include <random>

#include "data/camera.h"
#include "data/pose.h"

namespace sq {

struct AugmentOptions {
  double roll_p = 0.5;         // camera roll about the optical axis
  double roll_max_deg = 25.0;  // uniform in [-max, +max]
  double blur_p = 0.2;         // Gaussian blur, sigma uniform in [0.3, 1.2] px
  double brightness_contrast_p = 0.5;  // x -> a x + b, a in [0.7, 1.3], b in [-0.1, 0.1]
  double noise_p = 0.3;        // Gaussian sensor noise, std uniform in [0, 0.03]
  static AugmentOptions none() { return {0, 0, 0, 0, 0}; }
};

// Rotates the camera by `angle` (radians) about its optical axis: pixels are warped by
// K R K^-1 (K of the image at its current size), and the label becomes
// t' = R t, q' = q_R (x) q.
void roll_image_and_pose(cv::Mat& gray, Pose& pose, const Camera& camera_at_image_size, double angle);

// Applies each augmentation with its probability. `gray` is the 8-bit image already at
// network size; `camera_at_image_size` is Camera::resized to that size.
void augment(cv::Mat& gray, Pose& pose, const Camera& camera_at_image_size, const AugmentOptions& opt,
             std::mt19937_64& rng);

}  // namespace sq
