#include "data/camera.h"

#include <cmath>

#include <nlohmann/json.hpp>

#include "util/error.h"
#include "util/fs.h"

namespace sq {

Camera Camera::resized(int w, int h) const {
  Camera c = *this;
  const double sx = static_cast<double>(w) / width, sy = static_cast<double>(h) / height;
  c.width = w;
  c.height = h;
  c.fx = fx * sx;
  c.fy = fy * sy;
  // Pixel centres: continuous coordinate u maps to (u + 0.5) * s - 0.5.
  c.cx = (cx + 0.5) * sx - 0.5;
  c.cy = (cy + 0.5) * sy - 0.5;
  return c;
}

Eigen::Matrix3d Camera::K() const {
  Eigen::Matrix3d k;
  k << fx, 0, cx, 0, fy, cy, 0, 0, 1;
  return k;
}

Eigen::Vector2d Camera::project(const Eigen::Vector3d& p) const {
  return {fx * p.x() / p.z() + cx, fy * p.y() / p.z() + cy};
}

Camera camera_from_json(const nlohmann::json& j, const std::string& where) {
  SQ_CHECK(j.is_object(), where << ": camera must be a JSON object");
  Camera c;
  auto num = [&](const char* key, double& out) {
    SQ_CHECK(j.contains(key), where << ": camera key '" << key
                                    << "' is missing (need Nu, Nv, fx, fy, ccx, ccy)");
    SQ_CHECK(j[key].is_number(), where << ": camera key '" << key << "' must be a number");
    out = j[key].get<double>();
    SQ_CHECK(std::isfinite(out), where << ": camera key '" << key << "' is not finite");
  };
  double nu, nv;
  num("Nu", nu);
  num("Nv", nv);
  num("fx", c.fx);
  num("fy", c.fy);
  num("ccx", c.cx);
  num("ccy", c.cy);
  SQ_CHECK(nu >= 1 && nv >= 1 && nu <= 65535 && nv <= 65535 && nu == std::floor(nu) && nv == std::floor(nv),
           where << ": camera Nu, Nv must be whole pixel counts in 1..65535, got " << nu << " x " << nv);
  c.width = static_cast<int>(nu);
  c.height = static_cast<int>(nv);
  SQ_CHECK(c.fx > 0 && c.fy > 0, where << ": camera fx, fy must be positive");
  if (j.contains("distCoeffs")) {
    const auto& d = j["distCoeffs"];
    SQ_CHECK(d.is_array() && d.size() <= 14, where << ": camera key 'distCoeffs' must be an array of at most 14 numbers");
    for (const auto& v : d) {
      SQ_CHECK(v.is_number() && std::isfinite(v.get<double>()),
               where << ": camera key 'distCoeffs' holds " << v.dump() << ", not a finite number");
      c.dist.push_back(v.get<double>());
    }
  }
  return c;
}

Camera load_camera_json(const std::string& path) { return camera_from_json(read_json_file(path), path); }

nlohmann::json camera_to_json(const Camera& c) {
  return {{"Nu", c.width},
          {"Nv", c.height},
          {"fx", c.fx},
          {"fy", c.fy},
          {"ccx", c.cx},
          {"ccy", c.cy},
          {"cameraMatrix", {{c.fx, 0.0, c.cx}, {0.0, c.fy, c.cy}, {0.0, 0.0, 1.0}}},
          {"distCoeffs", c.dist.empty() ? std::vector<double>(5, 0.0) : c.dist}};
}

}  // namespace sq
