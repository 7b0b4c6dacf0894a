// render_image (data/synth.h): a z-buffered triangle rasterizer.
//
// The spacecraft is rasterized only inside its projected bounding box, on a grid of
// 2x2 subsamples per pixel: subsample (i, j) of the box starting at pixel (x0, y0) sits
// at pixel coordinate u = x0 - 0.25 + 0.5 i, v = y0 - 0.25 + 0.5 j (integer u, v are
// pixel centres, as in Camera::project). Coverage uses edge functions with barycentric
// coordinates; depth is tested on 1/z, which is affine in screen space, so the nearest
// surface wins exactly (perspective-correct). Back faces (normal away from the camera)
// are culled: every part is a closed box. Shading is deferred: each subsample keeps the
// face it shows; flat Lambertian shading per face, and for the textured panel face the
// body-frame point is recovered from the pixel ray and 1/z to draw the cell grid.
// The 2x2 subsamples are averaged into the pixel (premultiplied by coverage) over the
// background, then sensor noise is added.
#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "data/render.h"
#include "util/error.h"
#include "util/random.h"

namespace sq {
namespace {

using Eigen::Vector3d;

float smoothstep(float e0, float e1, float x) {
  const float t = std::clamp((x - e0) / (e1 - e0), 0.0f, 1.0f);
  return t * t * (3 - 2 * t);
}

// Fractal value noise of w x h, normalized to mean 0, std 1.
cv::Mat1f fractal_noise(int w, int h, cv::RNG& rng, int base_cells, int octaves) {
  cv::Mat1f acc = cv::Mat1f::zeros(h, w);
  double amp = 1.0;
  int cells = base_cells;
  for (int o = 0; o < octaves; ++o) {
    const int gw = cells + 3, gh = std::max(2, cells * h / std::max(w, 1)) + 3;
    cv::Mat1f grid(gh, gw), up;
    rng.fill(grid, cv::RNG::UNIFORM, 0.0, 1.0);
    cv::resize(grid, up, cv::Size(w, h), 0, 0, cv::INTER_CUBIC);
    acc += amp * up;
    amp *= 0.55;
    cells *= 2;
  }
  cv::Scalar mean, sd;
  cv::meanStdDev(acc, mean, sd);
  acc = (acc - mean[0]) / std::max(sd[0], 1e-6);
  return acc;
}

// An Earth-like background in gray levels (0..255): ocean with clouds, a brightness
// gradient, and (on most images) the limb of the disk with a thin atmosphere glow.
cv::Mat1f earth_background(int width, int height, cv::RNG& rng) {
  // Built at quarter resolution and upsampled: it is smooth anyway.
  const int w = std::max(8, (width + 3) / 4), h = std::max(8, (height + 3) / 4);
  const cv::Mat1f clouds = fractal_noise(w, h, rng, 3, 5);
  const cv::Mat1f ocean = fractal_noise(w, h, rng, 2, 3);
  const float cover = static_cast<float>(rng.uniform(-0.8, 0.9));  // cloud threshold
  const float bright = static_cast<float>(rng.uniform(120.0, 230.0));
  const double diag = std::hypot(w, h);
  const double ga = rng.uniform(0.0, 2 * M_PI), gcos = std::cos(ga), gsin = std::sin(ga);
  const float g0 = static_cast<float>(rng.uniform(0.35, 0.8));
  const bool limb = rng.uniform(0.0, 1.0) < 0.7;
  const double radius = diag * rng.uniform(0.7, 2.5);
  const double pa = rng.uniform(0.0, 2 * M_PI);
  const double px = rng.uniform(0.0, double(w)), py = rng.uniform(0.0, double(h));
  const double ex = px + radius * std::cos(pa), ey = py + radius * std::sin(pa);  // disk centre
  const double glow = 0.012 * diag;
  cv::Mat1f out(h, w);
  for (int y = 0; y < h; ++y) {
    for (int x = 0; x < w; ++x) {
      const float c = smoothstep(cover, cover + 1.6f, clouds(y, x));
      const float sea = 0.16f + 0.05f * ocean(y, x);
      const double gx = (x - w / 2.0) / diag, gy = (y - h / 2.0) / diag;
      const float grad = std::clamp(g0 + (1 - g0) * static_cast<float>(gcos * gx + gsin * gy) * 2.0f, 0.15f, 1.0f);
      float v = (sea * (1 - c) + 0.9f * c) * grad * bright;
      if (limb) {
        const double d = std::hypot(x - ex, y - ey) - radius;  // > 0 outside the disk
        const float inside = std::clamp(static_cast<float>(0.5 - d), 0.0f, 1.0f);
        const float halo = static_cast<float>(0.35 * std::exp(-std::max(d, 0.0) / glow)) * bright;
        v = v * inside + halo * (1 - inside);
      }
      out(y, x) = v;
    }
  }
  cv::Mat1f full;
  cv::resize(out, full, cv::Size(width, height), 0, 0, cv::INTER_LINEAR);
  return full;
}

// Multiplier of the panel's cell face at body point p: cells of 10 x 10 cm with
// bright 1.2 cm gaps between them.
float panel_cells(const Vector3d& p) {
  auto gap = [](double x) {
    const double f = x / 0.1 - std::floor(x / 0.1);
    return f < 0.06 || f > 0.94;
  };
  return (gap(p.x() - 0.6) || gap(p.y() + 0.35)) ? 2.4f : 1.0f;
}

// Adds zero-mean noise of standard deviation sigma to every pixel: the sum of four
// 16-bit uniforms from one splitmix64 draw per pixel (Irwin-Hall, near Gaussian, tails
// cut at 3.46 sigma). Much faster than cv::RNG's normal fill at 1920x1200.
void add_sensor_noise(cv::Mat1f& img, double sigma, uint64_t seed) {
  const double mean = 4 * 32767.5, sd = std::sqrt(4 * (65536.0 * 65536.0 - 1) / 12);
  const float scale = static_cast<float>(sigma / sd), offset = static_cast<float>(-mean * sigma / sd);
  uint64_t state = seed;
  for (int y = 0; y < img.rows; ++y) {
    float* row = img.ptr<float>(y);
    for (int x = 0; x < img.cols; ++x) {
      const uint64_t z = splitmix64(state);
      state += kGoldenGamma;
      const uint32_t sum = static_cast<uint32_t>((z & 0xffff) + ((z >> 16) & 0xffff) + ((z >> 32) & 0xffff) + (z >> 48));
      row[x] += static_cast<float>(sum) * scale + offset;
    }
  }
}

}  // namespace

cv::Mat render_image(const Camera& cam, const RenderScene& scene, cv::Mat* mask) {
  const SpacecraftMesh& mesh = spacecraft_mesh();
  const int W = cam.width, H = cam.height;
  SQ_CHECK(W > 0 && H > 0, "render_image: camera size " << W << "x" << H << " must be positive");
  const Eigen::Matrix3d R = scene.pose.q.normalized().toRotationMatrix();
  const Vector3d& t = scene.pose.t;

  const size_t nv = mesh.vertices.size();
  std::vector<Vector3d> pc(nv);
  std::vector<double> pu(nv), pv(nv);
  double umin = 1e300, umax = -1e300, vmin = 1e300, vmax = -1e300;
  for (size_t i = 0; i < nv; ++i) {
    pc[i] = R * mesh.vertices[i] + t;
    SQ_CHECK(pc[i].z() > 1e-3, "render_image: the spacecraft reaches behind the camera (vertex "
                                   << i << " at z = " << pc[i].z() << " m); t = ("
                                   << t.transpose() << ")");
    pu[i] = cam.fx * pc[i].x() / pc[i].z() + cam.cx;
    pv[i] = cam.fy * pc[i].y() / pc[i].z() + cam.cy;
    umin = std::min(umin, pu[i]);
    umax = std::max(umax, pu[i]);
    vmin = std::min(vmin, pv[i]);
    vmax = std::max(vmax, pv[i]);
  }

  cv::RNG rng(scene.seed);
  cv::Mat1f img = scene.background ? earth_background(W, H, rng) : cv::Mat1f::zeros(H, W);
  cv::Mat1b cov_mask = cv::Mat1b::zeros(H, W);

  // Pixel box that contains every subsample the spacecraft can cover.
  const int x0 = std::max(0, static_cast<int>(std::floor(umin)) - 1);
  const int x1 = std::min(W, static_cast<int>(std::ceil(umax)) + 2);
  const int y0 = std::max(0, static_cast<int>(std::floor(vmin)) - 1);
  const int y1 = std::min(H, static_cast<int>(std::ceil(vmax)) + 2);
  if (x1 > x0 && y1 > y0) {
    const int bw = 2 * (x1 - x0), bh = 2 * (y1 - y0);
    std::vector<float> invz(static_cast<size_t>(bw) * bh, 0.0f);  // 0 = empty (z = inf)
    std::vector<int16_t> face_at(static_cast<size_t>(bw) * bh, -1);

    for (size_t k = 0; k < mesh.triangles.size(); ++k) {
      const auto& tri = mesh.triangles[k];
      const int f = mesh.triangle_face[k];
      const Vector3d n = R * mesh.faces[f].normal;
      if (n.dot(pc[tri[0]]) >= 0) continue;  // facing away from the camera
      double X[3], Y[3], iz[3];
      for (int j = 0; j < 3; ++j) {
        X[j] = 2 * (pu[tri[j]] - x0) + 0.5;  // subsample units; centres at integers
        Y[j] = 2 * (pv[tri[j]] - y0) + 0.5;
        iz[j] = 1.0 / pc[tri[j]].z();
      }
      const double area = (X[1] - X[0]) * (Y[2] - Y[0]) - (Y[1] - Y[0]) * (X[2] - X[0]);
      if (std::abs(area) < 1e-12) continue;
      const int xa = std::max(0, static_cast<int>(std::ceil(std::min({X[0], X[1], X[2]}))));
      const int xb = std::min(bw - 1, static_cast<int>(std::floor(std::max({X[0], X[1], X[2]}))));
      const int ya = std::max(0, static_cast<int>(std::ceil(std::min({Y[0], Y[1], Y[2]}))));
      const int yb = std::min(bh - 1, static_cast<int>(std::floor(std::max({Y[0], Y[1], Y[2]}))));
      if (xa > xb || ya > yb) continue;
      // Barycentric b_j(x, y) = (A_j x + B_j y + C_j) / area, j opposite edge (j+1, j+2).
      double A[3], B[3], C[3];
      for (int j = 0; j < 3; ++j) {
        const int p = (j + 1) % 3, q = (j + 2) % 3;
        A[j] = -(Y[q] - Y[p]) / area;
        B[j] = (X[q] - X[p]) / area;
        C[j] = ((X[q] - X[p]) * (-Y[p]) - (Y[q] - Y[p]) * (-X[p])) / area;
      }
      constexpr double eps = -1e-9;  // closes cracks on shared edges
      for (int y = ya; y <= yb; ++y) {
        double b0 = A[0] * xa + B[0] * y + C[0];
        double b1 = A[1] * xa + B[1] * y + C[1];
        double b2 = A[2] * xa + B[2] * y + C[2];
        float* zrow = &invz[static_cast<size_t>(y) * bw];
        int16_t* frow = &face_at[static_cast<size_t>(y) * bw];
        for (int x = xa; x <= xb; ++x, b0 += A[0], b1 += A[1], b2 += A[2]) {
          if (b0 < eps || b1 < eps || b2 < eps) continue;
          const float z = static_cast<float>(b0 * iz[0] + b1 * iz[1] + b2 * iz[2]);
          if (z > zrow[x]) {
            zrow[x] = z;
            frow[x] = static_cast<int16_t>(f);
          }
        }
      }
    }

    // Flat Lambertian shading per face, gray levels.
    std::vector<float> shade(mesh.faces.size());
    for (size_t f = 0; f < mesh.faces.size(); ++f) {
      const double lambert = std::max(0.0, (R * mesh.faces[f].normal).dot(scene.sun));
      shade[f] = static_cast<float>(255.0 * scene.exposure * mesh.faces[f].albedo *
                                    (scene.ambient + (1 - scene.ambient) * lambert));
    }
    const Eigen::Matrix3d Rt = R.transpose();
    auto sample_value = [&](int sx, int sy) -> float {
      const size_t idx = static_cast<size_t>(sy) * bw + sx;
      const int f = face_at[idx];
      if (!mesh.faces[f].panel_cells) return shade[f];
      const double u = x0 - 0.25 + 0.5 * sx, v = y0 - 0.25 + 0.5 * sy;
      const double z = 1.0 / invz[idx];
      const Vector3d p_cam(z * (u - cam.cx) / cam.fx, z * (v - cam.cy) / cam.fy, z);
      return std::min(255.0f, shade[f] * panel_cells(Rt * (p_cam - t)));
    };
    for (int y = y0; y < y1; ++y) {
      for (int x = x0; x < x1; ++x) {
        float sum = 0;
        int covered = 0;
        const int sx = 2 * (x - x0), sy = 2 * (y - y0);
        for (int j = 0; j < 2; ++j) {
          for (int i = 0; i < 2; ++i) {
            if (face_at[static_cast<size_t>(sy + j) * bw + sx + i] < 0) continue;
            sum += sample_value(sx + i, sy + j);
            ++covered;
          }
        }
        if (covered == 0) continue;
        img(y, x) = img(y, x) * (1.0f - 0.25f * covered) + 0.25f * sum;
        cov_mask(y, x) = static_cast<uint8_t>((covered * 255 + 2) / 4);
      }
    }
  }

  if (scene.noise_sigma > 0) {
    const uint64_t lo = rng.next();
    const uint64_t hi = rng.next();
    add_sensor_noise(img, scene.noise_sigma, lo | (hi << 32));
  }
  cv::Mat out;
  img.convertTo(out, CV_8U);  // rounds and saturates to 0..255
  if (mask) *mask = cov_mask;
  return out;
}

}  // namespace sq
