// Pinhole camera of a dataset (SPEED: 1920x1200, f = 17.6 mm, pitch 5.86 um).
#pragma once

#include <Eigen/Core>
#include <nlohmann/json_fwd.hpp>
#include <string>
#include <vector>

namespace sq {

struct Camera {
  int width = 1920;   // Nu
  int height = 1200;  // Nv
  double fx = 17.6e-3 / 5.86e-6;
  double fy = 17.6e-3 / 5.86e-6;
  double cx = 960.0;  // ccx
  double cy = 600.0;  // ccy
  std::vector<double> dist;  // distCoeffs (recorded, not applied: SPEED is undistorted)

  static Camera speed() { return Camera{}; }
  // The same camera for an image resized to w x h (aspect may change: fx, fy scale apart).
  Camera resized(int w, int h) const;
  Eigen::Matrix3d K() const;
  // Pixel coordinates (u right, v down) of a point in the camera frame (z forward).
  Eigen::Vector2d project(const Eigen::Vector3d& p_cam) const;
};

// SPEED+ camera.json keys: Nu, Nv, fx, fy, ccx, ccy, cameraMatrix, distCoeffs.
Camera camera_from_json(const nlohmann::json& j, const std::string& where);
Camera load_camera_json(const std::string& path);
nlohmann::json camera_to_json(const Camera& c);

}  // namespace sq
