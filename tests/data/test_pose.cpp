// Pins the pose conventions of src/data/pose.h against the formulas SPEED's own
// utilities use, written out here independently of Eigen.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>

#include "data/camera.h"
#include "data/pose.h"

namespace {

// SPEED utils.py quat2dcm (scalar first), transcribed literally.
Eigen::Matrix3d speed_quat2dcm(double q0, double q1, double q2, double q3) {
  const double n = std::sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3);
  q0 /= n, q1 /= n, q2 /= n, q3 /= n;
  Eigen::Matrix3d dcm;
  dcm(0, 0) = 2 * q0 * q0 - 1 + 2 * q1 * q1;
  dcm(1, 1) = 2 * q0 * q0 - 1 + 2 * q2 * q2;
  dcm(2, 2) = 2 * q0 * q0 - 1 + 2 * q3 * q3;
  dcm(0, 1) = 2 * q1 * q2 + 2 * q0 * q3;
  dcm(0, 2) = 2 * q1 * q3 - 2 * q0 * q2;
  dcm(1, 0) = 2 * q1 * q2 - 2 * q0 * q3;
  dcm(1, 2) = 2 * q2 * q3 + 2 * q0 * q1;
  dcm(2, 0) = 2 * q1 * q3 + 2 * q0 * q2;
  dcm(2, 1) = 2 * q2 * q3 - 2 * q0 * q1;
  return dcm;
}

}  // namespace

TEST(Pose, RotationIsTransposeOfSpeedQuat2dcm) {
  const double qs[][4] = {{1, 0, 0, 0},        {0.5, 0.5, 0.5, 0.5},      {0.9, -0.1, 0.3, 0.2},
                          {0.1, 0.7, -0.6, 0.3}, {-0.4, 0.2, 0.8, -0.35}, {0.0, 0.0, 0.0, 1.0}};
  for (const auto& a : qs) {
    const Eigen::Quaterniond q = sq::quat_from_wxyz({a[0], a[1], a[2], a[3]}).normalized();
    const Eigen::Matrix3d expected = speed_quat2dcm(a[0], a[1], a[2], a[3]).transpose();
    EXPECT_LT((q.toRotationMatrix() - expected).norm(), 1e-12) << a[0] << " " << a[1] << " " << a[2] << " " << a[3];
  }
}

TEST(Pose, SpeedProjectionMatchesBodyToCameraConvention) {
  // SPEED: points_cam = [quat2dcm(q)^T | r] [p_body; 1]; ours: p_cam = R(q) p_body + t.
  const Eigen::Quaterniond q = sq::quat_from_wxyz({0.3, -0.5, 0.6, 0.2}).normalized();
  const Eigen::Vector3d t(0.2, -0.1, 8.0), p_body(0.5, -0.25, 0.3);
  const Eigen::Vector3d speed = speed_quat2dcm(q.w(), q.x(), q.y(), q.z()).transpose() * p_body + t;
  const Eigen::Vector3d ours = q * p_body + t;
  EXPECT_LT((speed - ours).norm(), 1e-12);
}

TEST(Pose, WxyzOrderIsScalarFirst) {
  const auto q = sq::quat_from_wxyz({0.1, 0.2, 0.3, 0.4});
  EXPECT_DOUBLE_EQ(q.w(), 0.1);
  EXPECT_DOUBLE_EQ(q.x(), 0.2);
  EXPECT_DOUBLE_EQ(q.z(), 0.4);
  const auto a = sq::quat_to_wxyz(q);
  EXPECT_DOUBLE_EQ(a[0], 0.1);
  EXPECT_DOUBLE_EQ(a[3], 0.4);
}

TEST(Pose, EulerZyxKnownAngles) {
  const double d = M_PI / 180.0;
  // Pure yaw of 90 degrees: q = (cos 45, 0, 0, sin 45).
  auto q = sq::quat_from_euler_zyx(90 * d, 0, 0);
  EXPECT_NEAR(q.w(), std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(q.z(), std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(q.x(), 0, 1e-12);
  // Pure pitch 90: (cos 45, 0, sin 45, 0); pure roll -60: (cos 30, -sin 30, 0, 0).
  q = sq::quat_from_euler_zyx(0, 90 * d, 0);
  EXPECT_NEAR(q.y(), std::sqrt(0.5), 1e-12);
  q = sq::quat_from_euler_zyx(0, 0, -60 * d);
  EXPECT_NEAR(q.w(), std::cos(30 * d), 1e-12);
  EXPECT_NEAR(q.x(), -0.5, 1e-12);
  // General case, q = q_z(yaw) q_y(pitch) q_x(roll) expanded by hand.
  const double yaw = 30 * d, pitch = -20 * d, roll = 110 * d;
  const double cy = std::cos(yaw / 2), sy = std::sin(yaw / 2), cp = std::cos(pitch / 2), sp = std::sin(pitch / 2),
               cr = std::cos(roll / 2), sr = std::sin(roll / 2);
  q = sq::quat_from_euler_zyx(yaw, pitch, roll);
  EXPECT_NEAR(q.w(), cy * cp * cr + sy * sp * sr, 1e-12);
  EXPECT_NEAR(q.x(), cy * cp * sr - sy * sp * cr, 1e-12);
  EXPECT_NEAR(q.y(), cy * sp * cr + sy * cp * sr, 1e-12);
  EXPECT_NEAR(q.z(), sy * cp * cr - cy * sp * sr, 1e-12);
}

TEST(Pose, QuatAngleIgnoresSignAndMeasuresRotation) {
  const auto a = sq::quat_from_euler_zyx(0.2, 0.1, -0.3);
  Eigen::Quaterniond neg(-a.w(), -a.x(), -a.y(), -a.z());
  EXPECT_NEAR(sq::quat_angle(a, neg), 0.0, 1e-7);
  const auto b = sq::roll_about_optical_axis(0.7) * a;
  EXPECT_NEAR(sq::quat_angle(a, b), 0.7, 1e-9);
}

TEST(Pose, RollAboutOpticalAxisTurnsXTowardsY) {
  const auto r = sq::roll_about_optical_axis(M_PI / 2);
  const Eigen::Vector3d x = r * Eigen::Vector3d::UnitX();
  EXPECT_LT((x - Eigen::Vector3d::UnitY()).norm(), 1e-12);
  EXPECT_LT((r * Eigen::Vector3d::UnitZ() - Eigen::Vector3d::UnitZ()).norm(), 1e-12);
}

TEST(Camera, SpeedIntrinsicsAndResize) {
  const sq::Camera c = sq::Camera::speed();
  EXPECT_NEAR(c.fx, 3003.41, 0.01);
  const auto uv = c.project({0, 0, 10});
  EXPECT_DOUBLE_EQ(uv.x(), 960.0);
  EXPECT_DOUBLE_EQ(uv.y(), 600.0);
  // Pixel-centre convention: u -> (u + 0.5) s - 0.5, so 960 -> 479.75 at half size.
  const sq::Camera h = c.resized(960, 600);
  EXPECT_DOUBLE_EQ(h.cx, 479.75);
  EXPECT_DOUBLE_EQ(h.fx, c.fx / 2);
}
