#include "data/pose.h"

#include <algorithm>
#include <cmath>

namespace sq {

Eigen::Quaterniond quat_from_wxyz(const std::array<double, 4>& q) {
  return Eigen::Quaterniond(q[0], q[1], q[2], q[3]);  // Eigen's constructor is (w, x, y, z)
}

std::array<double, 4> quat_to_wxyz(const Eigen::Quaterniond& q) { return {q.w(), q.x(), q.y(), q.z()}; }

Eigen::Quaterniond quat_from_euler_zyx(double yaw, double pitch, double roll) {
  using AA = Eigen::AngleAxisd;
  return Eigen::Quaterniond(AA(yaw, Eigen::Vector3d::UnitZ()) * AA(pitch, Eigen::Vector3d::UnitY()) *
                            AA(roll, Eigen::Vector3d::UnitX()));
}

double quat_angle(const Eigen::Quaterniond& a, const Eigen::Quaterniond& b) {
  const double d = std::abs(a.normalized().dot(b.normalized()));
  return 2.0 * std::acos(std::min(1.0, d));
}

Eigen::Quaterniond roll_about_optical_axis(double angle) {
  return Eigen::Quaterniond(Eigen::AngleAxisd(angle, Eigen::Vector3d::UnitZ()));
}

}  // namespace sq
