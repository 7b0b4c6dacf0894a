// The Tango-like spacecraft of `spacecraft_mesh()` (data/synth.h), body frame, metres:
//   body          0.8 x 0.8 x 0.3 box centred on the origin (every face its own albedo);
//   boom + panel  on +x only: boom x in [0.4, 0.6], panel x in [0.6, 1.4], y in
//                 [-0.35, 0.35], 3 cm thick; the -z side carries the solar-cell grid;
//   antennas      three thin masts from the -z face, 0.55, 0.38 and 0.22 m long, at
//                 three different corners, tilted outwards;
//   star tracker  a bright block on the +y face near -x.
// No rotation maps the model onto itself, so every attitude gives a distinct image.
#include <Eigen/Geometry>
#include <algorithm>

#include "data/render.h"

namespace sq {
namespace {

using Eigen::Matrix3d;
using Eigen::Vector3d;

// Adds a box (centre c, half extents h along its own axes, rotated by r) whose faces
// in the order +x, -x, +y, -y, +z, -z get albedo[k]; face `cells` (or -1) is textured.
void add_box(SpacecraftMesh& m, const Vector3d& c, const Vector3d& h, const Matrix3d& r,
             const std::array<float, 6>& albedo, int cells = -1) {
  const int base = static_cast<int>(m.vertices.size());
  // Corner k has sign bits (x: bit 0, y: bit 1, z: bit 2).
  for (int k = 0; k < 8; ++k) {
    Vector3d s((k & 1) ? 1 : -1, (k & 2) ? 1 : -1, (k & 4) ? 1 : -1);
    m.vertices.push_back(c + r * s.cwiseProduct(h));
  }
  for (int f = 0; f < 6; ++f) {
    const int axis = f / 2, bit = 1 << axis;
    const bool positive = (f % 2) == 0;
    // The four corners on this face, in cyclic order around it.
    const int a1 = 1 << ((axis + 1) % 3), a2 = 1 << ((axis + 2) % 3);
    const int on = positive ? bit : 0;
    const int q[4] = {on, on | a1, on | a1 | a2, on | a2};
    Vector3d n = Vector3d::Zero();
    n[axis] = positive ? 1.0 : -1.0;
    const int face = static_cast<int>(m.faces.size());
    m.faces.push_back({r * n, albedo[f], f == cells});
    m.triangles.push_back({base + q[0], base + q[1], base + q[2]});
    m.triangles.push_back({base + q[0], base + q[2], base + q[3]});
    m.triangle_face.push_back(face);
    m.triangle_face.push_back(face);
  }
}

// A mast of square section (half width w) from `root` along `dir`, `length` long.
void add_mast(SpacecraftMesh& m, const Vector3d& root, const Vector3d& dir, double length,
              double w, float albedo) {
  const Vector3d d = dir.normalized();
  const Matrix3d r = Eigen::Quaterniond::FromTwoVectors(Vector3d::UnitZ(), d).toRotationMatrix();
  add_box(m, root + d * (length / 2), Vector3d(w, w, length / 2), r,
          {albedo, albedo * 0.85f, albedo * 0.95f, albedo * 0.8f, albedo, albedo * 0.9f});
}

SpacecraftMesh build_mesh() {
  SpacecraftMesh m;
  const Matrix3d I = Matrix3d::Identity();
  //                                                     +x    -x    +y    -y    +z    -z
  add_box(m, {0, 0, 0}, {0.4, 0.4, 0.15}, I,          {0.72f, 0.50f, 0.62f, 0.42f, 0.80f, 0.68f});
  add_box(m, {0.5, 0, 0}, {0.1, 0.025, 0.025}, I,     {0.55f, 0.55f, 0.50f, 0.45f, 0.60f, 0.52f});
  add_box(m, {1.0, 0, 0}, {0.4, 0.35, 0.015}, I,      {0.50f, 0.50f, 0.45f, 0.40f, 0.70f, 0.30f},
          /*cells=*/5);
  add_mast(m, {-0.32, 0.32, -0.14}, {-0.35, 0.35, -1.0}, 0.55, 0.016, 0.85f);
  add_mast(m, {-0.32, -0.32, -0.14}, {-0.35, -0.35, -1.0}, 0.38, 0.016, 0.75f);
  add_mast(m, {0.30, -0.30, -0.14}, {0.20, -0.50, -1.0}, 0.22, 0.016, 0.90f);
  add_box(m, {-0.2, 0.44, 0.04}, {0.08, 0.05, 0.06}, I, {0.95f, 0.90f, 0.97f, 0.90f, 0.92f, 0.88f});
  for (const auto& v : m.vertices) m.radius = std::max(m.radius, v.norm());
  return m;
}

}  // namespace

const SpacecraftMesh& spacecraft_mesh() {
  static const SpacecraftMesh mesh = build_mesh();
  return mesh;
}

std::vector<Eigen::Vector3d> spacecraft_points() { return spacecraft_mesh().vertices; }

}  // namespace sq
