// Pose conventions, pinned once for the whole project (tests/data/test_pose.cpp):
//  * quaternions are scalar first in every file and tensor: [q0, q1, q2, q3] = [w, x, y, z];
//  * q = q_vbs2tango rotates the spacecraft body frame into the camera frame:
//    p_cam = R(q) p_body + t, with R(q) the usual Hamilton rotation matrix
//    (identical to SPEED's utils: p_cam = quat2dcm(q)^T p_body + r);
//  * Euler angles are Z-Y-X (yaw about z, then pitch about y, then roll about x):
//    q = q_z(yaw) (x) q_y(pitch) (x) q_x(roll).
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>

namespace sq {

struct Pose {
  Eigen::Quaterniond q = Eigen::Quaterniond::Identity();  // body -> camera
  Eigen::Vector3d t = Eigen::Vector3d::Zero();            // body origin in camera frame (m)
};

Eigen::Quaterniond quat_from_wxyz(const std::array<double, 4>& q);
std::array<double, 4> quat_to_wxyz(const Eigen::Quaterniond& q);
Eigen::Quaterniond quat_from_euler_zyx(double yaw, double pitch, double roll);  // radians
// Rotation angle between two attitudes, 2 acos(min(1, |<q1,q2>|)), radians.
double quat_angle(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b);
// Rotation by `angle` (radians) about the camera's optical axis z.
Eigen::Quaterniond roll_about_optical_axis(double angle);

}  // namespace sq
